// Simulated scans: they pass the core validators, rebuild byte-identically, and their ground
// truth agrees with what the renderer drew.
#include <gtest/gtest.h>

#include "unit/test_support.h"

#include <Eigen/Geometry>
#include <filesystem>
#include <fstream>
#include <map>
#include <unistd.h>
#include <opencv2/imgcodecs.hpp>

#include "phenopod/core/camera_model.h"
#include "phenopod/core/geometry.h"
#include "phenopod/core/hash.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/scan.h"
#include "phenopod/simulate/render.h"
#include "phenopod/simulate/scan_writer.h"
#include "phenopod/simulate/scene.h"
#include "phenopod/simulate/sensors.h"

namespace phenopod::sim {
namespace {
namespace fs = std::filesystem;

using test::TempDir;

// Small and quick: the behaviour under test does not depend on the image size.
SimulateOptions SmallOptions() {
  SimulateOptions o = LoadSimulateOptions("field", "", {});
  o.pod.image_width = 200;
  o.pod.image_height = 150;
  o.pod.neighbour_plants_per_row = 1;
  o.turntable.image_width = 160;
  o.turntable.image_height = 120;
  o.turntable.step_deg = 120;
  o.supersample = 1;
  o.gt_point_spacing_m = 0.01;
  return o;
}

ScanIdentity Identity(const std::string& id) {
  ScanIdentity identity;
  identity.scan_id = id;
  return identity;
}

// SHA-256 of every file below a folder, by relative path.
std::map<std::string, std::string> FolderHashes(const fs::path& root) {
  std::map<std::string, std::string> hashes;
  for (const auto& entry : fs::recursive_directory_iterator(root))
    if (entry.is_regular_file()) hashes[fs::relative(entry.path(), root).string()] = Sha256File(entry.path());
  return hashes;
}

TEST(SimulatedScan, PodScanPassesTheValidators) {
  TempDir dir;
  const auto summary = WritePodScan(SmallOptions(), 3, 2, Identity("sim-pod-3"), dir.path() / "scan", false);
  EXPECT_EQ(summary.images, 20);
  const Scan scan = LoadScan(dir.path() / "scan");
  EXPECT_EQ(scan.kind, ScanKind::kPod);
  ASSERT_EQ(scan.captures.size(), 2u);
  EXPECT_EQ(scan.captures[0].images.size(), 10u);
  EXPECT_TRUE(scan.rig->calibrated());
  ASSERT_TRUE(scan.captures[1].world_from_pod.has_value());
  EXPECT_NEAR((*scan.captures[1].world_from_pod)(2, 3) - (*scan.captures[0].world_from_pod)(2, 3), 0.1, 1e-12);
  const Scan uncalibrated = LoadScan(dir.path() / "scan" / "scan_uncalibrated.json");
  EXPECT_FALSE(uncalibrated.rig->calibrated());
  const Scan unposed = LoadScan(dir.path() / "scan" / "scan_unposed.json");
  for (const auto& c : unposed.captures) EXPECT_FALSE(c.world_from_pod.has_value());
  // Ground truth files exist and parse.
  const Json plant = ReadJsonArtefact(dir.path() / "scan" / "gt" / "plant.json", "phenopod.gt_plant", 1);
  EXPECT_EQ(plant["phytomers"].size(), static_cast<size_t>(summary.phytomers));
  const PlyCloud points = ReadPly(dir.path() / "scan" / "gt" / "points.ply");
  EXPECT_TRUE(points.Has("label"));
  EXPECT_TRUE(points.Has("phytomer"));
  EXPECT_GT(points.size(), 1000u);
  const cv::Mat labels = cv::imread((dir.path() / "scan" / "gt" / "h00.cam00.labels.png").string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(labels.type(), CV_8U);
  EXPECT_EQ(labels.cols, 200);
}

TEST(SimulatedScan, TurntableScanPassesTheValidators) {
  TempDir dir;
  WriteTurntableScan(SmallOptions(), 5, Identity("sim-tt-5"), dir.path() / "scan", false);
  const Scan scan = LoadScan(dir.path() / "scan");
  EXPECT_EQ(scan.kind, ScanKind::kTurntable);
  ASSERT_EQ(scan.captures.size(), 3u);  // every 120 degrees
  EXPECT_DOUBLE_EQ(*scan.captures[1].turntable_deg, 120.0);
  const cv::Mat depth = cv::imread(scan.captures[0].depth.string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(depth.type(), CV_16U);
  EXPECT_GT(cv::countNonZero(depth), depth.total() / 4);  // the plant, pot and bench return depth
}

TEST(SimulatedScan, SameSeedSameBytesOtherSeedOtherPlant) {
  TempDir dir;
  const SimulateOptions o = SmallOptions();
  WritePodScan(o, 8, 1, Identity("a"), dir.path() / "a", false);
  WritePodScan(o, 8, 1, Identity("a"), dir.path() / "b", false);
  WritePodScan(o, 9, 1, Identity("a"), dir.path() / "c", false);
  const auto a = FolderHashes(dir.path() / "a"), b = FolderHashes(dir.path() / "b"), c = FolderHashes(dir.path() / "c");
  EXPECT_EQ(a, b);
  EXPECT_NE(a.at("gt/plant.json"), c.at("gt/plant.json"));
}

TEST(SimulatedScan, RefusesToOverwriteWithoutReplace) {
  TempDir dir;
  WriteTurntableScan(SmallOptions(), 1, Identity("x"), dir.path() / "scan", false);
  EXPECT_THROW(WriteTurntableScan(SmallOptions(), 1, Identity("x"), dir.path() / "scan", false), UsageError);
  EXPECT_NO_THROW(WriteTurntableScan(SmallOptions(), 2, Identity("x"), dir.path() / "scan", true));
  // No staging folders are left behind.
  for (const auto& entry : fs::directory_iterator(dir.path()))
    EXPECT_EQ(entry.path().filename().string().find(".partial-"), std::string::npos);
}

// A ground-truth surface point, projected with the written rig.json and gt/cameras.json, lands on
// the pixel where the renderer drew that surface: the depth buffer there holds the point's depth,
// unless something nearer hides it.
TEST(SimulatedScan, GroundTruthProjectsOntoTheRenderedSurface) {
  TempDir dir;
  SimulateOptions o = SmallOptions();
  o.pod.image_width = 320;
  o.pod.image_height = 240;
  o.gt_point_spacing_m = 0.006;
  constexpr uint64_t kSeed = 21;
  WritePodScan(o, kSeed, 1, Identity("proj"), dir.path() / "scan", false);
  const Scan scan = LoadScan(dir.path() / "scan");
  const Json cameras = ReadJsonArtefact(dir.path() / "scan" / "gt" / "cameras.json", "phenopod.gt_cameras", 1);
  const PlyCloud points = ReadPly(dir.path() / "scan" / "gt" / "points.ply");

  // The renderer's view of the same scene through the written files.
  const FieldScene scene = BuildFieldScene(o, kSeed);
  Mesh mesh = scene.plant.mesh;
  mesh.Append(scene.surroundings);
  RenderSettings settings;
  settings.supersample = 1;

  // The surface depth varies within a pixel; at 0.3 m and ~1 mm per pixel, 4 mm is generous for
  // a point on the drawn surface and far below the gaps between leaves.
  constexpr double kOnSurfaceM = 0.004;
  // cos(75 deg): surfaces at more than 75 deg to the view ray count as seen edge-on.
  constexpr double kGrazingCosine = 0.26;
  for (const std::string camera_name : {"cam01", "cam08"}) {
    const Json* truth = nullptr;
    for (const auto& c : cameras["images"])
      if (c["camera"] == camera_name) truth = &c;
    ASSERT_NE(truth, nullptr);
    const Eigen::Matrix4d world_from_camera = MatrixFromRowMajor((*truth)["world_from_camera"].get<std::vector<double>>());
    const CameraIntrinsics camera = IntrinsicsOf(*scan.rig->Find(camera_name));
    const RenderResult render = Render(mesh, camera, world_from_camera, settings);
    const Eigen::Matrix4d camera_from_world = world_from_camera.inverse();
    int on_surface = 0, in_front_exact = 0, in_front_anywhere_near = 0, projected = 0;
    for (size_t i = 0; i < points.size(); ++i) {
      const Eigen::Vector3d world(points.Column("x").values[i], points.Column("y").values[i], points.Column("z").values[i]);
      const Eigen::Vector3d q = (camera_from_world * world.homogeneous()).head<3>();
      Eigen::Vector2d pixel;
      if (!ProjectToPixel(camera, q, &pixel)) continue;
      const int u = static_cast<int>(std::floor(pixel.x())), v = static_cast<int>(std::floor(pixel.y()));
      if (u < 1 || v < 1 || u >= camera.width - 1 || v >= camera.height - 1) continue;
      // A surface seen nearly edge-on projects to a sliver thinner than a pixel, which no pixel
      // centre samples: any renderer that samples pixel centres leaves it out. Skip those.
      const Eigen::Vector3d normal_world(points.Column("nx").values[i], points.Column("ny").values[i], points.Column("nz").values[i]);
      const Eigen::Vector3d normal = camera_from_world.topLeftCorner<3, 3>() * normal_world;
      if (std::abs(normal.dot(q.normalized())) < kGrazingCosine) continue;
      ++projected;
      const float drawn = render.depth.at<float>(v, u);
      if (std::abs(drawn - q.z()) < kOnSurfaceM) ++on_surface;
      // The renderer drew something behind the point, or nothing: the point should have been
      // drawn there. Allow the 3x3 neighbourhood ("within a pixel") for the hard count.
      if (drawn == 0 || drawn > q.z() + kOnSurfaceM) {
        ++in_front_exact;
        bool near_match = false;
        for (int dv = -1; dv <= 1; ++dv)
          for (int du = -1; du <= 1; ++du) {
            const float d = render.depth.at<float>(v + dv, u + du);
            if (d > 0 && d <= q.z() + kOnSurfaceM) near_match = true;
          }
        if (!near_match) {
          ++in_front_anywhere_near;
          if (getenv("PHENOPOD_DEBUG_PROJECTION"))
            std::printf("%s label %d phytomer %d pixel %.2f %.2f depth %.4f drawn %.4f drawn label %d\n", camera_name.c_str(),
                        static_cast<int>(points.Column("label").values[i]), static_cast<int>(points.Column("phytomer").values[i]),
                        pixel.x(), pixel.y(), q.z(), drawn, render.label.at<uint8_t>(v, u));
        }
      }
    }
    ASSERT_GT(projected, 1000) << camera_name;
    // Most points are hidden by nearer leaves or face away; many must still be found drawn.
    EXPECT_GT(on_surface, projected / 10) << camera_name;
    EXPECT_LT(in_front_exact, projected / 20) << camera_name << ": points projected onto pixels that show something farther";
    EXPECT_LE(in_front_anywhere_near, projected / 1000) << camera_name << ": points more than a pixel from where they were drawn";
  }
}

}  // namespace
}  // namespace phenopod::sim
