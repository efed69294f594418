// Turntable fusion and frame ingest, end to end on simulated scans with known answers.
#include <gtest/gtest.h>

#include "unit/test_support.h"
#include <unistd.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "phenopod/core/error.h"
#include "phenopod/core/geometry.h"
#include "phenopod/core/labels.h"
#include "phenopod/core/pcd.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/scan.h"
#include "phenopod/reconstruct/evaluate.h"
#include "phenopod/reconstruct/ingest.h"
#include "phenopod/reconstruct/turntable.h"
#include "phenopod/simulate/scan_writer.h"

namespace phenopod {
namespace {
namespace fs = std::filesystem;

using test::TempDir;

// The default 640x480 frames; supersample 1 keeps the test quick.
sim::SimulateOptions TurntableSim(double angle_jitter_deg = 0.5) {
  sim::SimulateOptions o = sim::LoadSimulateOptions("greenhouse", "", {});
  o.supersample = 1;
  o.gt_point_spacing_m = 0.003;
  o.turntable.angle_jitter_deg = angle_jitter_deg;
  return o;
}

fs::path MakeTurntableScan(const fs::path& dir, uint64_t seed, double angle_jitter_deg = 0.5) {
  sim::ScanIdentity id;
  id.scan_id = "tt-" + std::to_string(seed);
  return sim::WriteTurntableScan(TurntableSim(angle_jitter_deg), seed, id, dir / "scan", false).folder;
}

struct PoseErrors {
  double mean_deg = 0, max_deg = 0;
};

PoseErrors AngleErrors(const fs::path& folder, const std::vector<Eigen::Matrix4d>& poses) {
  const Json truth = ReadJsonArtefact(folder / "gt" / "cameras.json", "phenopod.gt_cameras", 1);
  PoseErrors e;
  for (size_t k = 0; k < poses.size(); ++k) {
    const Eigen::Matrix4d ref = MatrixFromRowMajor(truth["images"][k]["world_from_camera"].get<std::vector<double>>());
    const double angle = Eigen::AngleAxisd(Eigen::Matrix3d(poses[k].topLeftCorner<3, 3>().transpose() * ref.topLeftCorner<3, 3>())).angle() * 180 / M_PI;
    e.mean_deg += angle / poses.size();
    e.max_deg = std::max(e.max_deg, angle);
  }
  return e;
}

// The fused cloud lies on the true surface and covers the plant. Kinect-like depth at 1.1 m has
// a noise sd of ~2 mm and 1/8-px disparity steps of ~4 mm, so the figures are for 5 mm. Measured
// on seed 5 at 640x480: plant accuracy 0.95, completeness 0.94; the bounds leave a margin.
constexpr double kMinPlantAccuracy5mm = 0.90;
constexpr double kMinPlantCompleteness5mm = 0.85;

// Fuses seed 5 with `options`, checks every frame registered and the 5 mm surface bounds.
TurntableResult FuseSeed5OntoTheTrueSurface(const fs::path& dir, const TurntableOptions& options) {
  const fs::path folder = MakeTurntableScan(dir, 5);
  TurntableResult result = FuseTurntable(LoadScan(folder), options);
  EXPECT_GT(result.cloud.size(), 10000u);
  for (const auto& f : result.frames) EXPECT_TRUE(f.registered) << f.capture << ": " << f.note;
  const PlyCloud gt = ReadPly(folder / "gt" / "points.ply");
  const auto figures = EvaluateCloud(result.cloud, gt, {0.005}, TurntableSim().gt_point_spacing_m);
  EXPECT_GE(figures[0].plant_accuracy, kMinPlantAccuracy5mm);
  EXPECT_GE(figures[0].plant_completeness, kMinPlantCompleteness5mm);
  return result;
}

TEST(Turntable, FusesFramesOntoTheTrueSurface) {
  TempDir dir;
  const TurntableResult result = FuseSeed5OntoTheTrueSurface(dir.path(), TurntableOptions{});
  for (const char* c : {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "views", "confidence"})
    EXPECT_TRUE(result.cloud.Has(c)) << c;
}

// The variant cleanup (docs/reconstruct-turntable.md; off by default): the statistical filter on
// each frame and a radius count on the fused cloud. It keeps the noise tails the fused filter
// removed, so accuracy drops a little; measured on seed 5: accuracy 0.960, completeness 0.986.
TEST(Turntable, PerFrameFilterAndRadiusCountStayOnTheSurface) {
  TempDir dir;
  TurntableOptions o;
  o.frame_outlier_sigma = 2.0;
  o.outlier_sigma = 0.0;
  o.radius_outlier_m = 0.006;
  o.radius_min_neighbours = 8;
  FuseSeed5OntoTheTrueSurface(dir.path(), o);
}

// A greenhouse stem is 6-16 mm thick, 4-9 pixels at the camera's 1.1 m, and the sensor drops
// pixels at its silhouette edges; normals from central differences alone (both pixel neighbours
// valid) kept only the stem's middle. Seed 9001 has a thin stem; its stem completeness at 5 mm
// was 0.572 with central differences only, and is 0.999 with the one-sided fallback (seed 5's
// thicker stem: 0.962 and 1.000).
constexpr double kMinStemCompleteness5mm = 0.95;

TEST(Turntable, KeepsThinStems) {
  TempDir dir;
  const fs::path folder = MakeTurntableScan(dir.path(), 9001);
  const TurntableResult result = FuseTurntable(LoadScan(folder), TurntableOptions{});
  PlyCloud stem_gt = ReadPly(folder / "gt" / "points.ply");
  const auto& label = stem_gt.Column("label").values;
  std::vector<bool> keep(label.size());
  for (size_t i = 0; i < label.size(); ++i) keep[i] = label[i] == LabelValue(Label::kStem);
  stem_gt.KeepRows(keep);
  ASSERT_GT(stem_gt.size(), 100u);
  // Every gt point is stem, so the plant completeness is the stem's.
  const double completeness = EvaluateCloud(result.cloud, stem_gt, {0.005}, TurntableSim().gt_point_spacing_m)[0].plant_completeness;
  EXPECT_GE(completeness, kMinStemCompleteness5mm);
}

// Stop angles 2 deg off their nominal values: ICP with the turntable motion model must bring
// the poses back. Measured on seed 5: nominal mean 1.16 deg (max 2.77), after ICP 0.48 (max 0.71);
// the remainder is the depth noise floor.
constexpr double kIcpMaxMeanErrorFraction = 0.6;  // of the nominal poses' mean error
constexpr double kIcpMaxErrorDeg = 1.0;

TEST(Turntable, IcpUndoesStopAngleErrors) {
  TempDir dir;
  const fs::path folder = MakeTurntableScan(dir.path(), 5, 2.0);
  const Scan scan = LoadScan(folder);
  std::vector<Eigen::Matrix4d> nominal;
  for (const auto& c : scan.captures) nominal.push_back(NominalWorldFromCamera(c, scan.rig->cameras[0]));
  const PoseErrors before = AngleErrors(folder, nominal);
  const PoseErrors after = AngleErrors(folder, FuseTurntable(scan, TurntableOptions{}).world_from_camera);
  EXPECT_LT(after.mean_deg, kIcpMaxMeanErrorFraction * before.mean_deg) << "nominal " << before.mean_deg;
  EXPECT_LT(after.max_deg, kIcpMaxErrorDeg) << "nominal max " << before.max_deg;
}

TEST(Turntable, RigWithoutCalibrationIsBadInput) {
  TempDir dir;
  const fs::path folder = MakeTurntableScan(dir.path(), 6);
  Json rig = ReadJsonFile(folder / "rig.json");
  rig["cameras"][0].erase("pod_from_camera");
  std::ofstream(folder / "rig.json") << rig.dump();
  const Scan scan = LoadScan(folder);
  try {
    FuseTurntable(scan, TurntableOptions{});
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("pod_from_camera"), std::string::npos) << e.what();
  }
}

TEST(Turntable, CorruptDepthPngIsBadInputNamingTheFile) {
  TempDir dir;
  const fs::path folder = MakeTurntableScan(dir.path(), 7);
  const Scan scan = LoadScan(folder);
  std::ofstream(scan.captures[1].depth, std::ios::binary | std::ios::trunc) << "not a png";
  try {
    FuseTurntable(scan, TurntableOptions{});
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(scan.captures[1].depth.filename().string()), std::string::npos) << e.what();
  }
}

TEST(Ingest, RgbdFrameKeepsItsGridAndMarksHoles) {
  TempDir dir;
  const fs::path folder = MakeTurntableScan(dir.path(), 8);
  const Scan scan = LoadScan(folder);
  const PcdCloud cloud = IngestRgbdFrame(scan.captures[0], scan, IngestOptions{});
  EXPECT_EQ(cloud.width, static_cast<uint32_t>(TurntableSim().turntable.image_width));
  EXPECT_EQ(cloud.height, static_cast<uint32_t>(TurntableSim().turntable.image_height));
  const cv::Mat depth = cv::imread(scan.captures[0].depth.string(), cv::IMREAD_UNCHANGED);
  const auto& valid = cloud.Field("valid");
  const auto& z = cloud.Field("z");
  for (int r = 0; r < depth.rows; r += 7) {
    for (int c = 0; c < depth.cols; c += 5) {
      const size_t i = static_cast<size_t>(r) * depth.cols + c;
      const uint16_t d = depth.at<uint16_t>(r, c);
      EXPECT_EQ(valid[i], d > 0 ? 1.0 : 0.0);
      if (d > 0) {
        EXPECT_NEAR(z[i], d * 0.001, 1e-6);  // float storage of a millimetre value
      }
    }
  }
}

TEST(Ingest, DepthOfAnotherSizeIsBadInput) {
  TempDir dir;
  const fs::path folder = MakeTurntableScan(dir.path(), 9);
  const Scan scan = LoadScan(folder);
  cv::imwrite(scan.captures[0].depth.string(), cv::Mat(10, 10, CV_16U, cv::Scalar(1000)));
  EXPECT_THROW(IngestRgbdFrame(scan.captures[0], scan, IngestOptions{}), InputError);
}

TEST(Ingest, TofFrameValidityFollowsNanAndConfidence) {
  TempDir dir;
  PcdCloud in;
  in.width = 4;
  in.height = 3;
  in.field_names = {"x", "y", "z", "intensity", "confidence"};
  in.fields.assign(5, std::vector<double>(12, 0.0));
  for (size_t i = 0; i < 12; ++i) {
    in.fields[0][i] = 0.01 * i;
    in.fields[1][i] = 0.0;
    in.fields[2][i] = 0.9;
    in.fields[3][i] = 100 + i;
    in.fields[4][i] = i == 5 ? 0.1 : 0.9;
  }
  in.fields[2][3] = std::numeric_limits<double>::quiet_NaN();
  WritePcd(dir.path() / "frame.pcd", in);
  Capture c;
  c.id = "f0";
  c.cloud = dir.path() / "frame.pcd";
  IngestOptions o;
  o.min_confidence = 0.5;
  const PcdCloud out = IngestTofFrame(c, o);
  EXPECT_EQ(out.width, 4u);
  EXPECT_EQ(out.height, 3u);
  const auto& valid = out.Field("valid");
  for (size_t i = 0; i < 12; ++i) EXPECT_EQ(valid[i], (i == 3 || i == 5) ? 0.0 : 1.0) << i;
  EXPECT_DOUBLE_EQ(out.Field("intensity")[7], 107.0);
}

}  // namespace
}  // namespace phenopod
