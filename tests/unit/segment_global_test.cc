// The KDE-mode global feature on distributions whose mode is known.
#include <random>

#include <gtest/gtest.h>

#include "phenopod/segment/global_feature.h"

namespace phenopod {
namespace {

TEST(SegmentGlobal, SilvermanRule2d) {
  // sigma_j * n^(-1/6) per axis (not the paper's garbled (4 sigma / 3n)^(1/5)).
  std::mt19937 rng(3);
  std::normal_distribution<double> gx(0, 0.2), gy(0, 0.05);
  std::vector<Eigen::Vector2d> xy;
  for (int i = 0; i < 64000; ++i) xy.emplace_back(gx(rng), gy(rng));
  const Eigen::Vector2d h = SilvermanBandwidth2d(xy);
  constexpr double kRelative = 0.02;  // sampling error of sigma at n = 64000 is ~0.3 %
  EXPECT_NEAR(h.x(), 0.2 * std::pow(64000.0, -1.0 / 6.0), kRelative * h.x());
  EXPECT_NEAR(h.y(), 0.05 * std::pow(64000.0, -1.0 / 6.0), kRelative * h.y());
}

TEST(SegmentGlobal, ModeOfAMixtureIsTheTallPeak) {
  // A dense narrow peak at (0.3, -0.2) (a stem, seen from above) among a wide, heavier blob of
  // leaves centred elsewhere: the mode is the peak, not the mean.
  std::mt19937 rng(5);
  std::normal_distribution<double> stem(0, 0.005), leaf(0, 0.15);
  std::vector<Eigen::Vector2d> xy;
  for (int i = 0; i < 3000; ++i) xy.emplace_back(0.3 + stem(rng), -0.2 + stem(rng));
  for (int i = 0; i < 12000; ++i) xy.emplace_back(0.1 + leaf(rng), 0.0 + leaf(rng));
  const KdeMode m = FindKdeMode(xy);
  constexpr double kModeTolerance = 0.01;  // metres: within the stem's radius
  EXPECT_NEAR(m.mode.x(), 0.3, kModeTolerance);
  EXPECT_NEAR(m.mode.y(), -0.2, kModeTolerance);
  EXPECT_GT(m.mean_shift_iterations, 0);
}

TEST(SegmentGlobal, SlicesFollowALeaningStem) {
  // A stem leaning 0.2 m over 1 m plus leaf clutter: per-slice modes track it, the whole-plant
  // mode cannot.
  std::mt19937 rng(9);
  std::normal_distribution<double> s(0, 0.004), leaf(0, 0.2);
  std::uniform_real_distribution<double> uz(0, 1);
  std::vector<Eigen::Vector3f> pts;
  for (int i = 0; i < 20000; ++i) {
    const double z = uz(rng);
    pts.emplace_back(float(0.2 * z + s(rng)), float(s(rng)), float(z));
  }
  for (int i = 0; i < 20000; ++i) pts.emplace_back(float(leaf(rng)), float(leaf(rng)), float(uz(rng)));
  const GlobalFeatureResult whole = ModeDistance(pts, GlobalFeatureMode::kWhole, 0.1, 200);
  const GlobalFeatureResult slices = ModeDistance(pts, GlobalFeatureMode::kSlices, 0.1, 200);
  double err_whole = 0, err_slices = 0;
  for (int i = 0; i < 20000; ++i) {
    err_whole += whole.distance[i] / 20000.0;
    err_slices += slices.distance[i] / 20000.0;
  }
  EXPECT_LT(err_slices, 0.015);      // stem points are near their slice's mode
  EXPECT_GT(err_whole, 2 * err_slices);
}

TEST(SegmentGlobal, NoneGivesZeros) {
  std::vector<Eigen::Vector3f> pts = {{1, 2, 3}, {4, 5, 6}};
  const GlobalFeatureResult r = ModeDistance(pts, GlobalFeatureMode::kNone, 0.1, 10);
  EXPECT_EQ(r.distance, std::vector<float>(2, 0.0f));
}

}  // namespace
}  // namespace phenopod
