// AlignToWorld: an uncalibrated (mapper) pod reconstruction put into the metric, z-up world frame
// from the scan's cues. Known answers: the simulator's pod rig seen through a known similarity.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "phenopod/core/error.h"
#include "phenopod/reconstruct/metric_alignment.h"
#include "phenopod/simulate/options.h"
#include "phenopod/simulate/sensors.h"

namespace phenopod {
namespace {

// Exact inputs: the similarity is recovered to rounding.
constexpr double kExactM = 1e-9;
constexpr double kExactDeg = 1e-6;
// With 0.2 mm of noise on every SfM camera centre (in metres), scale within 0.5 % (the issue's
// target for uncalibrated mode) and gravity within 0.5 degrees.
constexpr double kNoiseM = 0.0002;
constexpr double kNoisyScale = 0.005;
constexpr double kNoisyGravityDeg = 0.5;

struct PodScene {
  Scan scan;
  std::vector<Eigen::Matrix4d> truth;  // world_from_camera per image, same order as images
  std::vector<AlignmentImage> images;  // the same in an arbitrary SfM frame
};

// `heights` captures 0.1 m apart; the SfM frame is world scaled by 1 / 0.37 m, turned and shifted.
PodScene MakeScene(int heights, bool pod_from_camera, bool world_from_pod, double noise_m = 0, int seed = 1) {
  PodScene s;
  s.scan.scan_id = "unit-pod";
  s.scan.file = "/nowhere/scan.json";
  s.scan.kind = ScanKind::kPod;
  const sim::PodOptions options;
  Rig rig;
  rig.file = "/nowhere/rig.json";
  rig.cameras = sim::PodRig(options);
  const std::vector<RigCamera> truth_rig = rig.cameras;
  if (!pod_from_camera)
    for (auto& c : rig.cameras) c.pod_from_camera.reset();
  s.scan.rig = rig;
  const double sfm_per_m = 1 / 0.37;
  const Eigen::Matrix3d turn = (Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.3, -1, 0.5).normalized())).toRotationMatrix();
  const Eigen::Vector3d shift(2.0, -1.0, 0.5);
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_m);
  for (int h = 0; h < heights; ++h) {
    Capture c;
    c.id = "h0" + std::to_string(h);
    c.arm_height_m = 0.3 + 0.1 * h;
    // Without world_from_pod the default mount puts the pod at x = y = 0.
    const Eigen::Matrix4d pod = sim::WorldFromPod(world_from_pod ? 0.3 : 0.0, *c.arm_height_m);
    if (world_from_pod) c.world_from_pod = pod;
    for (const auto& camera : truth_rig) {
      const Eigen::Matrix4d world_from_camera = pod * *camera.pod_from_camera;
      s.truth.push_back(world_from_camera);
      Eigen::Matrix4d sfm = Eigen::Matrix4d::Identity();
      sfm.topLeftCorner<3, 3>() = turn * world_from_camera.topLeftCorner<3, 3>();
      const Eigen::Vector3d centre = world_from_camera.topRightCorner<3, 1>() + Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
      sfm.topRightCorner<3, 1>() = sfm_per_m * (turn * centre) + shift;
      s.images.push_back({c.id, camera.name, sfm});
      c.images[camera.name] = "/nowhere/" + c.id + "/" + camera.name + ".png";
    }
    s.scan.captures.push_back(c);
  }
  return s;
}

double MaxCentreError(const PodScene& s, const MetricAlignment& a) {
  double worst = 0;
  for (size_t i = 0; i < s.images.size(); ++i) {
    const Eigen::Matrix4d w = a.world_from_sfm.ApplyToPose(s.images[i].sfm_world_from_camera);
    worst = std::max(worst, (w.topRightCorner<3, 1>() - s.truth[i].topRightCorner<3, 1>()).norm());
  }
  return worst;
}

double MaxAngleDeg(const PodScene& s, const MetricAlignment& a) {
  double worst = 0;
  for (size_t i = 0; i < s.images.size(); ++i) {
    const Eigen::Matrix4d w = a.world_from_sfm.ApplyToPose(s.images[i].sfm_world_from_camera);
    const Eigen::Matrix3d d = w.topLeftCorner<3, 3>().transpose() * s.truth[i].topLeftCorner<3, 3>();
    worst = std::max(worst, Eigen::AngleAxisd(d).angle() * 180 / M_PI);
  }
  return worst;
}

TEST(MetricAlignment, ArmMotionAloneFixesScaleGravityAndHeading) {
  const PodScene s = MakeScene(3, /*pod_from_camera=*/false, /*world_from_pod=*/true);
  const MetricAlignment a = AlignToWorld(s.scan, s.images);
  ASSERT_EQ(a.scale_cues.size(), 1u);
  EXPECT_EQ(a.scale_cues[0].name, "arm_motion");
  EXPECT_EQ(a.scale_cues[0].pairs, 30u);  // 10 cameras x 3 capture pairs
  EXPECT_NEAR(a.world_from_sfm.scale, 0.37, 0.37 * 1e-12);
  EXPECT_EQ(a.gravity_cue, "arm_motion");
  EXPECT_EQ(a.heading_cue, "mean_optical_axis");
  EXPECT_EQ(a.origin_cue, "world_from_pod");
  // The field pod's cameras are symmetric about its origin and mean optical axis.
  EXPECT_LT(MaxCentreError(s, a), kExactM);
  EXPECT_LT(MaxAngleDeg(s, a), kExactDeg);
  EXPECT_LT(a.scale_rms_relative, 1e-12);
}

TEST(MetricAlignment, RigBaselineAloneFixesOneHeight) {
  const PodScene s = MakeScene(1, /*pod_from_camera=*/true, /*world_from_pod=*/true);
  const MetricAlignment a = AlignToWorld(s.scan, s.images);
  ASSERT_EQ(a.scale_cues.size(), 1u);
  EXPECT_EQ(a.scale_cues[0].name, "rig_baseline");
  EXPECT_EQ(a.scale_cues[0].pairs, 45u);
  EXPECT_EQ(a.gravity_cue, "rig_orientation");
  EXPECT_NEAR(a.world_from_sfm.scale, 0.37, 0.37 * 1e-12);
  EXPECT_LT(MaxCentreError(s, a), kExactM);
  EXPECT_LT(MaxAngleDeg(s, a), kExactDeg);
}

TEST(MetricAlignment, ArmHeightOnlyUsesTheDefaultMount) {
  const PodScene s = MakeScene(2, /*pod_from_camera=*/false, /*world_from_pod=*/false);
  const MetricAlignment a = AlignToWorld(s.scan, s.images);
  EXPECT_EQ(a.origin_cue, "arm_height_m");
  EXPECT_LT(MaxCentreError(s, a), kExactM);
  EXPECT_LT(MaxAngleDeg(s, a), kExactDeg);
}

TEST(MetricAlignment, BothCuesWithNoiseStayWithinTheScaleTarget) {
  for (int seed = 1; seed <= 5; ++seed) {
    const PodScene s = MakeScene(3, /*pod_from_camera=*/true, /*world_from_pod=*/true, kNoiseM, seed);
    const MetricAlignment a = AlignToWorld(s.scan, s.images);
    ASSERT_EQ(a.scale_cues.size(), 2u);
    EXPECT_NEAR(a.world_from_sfm.scale, 0.37, 0.37 * kNoisyScale) << "seed " << seed;
    EXPECT_GT(a.scale_rms_relative, 0) << "noise shows in the residual";
    EXPECT_LT(MaxAngleDeg(s, a), kNoisyGravityDeg) << "seed " << seed;
  }
  for (int seed = 1; seed <= 5; ++seed) {
    const PodScene s = MakeScene(3, /*pod_from_camera=*/false, /*world_from_pod=*/true, kNoiseM, seed);
    const MetricAlignment a = AlignToWorld(s.scan, s.images);
    EXPECT_NEAR(a.world_from_sfm.scale, 0.37, 0.37 * kNoisyScale) << "seed " << seed;
    // z of every camera axis: gravity within the tolerance.
    for (const auto& image : s.images) {
      const Eigen::Matrix4d w = a.world_from_sfm.ApplyToPose(image.sfm_world_from_camera);
      // image rows point down: the camera's y axis is world -z on the field pod
      EXPECT_LT(std::acos(std::min(1.0, -w(2, 1))) * 180 / M_PI, kNoisyGravityDeg) << "seed " << seed;
    }
  }
}

TEST(MetricAlignment, NoScaleCueIsBadInputNamingTheScan) {
  const PodScene s = MakeScene(1, /*pod_from_camera=*/false, /*world_from_pod=*/true);
  try {
    AlignToWorld(s.scan, s.images);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("unit-pod"), std::string::npos) << what;
    EXPECT_NE(what.find("no cue fixes the metric scale"), std::string::npos) << what;
  }
}

}  // namespace
}  // namespace phenopod
