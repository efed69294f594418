// The across-frame check of segment crop (crop_tracks.cc) on two synthetic frames of a level
// surface with known motion: an object cut by the image edge is judged by the view that shows
// it whole.
#include <gtest/gtest.h>

#include <cmath>

#include "phenopod/segment/crop_stage.h"

namespace phenopod::crop {
namespace {

constexpr int kW = 176, kH = 144;
constexpr double kF = 223, kDepth = 0.8, kStep = 0.1;  // m to the surface, m between frames

// A camera looking straight down at a level surface, kDepth below it, moved x_m along +x.
Eigen::Matrix4d Pose(double x_m) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 1>(0, 1) = Eigen::Vector3d(0, -1, 0);
  m.block<3, 1>(0, 2) = Eigen::Vector3d(0, 0, -1);
  m.block<3, 1>(0, 3) = Eigen::Vector3d(x_m, 0, kDepth + 0.1);
  return m;
}

Frame Level() {
  Frame f;
  f.width = kW;
  f.height = kH;
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u) {
      f.x.push_back(static_cast<float>((u + 0.5 - kW / 2.0) / kF * kDepth));
      f.y.push_back(static_cast<float>((v + 0.5 - kH / 2.0) / kF * kDepth));
      f.z.push_back(static_cast<float>(kDepth));
      f.amplitude.push_back(100);
      f.valid.push_back(1);
    }
  return f;
}

// Marks crop the pixels of the world box [x0, x1] x rows [v0, v1] seen from a camera at x_m.
void Paint(FrameResult* r, double x_m, double x0, double x1, int v0, int v1) {
  for (int v = v0; v <= v1; ++v)
    for (int u = 0; u < kW; ++u) {
      const double x = x_m + (u + 0.5 - kW / 2.0) / kF * kDepth;
      if (x >= x0 && x <= x1) r->labels[static_cast<size_t>(v) * kW + u] = 6;
    }
}

TEST(CropTracks, EdgeCutObjectsAreJudgedByTheirWholeView) {
  const Frame frame = Level();
  std::vector<FrameResult> results(2);
  for (auto& r : results) {
    r.labels.assign(frame.size(), 3);
    r.height_m.assign(frame.size(), 0.10f);  // above weed_min_height_m: rejected pixels are weed
  }
  // Frame 0's right edge is at x = 0.32 m. A plant (0.20 m long, 44 rows: ~300 cm2) and a weed
  // (0.06 m, 20 rows: ~40 cm2) both run past it; frame 1, 0.1 m on, shows the weed whole and
  // 0.14 m of the plant (~220 cm2).
  const double edge = (kW / 2.0) / kF * kDepth;
  for (int k = 0; k < 2; ++k) {
    Paint(&results[k], k * kStep, edge - 0.04, edge + 0.16, 10, 53);    // plant
    Paint(&results[k], k * kStep, edge - 0.02, edge + 0.04, 100, 119);  // weed
  }
  std::vector<PassFrame> pass = {{&frame, &results[0], Pose(0)}, {&frame, &results[1], Pose(kStep)}};
  CropOptions o;
  const PinholeIntrinsics k{kF, kF, kW / 2.0, kH / 2.0};
  // Off: frame 0's cut weed stays crop (the per-frame test cannot judge a cut component).
  o.track_frames = 0;
  std::vector<FrameResult> copy = results;
  std::vector<PassFrame> off = {{&frame, &copy[0], Pose(0)}, {&frame, &copy[1], Pose(kStep)}};
  EXPECT_EQ(ConfirmAcrossFrames(off, Crop::kBroccoli, k, o).rejected_components, 0);
  o.track_frames = 3;
  const TrackSummary s = ConfirmAcrossFrames(pass, Crop::kBroccoli, k, o);
  EXPECT_EQ(s.tracks, 2);
  EXPECT_EQ(s.rejected_components, 2);  // the weed, in both frames
  for (int f = 0; f < 2; ++f) {
    int plant = 0, weed_crop = 0, weed = 0;
    for (int v = 0; v < kH; ++v)
      for (int u = 0; u < kW; ++u) {
        const uint8_t l = results[f].labels[static_cast<size_t>(v) * kW + u];
        plant += v < 60 && l == 6;
        weed_crop += v >= 100 && l == 6;
        weed += v >= 100 && l == 5;
      }
    EXPECT_GT(plant, 400) << "frame " << f;
    EXPECT_EQ(weed_crop, 0) << "frame " << f;
    EXPECT_GT(weed, 30) << "frame " << f;
  }
  // Green bean: per-frame decisions only (a leaf is small in every view).
  std::vector<FrameResult> gb = copy;
  std::vector<PassFrame> gpass = {{&frame, &gb[0], Pose(0)}, {&frame, &gb[1], Pose(kStep)}};
  EXPECT_EQ(ConfirmAcrossFrames(gpass, Crop::kGreenBean, k, o).rejected_components, 0);
}

}  // namespace
}  // namespace phenopod::crop
