// Known-answer tests of the CPU PatchMatch: a textured plane seen by three pinhole cameras on a
// 4 cm baseline (the pod's spacing) is recovered, fronto-parallel and slanted; and the depth/normal
// maps round-trip through COLMAP's binary format.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "phenopod/reconstruct/colmap_model.h"
#include "phenopod/reconstruct/fusion.h"
#include "phenopod/reconstruct/patch_match.h"
#include "test_support.h"

namespace phenopod {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Tolerances: the median depth error of recovered pixels, relative to the true depth (0.3 % is
// 1.5 mm at 0.5 m, well inside the pod's 2 mm accuracy target), the share of interior pixels that
// must get a depth, and the median normal error.
constexpr double kMedianRelativeDepthError = 0.003;
constexpr double kMinRecovered = 0.80;
constexpr double kMedianNormalErrorDeg = 8.0;

// A smooth random texture in plane coordinates (metres): value noise at an 8 mm cell (about 2.4
// pixels at 0.5 m, so the point-sampled rendering does not alias), so every
// view sees the same surface pattern.
float Texture(double u, double v) {
  auto hash = [](int64_t a, int64_t b) {
    uint64_t h = static_cast<uint64_t>(a) * 0x9E3779B97F4A7C15ULL ^ static_cast<uint64_t>(b) * 0xC2B2AE3D27D4EB4FULL;
    h ^= h >> 29;
    h *= 0xBF58476D1CE4E5B9ULL;
    h ^= h >> 32;
    return static_cast<double>(h & 0xFFFF) / 65535.0;
  };
  const double cell = 0.008;
  const double x = u / cell, y = v / cell;
  const int64_t x0 = static_cast<int64_t>(std::floor(x)), y0 = static_cast<int64_t>(std::floor(y));
  const double ax = x - x0, ay = y - y0;
  const double sx = ax * ax * (3 - 2 * ax), sy = ay * ay * (3 - 2 * ay);
  const double top = hash(x0, y0) * (1 - sx) + hash(x0 + 1, y0) * sx;
  const double bottom = hash(x0, y0 + 1) * (1 - sx) + hash(x0 + 1, y0 + 1) * sx;
  return static_cast<float>(60.0 + 120.0 * (top * (1 - sy) + bottom * sy));
}

struct Plane {
  Eigen::Vector3d point, normal, u_axis, v_axis;  // world frame
};

MvsView Render(const Plane& plane, const Eigen::Vector3d& centre, int width, int height, double f) {
  MvsView v;
  v.fx = v.fy = f;
  v.cx = width / 2.0;
  v.cy = height / 2.0;
  v.camera_from_world_r = Eigen::Matrix3d::Identity();  // cameras look along +z
  v.camera_from_world_t = -centre;
  v.grey = cv::Mat(height, width, CV_32F);
  v.min_depth = 0.3;
  v.max_depth = 1.0;
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const Eigen::Vector3d ray((x + 0.5 - v.cx) / f, (y + 0.5 - v.cy) / f, 1.0);
      const double t = plane.normal.dot(plane.point - centre) / plane.normal.dot(ray);
      const Eigen::Vector3d hit = centre + t * ray - plane.point;
      v.grey.at<float>(y, x) = Texture(hit.dot(plane.u_axis), hit.dot(plane.v_axis));
    }
  return v;
}

struct Recovery {
  double recovered = 0, median_depth_error = 1, median_normal_deg = 180;
};

Recovery Recover(const Plane& plane, int scales = 1) {
  PatchMatchOptions options;
  options.scales = scales;
  const int width = 160, height = 120;
  const double f = 150;
  std::vector<MvsView> views;
  for (double x : {0.0, -0.04, 0.04}) views.push_back(Render(plane, Eigen::Vector3d(x, 0, 0), width, height, f));
  DepthNormalMap m;
  if (scales == 1) {
    const DepthNormalMap photometric = PatchMatch(views, 0, {1, 2}, options);
    // Geometric pass: every view's photometric map, as the pod pipeline does.
    std::vector<DepthNormalMap> maps{photometric, PatchMatch(views, 1, {0, 2}, options), PatchMatch(views, 2, {0, 1}, options)};
    m = PatchMatch(views, 0, {1, 2}, options, &maps);
  } else {
    m = MultiViewStereo(views, {0, 1, 2}, {{1, 2}, {0, 2}, {0, 1}}, options).geometric[0];
  }
  std::vector<double> depth_errors, normal_errors;
  size_t interior = 0;
  // The interior: away from the borders where the window or a source view runs out.
  for (int y = 15; y < height - 15; ++y)
    for (int x = 25; x < width - 25; ++x) {
      ++interior;
      const float d = m.depth.At(y, x);
      if (d <= 0) continue;
      const Eigen::Vector3d ray((x + 0.5 - views[0].cx) / f, (y + 0.5 - views[0].cy) / f, 1.0);
      const double truth = plane.normal.dot(plane.point) / plane.normal.dot(ray) * ray.z();
      depth_errors.push_back(std::abs(d - truth) / truth);
      const Eigen::Vector3d n(m.normal.At(y, x, 0), m.normal.At(y, x, 1), m.normal.At(y, x, 2));
      const Eigen::Vector3d facing = plane.normal.dot(ray) < 0 ? plane.normal : Eigen::Vector3d(-plane.normal);
      normal_errors.push_back(std::acos(std::clamp(n.normalized().dot(facing), -1.0, 1.0)) * 180 / kPi);
    }
  Recovery r;
  r.recovered = static_cast<double>(depth_errors.size()) / interior;
  if (!depth_errors.empty()) {
    std::nth_element(depth_errors.begin(), depth_errors.begin() + depth_errors.size() / 2, depth_errors.end());
    r.median_depth_error = depth_errors[depth_errors.size() / 2];
    std::nth_element(normal_errors.begin(), normal_errors.begin() + normal_errors.size() / 2, normal_errors.end());
    r.median_normal_deg = normal_errors[normal_errors.size() / 2];
  }
  return r;
}

TEST(PatchMatch, RecoversFrontoParallelPlane) {
  const Plane plane{Eigen::Vector3d(0, 0, 0.5), Eigen::Vector3d(0, 0, -1), Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY()};
  const Recovery r = Recover(plane);
  EXPECT_GE(r.recovered, kMinRecovered);
  EXPECT_LE(r.median_depth_error, kMedianRelativeDepthError);
  EXPECT_LE(r.median_normal_deg, kMedianNormalErrorDeg);
}

TEST(PatchMatch, RecoversSlantedPlane) {
  // Turned 35 degrees about the vertical axis: depth changes across the image by about 40 %.
  const Eigen::Matrix3d turn = Eigen::AngleAxisd(35 * kPi / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
  const Plane plane{Eigen::Vector3d(0, 0, 0.5), turn * Eigen::Vector3d(0, 0, -1), turn * Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY()};
  const Recovery r = Recover(plane);
  EXPECT_GE(r.recovered, kMinRecovered);
  EXPECT_LE(r.median_depth_error, kMedianRelativeDepthError);
  EXPECT_LE(r.median_normal_deg, kMedianNormalErrorDeg);
}

TEST(PatchMatch, CoarseToFineRecoversSlantedPlane) {
  const double tilt = 30 * kPi / 180;
  const Eigen::Vector3d normal(std::sin(tilt), 0, -std::cos(tilt));
  const Eigen::Vector3d u = Eigen::Vector3d::UnitY().cross(normal).normalized();
  const Recovery r = Recover({Eigen::Vector3d(0, 0, 0.5), normal, u, Eigen::Vector3d::UnitY()}, 2);
  EXPECT_GE(r.recovered, kMinRecovered);
  EXPECT_LE(r.median_depth_error, kMedianRelativeDepthError);
  EXPECT_LE(r.median_normal_deg, kMedianNormalErrorDeg);
}

// A plane's map at half resolution, upsampled, lies on the same plane at every fine pixel.
TEST(PatchMatch, UpsampledMapKeepsThePlane) {
  MvsView fine;
  fine.fx = fine.fy = 150;
  fine.cx = 80;
  fine.cy = 60;
  fine.grey = cv::Mat(120, 160, CV_32F, cv::Scalar(0));
  const MvsView coarse = HalveView(fine);
  EXPECT_EQ(coarse.grey.cols, 80);
  EXPECT_DOUBLE_EQ(coarse.fx, 75);
  EXPECT_DOUBLE_EQ(coarse.cx, 40);
  const Eigen::Vector3d n = Eigen::Vector3d(0.3, -0.2, -1).normalized();  // towards the camera
  const double rho = n.dot(Eigen::Vector3d(0, 0, 0.5));
  auto depth_at = [&](const MvsView& v, double px, double py) {
    const Eigen::Vector3d ray((px - v.cx) / v.fx, (py - v.cy) / v.fy, 1.0);
    return rho / n.dot(ray);
  };
  DepthNormalMap m;
  m.depth.width = m.normal.width = 80;
  m.depth.height = m.normal.height = 60;
  m.normal.channels = 3;
  m.depth.values.assign(80 * 60, 0);
  m.normal.values.assign(80 * 60 * 3, 0);
  for (int y = 0; y < 60; ++y)
    for (int x = 0; x < 80; ++x) {
      m.depth.At(y, x) = static_cast<float>(depth_at(coarse, x + 0.5, y + 0.5));
      for (int c = 0; c < 3; ++c) m.normal.At(y, x, c) = static_cast<float>(n[c]);
    }
  m.depth.At(10, 10) = 0;  // no estimate stays no estimate
  const DepthNormalMap up = UpsampleMap(m, coarse, fine);
  ASSERT_EQ(up.depth.width, 160);
  EXPECT_EQ(up.depth.At(20, 20), 0.0f);
  double worst = 0;
  for (int y = 0; y < 120; ++y)
    for (int x = 0; x < 160; ++x) {
      if (up.depth.At(y, x) == 0) continue;
      worst = std::max(worst, std::abs(up.depth.At(y, x) - depth_at(fine, x + 0.5, y + 0.5)));
    }
  EXPECT_LT(worst, 1e-5);
}

TEST(PatchMatch, UntexturedImageGivesNoDepth) {
  std::vector<MvsView> views(2);
  for (auto& v : views) {
    v.fx = v.fy = 100;
    v.cx = 40;
    v.cy = 30;
    v.grey = cv::Mat(60, 80, CV_32F, cv::Scalar(128));
  }
  views[1].camera_from_world_t = Eigen::Vector3d(-0.04, 0, 0);
  const DepthNormalMap m = PatchMatch(views, 0, {1}, PatchMatchOptions{});
  EXPECT_EQ(std::count_if(m.depth.values.begin(), m.depth.values.end(), [](float d) { return d > 0; }), 0);
}

TEST(PatchMatch, DepthAndNormalMapsRoundTripThroughColmapFormat) {
  test::TempDir dir;
  const Plane plane{Eigen::Vector3d(0, 0, 0.5), Eigen::Vector3d(0, 0, -1), Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY()};
  std::vector<MvsView> views;
  for (double x : {0.0, 0.04}) views.push_back(Render(plane, Eigen::Vector3d(x, 0, 0), 64, 48, 60));
  PatchMatchOptions options;
  options.iterations = 1;
  options.geometric_iterations = 0;
  const DepthNormalMap m = PatchMatch(views, 0, {1}, options);
  WriteDenseMap(dir.path() / "d.geometric.bin", m.depth);
  WriteDenseMap(dir.path() / "n.geometric.bin", m.normal);
  const DenseMap d = ReadDenseMap(dir.path() / "d.geometric.bin");
  const DenseMap n = ReadDenseMap(dir.path() / "n.geometric.bin");
  EXPECT_EQ(d.width, 64);
  EXPECT_EQ(d.height, 48);
  EXPECT_EQ(n.channels, 3);
  EXPECT_EQ(d.values, m.depth.values);
  EXPECT_EQ(n.values, m.normal.values);
}

TEST(Fusion, PlaneFromThreeViewsLiesOnThePlane) {
  const Plane plane{Eigen::Vector3d(0, 0, 0.5), Eigen::Vector3d(0, 0, -1), Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY()};
  std::vector<MvsView> views;
  for (double x : {0.0, -0.04, 0.04}) views.push_back(Render(plane, Eigen::Vector3d(x, 0, 0), 160, 120, 150));
  PatchMatchOptions options;
  std::vector<DepthNormalMap> maps{PatchMatch(views, 0, {1, 2}, options), PatchMatch(views, 1, {0, 2}, options),
                                   PatchMatch(views, 2, {0, 1}, options)};
  FusionOptions fusion;
  FusionReport report;
  const PlyCloud cloud = FuseDepthMaps(views, maps, std::nullopt, fusion, &report);
  ASSERT_GT(cloud.size(), 1000u);
  const auto& z = cloud.Column("z").values;
  const auto& nz = cloud.Column("nz").values;
  size_t within = 0, facing = 0;
  for (size_t i = 0; i < cloud.size(); ++i) {
    within += std::abs(z[i] - 0.5) <= 0.002;
    facing += nz[i] < 0;  // towards the cameras at z = 0
  }
  EXPECT_GE(static_cast<double>(within) / cloud.size(), 0.95);
  EXPECT_EQ(facing, cloud.size());
  for (const char* column : {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "intensity", "views", "confidence"})
    EXPECT_TRUE(cloud.Has(column)) << column;
}

}  // namespace
}  // namespace phenopod
