// The leaf method against known answers: a flat synthetic patch (area, angle), and a simulated
// greenhouse frame (segmentation rate, failures, over-segmentation bounded by measured figures).
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cmath>
#include <map>
#include <random>

#include "phenopod/core/error.h"
#include "phenopod/segment/leaves.h"
#include "phenopod/simulate/rgbd.h"

namespace phenopod {
namespace {

constexpr double kF = 525, kCx = 320, kCy = 240;
constexpr float kNoiseM = 0.003;  // depth noise of the noisy-crease test, m

LeafFrame Blank(float background_z) {
  LeafFrame f;
  f.id = "synthetic";
  f.width = 640, f.height = 480;
  const size_t n = 640 * 480;
  f.x.resize(n), f.y.resize(n), f.z.resize(n);
  f.red.assign(n, 110), f.green.assign(n, 90), f.blue.assign(n, 70);  // brown ground
  for (int r = 0; r < 480; ++r)
    for (int c = 0; c < 640; ++c) {
      const size_t i = r * 640 + c;
      f.z[i] = background_z;
      f.x[i] = float((c + 0.5 - kCx) / kF * background_z);
      f.y[i] = float((r + 0.5 - kCy) / kF * background_z);
    }
  return f;
}

// A fronto-parallel green square of side `px` pixels at depth z: area (px z / f)^2.
TEST(LeavesMeasure, FrontoParallelSquareAreaAndAngle) {
  LeafFrame f = Blank(2.0f);
  const float z = 1.0f;
  const int px = 60, r0 = 200, c0 = 300;
  for (int r = r0; r < r0 + px; ++r)
    for (int c = c0; c < c0 + px; ++c) {
      const size_t i = r * 640 + c;
      f.z[i] = z, f.x[i] = float((c + 0.5 - kCx) / kF * z), f.y[i] = float((r + 0.5 - kCy) / kF * z);
      f.red[i] = 40, f.green[i] = 120, f.blue[i] = 30;
    }
  const LeafResult r = SegmentLeaves(f, LeavesOptions{});
  ASSERT_EQ(r.leaves.size(), 1u);
  const double truth_cm2 = std::pow(px * z / kF, 2) * 1e4;
  constexpr double kAreaTolerance = 0.05;  // the contour may lose a pixel row at the border
  EXPECT_NEAR(r.leaves[0].area_cm2, truth_cm2, kAreaTolerance * truth_cm2);
  // The camera looks 30 degrees down, so a plane facing it is 60 degrees from horizontal.
  constexpr double kAngleToleranceDeg = 1.0;
  EXPECT_NEAR(r.leaves[0].angle_deg, 60.0, kAngleToleranceDeg);
  EXPECT_NEAR(r.leaves[0].u_px, c0 + px / 2.0, 2.0);
}

// A square of side 12 cm on a plane turned 45 degrees about the camera's vertical axis, with a
// 6x6 pixel hole in its depth: the area is the square's (the quadric surface fills the hole at
// the plane's depth, and 45 degrees stretches each pixel's footprint by sqrt(2)); its 8 cm depth
// spread must not leave it in pieces.
TEST(LeavesMeasure, TiltedSquareWithDepthHoleArea) {
  LeafFrame f = Blank(2.0f);
  const double s = 0.12, k = std::sqrt(0.5);
  const Eigen::Vector3d p0(0.0, 0.0, 1.0), e1(k, 0, k), e2(0, 1, 0), normal = e1.cross(e2);
  int hole_r = -1, hole_c = -1;
  for (int r = 0; r < 480; ++r)
    for (int c = 0; c < 640; ++c) {
      const Eigen::Vector3d d((c + 0.5 - kCx) / kF, (r + 0.5 - kCy) / kF, 1.0);
      const double t = normal.dot(p0) / normal.dot(d);
      const Eigen::Vector3d x = t * d;
      if (std::abs((x - p0).dot(e1)) > s / 2 || std::abs((x - p0).dot(e2)) > s / 2) continue;
      const size_t i = r * 640 + c;
      f.x[i] = float(x.x()), f.y[i] = float(x.y()), f.z[i] = float(x.z());
      f.red[i] = 40, f.green[i] = 120, f.blue[i] = 30;
      if (hole_r < 0) hole_r = r + 30, hole_c = c + 20;
    }
  for (int r = hole_r; r < hole_r + 6; ++r)
    for (int c = hole_c; c < hole_c + 6; ++c) f.x[r * 640 + c] = f.y[r * 640 + c] = f.z[r * 640 + c] = NAN;
  const LeafResult r = SegmentLeaves(f, LeavesOptions{});
  ASSERT_EQ(r.leaves.size(), 1u);
  const double truth_cm2 = s * s * 1e4;
  constexpr double kAreaTolerance = 0.05;  // border pixels the contour keeps or loses
  EXPECT_NEAR(r.leaves[0].area_cm2, truth_cm2, kAreaTolerance * truth_cm2);
}

// A leaf seen edge-on has no depth at all: a green patch without depth beside a leaf with depth
// is a leaf of its own (no area: no points), while a faintly green patch without depth (the
// ground beyond the sensor's range) is not.
TEST(LeavesMeasure, DepthlessGreenPatchIsALeafFaintOneIsNot) {
  LeafFrame f = Blank(2.0f);
  const float z = 1.0f;
  for (int r = 200; r < 260; ++r)
    for (int c = 300; c < 360; ++c) {
      const size_t i = r * 640 + c;
      f.z[i] = z, f.x[i] = float((c + 0.5 - kCx) / kF * z), f.y[i] = float((r + 0.5 - kCy) / kF * z);
      f.red[i] = 40, f.green[i] = 120, f.blue[i] = 30;
    }
  auto paint_depthless = [&](int r0, int c0, uint8_t red, uint8_t green, uint8_t blue) {
    for (int r = r0; r < r0 + 40; ++r)
      for (int c = c0; c < c0 + 12; ++c) {
        const size_t i = r * 640 + c;
        f.z[i] = f.x[i] = f.y[i] = std::nanf("");
        f.red[i] = red, f.green[i] = green, f.blue[i] = blue;
      }
  };
  paint_depthless(210, 370, 40, 120, 30);  // edge-on leaf, 10 px right of the other: ExG 0.89
  paint_depthless(100, 100, 95, 115, 85);  // moss-tinted ground without depth: ExG 0.17
  const LeafResult r = SegmentLeaves(f, LeavesOptions{});
  ASSERT_EQ(r.leaves.size(), 2u);
  int depthless = 0;
  for (const auto& L : r.leaves)
    if (L.points == 0) {
      ++depthless;
      EXPECT_NEAR(L.u_px, 376.0, 1.0);
      EXPECT_NEAR(L.pixels, 40 * 12, 40 * 12 * 0.1);  // the opening rounds its corners
    }
  EXPECT_EQ(depthless, 1);
}

// Paints a green rectangle of the plane through p0 spanned by unit vectors e1, e2 (half sizes
// h1, h2): the ray of every pixel that meets it inside the rectangle gets its point and colour.
void PaintPlane(LeafFrame* f, const Eigen::Vector3d& p0, const Eigen::Vector3d& e1, double h1, const Eigen::Vector3d& e2, double h2) {
  const Eigen::Vector3d normal = e1.cross(e2);
  for (int r = 0; r < 480; ++r)
    for (int c = 0; c < 640; ++c) {
      const Eigen::Vector3d d((c + 0.5 - kCx) / kF, (r + 0.5 - kCy) / kF, 1.0);
      const Eigen::Vector3d x = normal.dot(p0) / normal.dot(d) * d;
      if (std::abs((x - p0).dot(e1)) > h1 || std::abs((x - p0).dot(e2)) > h2) continue;
      const size_t i = r * 640 + c;
      if (f->z[i] < x.z()) continue;  // nearer surface already there
      f->x[i] = float(x.x()), f->y[i] = float(x.y()), f->z[i] = float(x.z());
      f->red[i] = 40, f->green[i] = 120, f->blue[i] = 30;
    }
}

// Pixels of leaf L lying more than tolerance_px on the other side of the hinge column from the
// leaf's centroid: 0 when a crease split cut at the hinge.
int PixelsAcrossHinge(const LeafResult& r, const LeafMeasure& L, int hinge_col, double tolerance_px) {
  const bool left = L.u_px < hinge_col;
  int n = 0;
  for (int row = 0; row < r.instances.rows; ++row)
    for (int col = 0; col < r.instances.cols; ++col)
      if (r.instances.at<uint16_t>(row, col) == L.id &&
          (left ? col > hinge_col + tolerance_px : col < hinge_col - tolerance_px))
        ++n;
  return n;
}
// Two leaves that touch with no depth step: a fronto-parallel 10 x 10 cm square at 1 m, and
// a square of the same size hinged to its right edge and turned 45 degrees away from the camera
// (a crease, continuous depth). Known answer: two leaves, split along the crease (column of the
// hinge), each with its own square's area; with split.normals off the contours take both as one.
TEST(LeavesNormalSplit, TouchingLeavesAtOneDepthAreSplitAtTheCrease) {
  LeafFrame f = Blank(2.0f);
  const double half = 0.05, k = std::sqrt(0.5);
  const Eigen::Vector3d hinge(0.0, 0.0, 1.0), up(0, 1, 0), away(k, 0, k);
  PaintPlane(&f, hinge + Eigen::Vector3d(-half, 0, 0), Eigen::Vector3d(1, 0, 0), half, up, half);
  PaintPlane(&f, hinge + half * away, away, half, up, half);
  const int hinge_col = int(kCx);  // the hinge is on the optical axis' column
  LeavesOptions off;
  off.split_normals = false;
  const LeafResult one = SegmentLeaves(f, off);
  EXPECT_EQ(one.leaves.size(), 1u) << "the snakes alone already separate the pair: the test no longer tests the split";
  const LeafResult r = SegmentLeaves(f, LeavesOptions{});
  ASSERT_EQ(r.leaves.size(), 2u);
  const double truth_cm2 = (2 * half) * (2 * half) * 1e4;
  constexpr double kAreaTolerance = 0.1;     // the crease pixels go to either side
  constexpr double kCreaseTolerancePx = 4;   // the parts meet within this of the hinge column
  for (const auto& L : r.leaves) {
    EXPECT_NEAR(L.area_cm2, truth_cm2, kAreaTolerance * truth_cm2);
    EXPECT_EQ(PixelsAcrossHinge(r, L, hinge_col, kCreaseTolerancePx), 0) << "leaf " << L.id;
  }
}

// Kinect-like depth on the planes painted so far: noise of sigma kNoiseM along each ray, then
// disparity quantised to 1/8 px (baseline 7.5 cm), as simulate rgbd does; fixed seed.
void KinectNoise(LeafFrame* f, float below_z) {
  std::mt19937 rng(7);
  std::normal_distribution<float> noise(0.0f, kNoiseM);
  const double fb = kF * 0.075;
  for (size_t i = 0; i < f->z.size(); ++i) {
    if (!(f->z[i] < below_z)) continue;
    const double z = fb / (std::round(fb / (f->z[i] + noise(rng)) * 8) / 8);
    const float s = float(z / f->z[i]);  // along the pixel's ray
    f->x[i] *= s, f->y[i] *= s, f->z[i] *= s;
  }
}

// The crease again, at the plants' distance (1.3 m) with Kinect-like depth, and a narrower
// second leaf (6 x 10 cm) at 40 degrees: the normal split, with its normals averaged over
// split.normals.smooth_px, still cuts at the hinge; and one flat leaf with the same depth noise
// stays one leaf (the smoothing must not make noise look like a crease). The unsmoothed split
// also cut the crease in every variant tried while writing this test: no synthetic case was
// found where the smoothing alone decides (on the tuning frames it did: partly hidden leaves
// with mixed-depth rims, docs/leaves.md).
TEST(LeavesNormalSplit, NoisyCreaseIsSplitFlatNoisyLeafIsNot) {
  const double half = 0.05, narrow = 0.03, a = 40 * M_PI / 180;
  const Eigen::Vector3d hinge(0.0, 0.0, 1.3), up(0, 1, 0), away(std::cos(a), 0, std::sin(a));
  LeafFrame f = Blank(2.0f);
  PaintPlane(&f, hinge + Eigen::Vector3d(-half, 0, 0), Eigen::Vector3d(1, 0, 0), half, up, half);
  PaintPlane(&f, hinge + narrow * away, away, narrow, up, half);
  KinectNoise(&f, 1.9f);
  const LeafResult r = SegmentLeaves(f, LeavesOptions{});
  ASSERT_EQ(r.leaves.size(), 2u);
  const int hinge_col = int(kCx);
  constexpr double kCreaseTolerancePx = 5;  // noisy normals: the parts meet within this of the hinge
  for (const auto& L : r.leaves) {
    EXPECT_EQ(PixelsAcrossHinge(r, L, hinge_col, kCreaseTolerancePx), 0) << "leaf " << L.id;
  }
  LeafFrame flat = Blank(2.0f);
  PaintPlane(&flat, hinge, Eigen::Vector3d(1, 0, 0), half, up, half);
  KinectNoise(&flat, 1.9f);
  EXPECT_EQ(SegmentLeaves(flat, LeavesOptions{}).leaves.size(), 1u);
}

// A green patch with depth on a 5 x 5 block only (a leaf seen almost edge-on): a leaf of 25
// points, too few for area.min_points (30), so its area is unknown (NaN, empty in leaves.csv);
// with area.min_points 3 it gets one.
TEST(LeavesMeasure, TooFewDepthPointsLeaveTheAreaUnknown) {
  LeafFrame f = Blank(2.0f);
  for (int r = 200; r < 240; ++r)
    for (int c = 300; c < 312; ++c) {
      const size_t i = r * 640 + c;
      f.z[i] = f.x[i] = f.y[i] = std::nanf("");
      f.red[i] = 40, f.green[i] = 120, f.blue[i] = 30;
      if (r >= 215 && r < 220 && c >= 303 && c < 308) f.z[i] = 1.0f, f.x[i] = float((c + 0.5 - kCx) / kF), f.y[i] = float((r + 0.5 - kCy) / kF);
    }
  const LeafResult r = SegmentLeaves(f, LeavesOptions{});
  ASSERT_EQ(r.leaves.size(), 1u);
  EXPECT_EQ(r.leaves[0].points, 25);
  EXPECT_TRUE(std::isnan(r.leaves[0].area_cm2));
  LeavesOptions few;
  few.area_min_points = 3;
  const LeafResult r3 = SegmentLeaves(f, few);
  ASSERT_EQ(r3.leaves.size(), 1u);
  EXPECT_TRUE(std::isfinite(r3.leaves[0].area_cm2));
}

TEST(LeavesMeasure, AllInvalidDepthIsAnInputError) {
  LeafFrame f = Blank(std::nanf(""));
  EXPECT_THROW(SegmentLeaves(f, LeavesOptions{}), InputError);
}

TEST(LeavesSimulated, SegmentationRateOnOneFrame) {
  sim::RgbdOptions o;
  const sim::RgbdFrameSim s = sim::SimulateRgbdFrame(o, 4242);
  LeafFrame f;
  f.id = "sim";
  f.width = s.depth.cols, f.height = s.depth.rows;
  const size_t n = static_cast<size_t>(f.width) * f.height;
  f.x.assign(n, NAN), f.y.assign(n, NAN), f.z.assign(n, NAN), f.red.resize(n), f.green.resize(n), f.blue.resize(n);
  for (int r = 0; r < f.height; ++r)
    for (int c = 0; c < f.width; ++c) {
      const size_t i = static_cast<size_t>(r) * f.width + c;
      const cv::Vec3b bgr = s.colour.at<cv::Vec3b>(r, c);
      f.blue[i] = bgr[0], f.green[i] = bgr[1], f.red[i] = bgr[2];
      const uint16_t d = s.depth.at<uint16_t>(r, c);
      if (!d) continue;
      const double z = d * 0.001;
      f.z[i] = float(z), f.x[i] = float((c + 0.5 - kCx) / kF * z), f.y[i] = float((r + 0.5 - kCy) / kF * z);
    }
  const LeafResult r = SegmentLeaves(f, LeavesOptions{});
  std::map<int, int> gsize, psize;
  std::map<std::pair<int, int>, int> overlap;
  for (size_t i = 0; i < n; ++i) {
    const int a = s.instances.ptr<uint16_t>(0)[i], b = r.instances.ptr<uint16_t>(0)[i];
    if (a) ++gsize[a];
    if (b) ++psize[b];
    if (a && b) ++overlap[{a, b}];
  }
  int targets = 0, matched = 0;
  for (const auto& [g, size] : gsize) {
    if (size < 150) continue;
    ++targets;
    for (const auto& [key, ov] : overlap)
      if (key.first == g && double(ov) / (size + psize[key.second] - ov) >= 0.5) ++matched;
  }
  ASSERT_GT(targets, 10);
  // Measured 2026-12-13 on this frame; the target (92 %) is not met yet (docs/leaves.md).
  constexpr double kMinRate = 0.45;
  EXPECT_GE(double(matched) / targets, kMinRate) << matched << " of " << targets;
}

}  // namespace
}  // namespace phenopod
