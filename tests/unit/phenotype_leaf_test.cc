// Leaf traits and whole synthetic plants with known answers, and the degenerate plants.
#include <gtest/gtest.h>

#include "phenopod/phenotype/evaluate.h"
#include "phenotype_synthetic.h"

namespace phenopod {
namespace {

using test::FlatLeaf;
using test::kPi;
using test::RibbonLeaf;
using test::Sample;
using test::Stem;

constexpr double kSpacing = 0.002;
constexpr double kLengthRelTol = 0.02;
constexpr double kWidthRelTol = 0.04;
constexpr double kAreaRelTol = 0.05;
constexpr double kAngleTolDeg = 1.0;
// The azimuth of a chord that is 3-4 cm long and leans 35-50 degrees: band centroids of a
// 4-5 cm wide random sample scatter by about 1 mm across the blade, which turns it by up to 2.5
// degrees. (A sorghum blade is only 0.3 of its width at the collar, so it scatters less.)
constexpr double kAzimuthTolDeg = 2.5;

struct Blade {
  std::vector<Eigen::Vector3d> points;
  std::vector<double> geodesic;  // exact: arc length from the collar (u) is a fine stand-in
};

Blade SampleBlade(const test::Surface& s, const Eigen::Vector3d& collar, uint32_t seed) {
  PlantPoints p;
  Sample(s, kSpacing, 0.0002, LabelValue(Label::kLeaf), seed, &p);
  Blade b;
  b.points = p.position;
  for (const auto& q : p.position) b.geodesic.push_back((q - collar).norm());
  return b;
}

TEST(PhenotypeLeaf, PlanarRectangleOfKnownLengthWidthAreaAngle) {
  const Eigen::Vector3d collar(0.008, 0, 0.1);
  const double length = 0.30, width = 0.05, angle = 40, azimuth = 30;
  // Rotate the collar to the azimuth so the chord's azimuth is the blade's.
  const Eigen::Vector3d c = Eigen::AngleAxisd(azimuth * kPi / 180, Eigen::Vector3d::UnitZ()) * collar;
  const Blade b = SampleBlade(FlatLeaf(c, angle, azimuth, length, width), c, 7);
  const LeafTraits t = MeasureLeaf(b.points, b.geodesic, c, Eigen::Vector3d::UnitZ());
  EXPECT_NEAR(t.length_m, length, kLengthRelTol * length);
  EXPECT_NEAR(t.max_width_m, width, kWidthRelTol * width);
  EXPECT_NEAR(t.area_m2, length * width, kAreaRelTol * length * width);
  EXPECT_NEAR(t.angle_deg, angle, kAngleTolDeg);
  EXPECT_NEAR(t.azimuth_deg, azimuth, kAzimuthTolDeg);
}

// A fused reconstruction's blade: about 1.2 mm of noise across the sheet at 1.6 mm spacing (the
// figures measured on the simulated turntable reconstructions). Smoothing must bring its
// triangulated area and its PCA curvature back to the flat blade's.
TEST(PhenotypeLeafSmoothing, NoisyBladeGetsItsAreaAndFlatnessBack) {
  const double length = 0.20, width = 0.05;
  PlantPoints p;
  Sample(FlatLeaf(Eigen::Vector3d(0.008, 0, 0.1), 40, 30, length, width), 0.0016, 0.0012, LabelValue(Label::kLeaf), 11, &p);
  PhenotypeOptions o;
  EstimateNormalsAndCurvature(p, o.normal_k, true);
  const double noisy_area = PatchArea(p.position);
  const LeafSmoothing s = SmoothLeafSurface(p, o);
  EXPECT_GT(s.noise_m, 0.0008);
  EXPECT_GT(s.moved, p.position.size() * 9 / 10);
  EstimateNormalsAndCurvature(p, o.normal_k, true);
  std::vector<double> c = p.curvature;
  std::nth_element(c.begin(), c.begin() + static_cast<long>(c.size() / 2), c.end());
  EXPECT_LT(c[c.size() / 2], o.leaf_curvature_max) << "median curvature after smoothing";
  EXPECT_GT(noisy_area, (1 + kAreaRelTol) * length * width) << "the noise this test models inflates the area";
  EXPECT_NEAR(PatchArea(p.position), length * width, kAreaRelTol * length * width);
}

TEST(PhenotypeLeafSmoothing, CleanBladeIsLeftAlone) {
  PlantPoints p;
  Sample(FlatLeaf(Eigen::Vector3d(0.008, 0, 0.1), 40, 30, 0.2, 0.05), kSpacing, 0.0, LabelValue(Label::kLeaf), 12, &p);
  const auto before = p.position;
  const LeafSmoothing s = SmoothLeafSurface(p, PhenotypeOptions{});
  EXPECT_LT(s.noise_m, PhenotypeOptions{}.leaf_smoothing_min_noise_m);
  EXPECT_EQ(s.moved, 0u);
  EXPECT_EQ(p.position, before);
}

TEST(PhenotypeLeaf, CurvedRibbon) {
  // Leaves at 30 degrees from vertical and bends down through 80 degrees over its length.
  const Eigen::Vector3d collar(0.008, 0, 0.2);
  const double length = 0.4, width = 0.04, radius = length / (80 * kPi / 180);
  const test::Surface s = RibbonLeaf(collar, 30, radius, length, width);
  const Blade b = SampleBlade(s, collar, 8);
  // The geodesic distance along a ribbon is the arc length u; recover it from the sample order
  // by the exact parametrisation instead of the chord.
  std::vector<double> g;
  for (const auto& p : b.points) {
    // Invert: angle of (p - centre of curvature) gives u.
    const Eigen::Vector3d centre = collar + radius * Eigen::Vector3d(std::cos(30 * kPi / 180), 0, -std::sin(30 * kPi / 180));
    const double a = std::atan2(p.z() - centre.z(), -(p.x() - centre.x()));
    g.push_back(std::max(0.0, (a - 30 * kPi / 180) * radius));
  }
  const LeafTraits t = MeasureLeaf(b.points, g, collar, Eigen::Vector3d::UnitZ());
  EXPECT_NEAR(t.length_m, length, kLengthRelTol * length);
  EXPECT_NEAR(t.max_width_m, width, kWidthRelTol * width);
  EXPECT_NEAR(t.area_m2, length * width, kAreaRelTol * length * width);
  // Chord to the midrib at 10 % of the length: the arc turns by 8 degrees there, the chord by 4.
  EXPECT_NEAR(t.angle_deg, 34.0, kAngleTolDeg);
  EXPECT_NEAR(t.azimuth_deg, 0.0, kAzimuthTolDeg);
}

TEST(PhenotypeLeaf, PatchAreaOfAFlatSquareIsNotAHull) {
  // An L-shaped patch: a convex hull would add the missing quarter.
  PlantPoints p;
  test::Surface s = FlatLeaf(Eigen::Vector3d::Zero(), 90, 0, 0.1, 0.1);
  Sample(s, kSpacing, 0, LabelValue(Label::kLeaf), 9, &p,
         [](double u, double v) { return (u > 0.05 && v > 0.05) ? 0.0 : 1.0; });
  const double truth = 0.0075;  // three quarters of 1 dm^2
  EXPECT_NEAR(PatchArea(p.position), truth, kAreaRelTol * truth);
}

// A stem with flat blades at the given (height, azimuth) collars.
PlantPoints Plant(const std::vector<std::pair<double, double>>& collars, double lean_deg = 0, double leaf_angle = 50) {
  const double r = 0.008, height = 0.45;
  PlantPoints p;
  Sample(Stem(r, height, 0, 0, lean_deg), kSpacing, 0.0002, LabelValue(Label::kStem), 11, &p);
  const Eigen::Matrix3d lean = Eigen::AngleAxisd(lean_deg * kPi / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
  uint32_t seed = 20;
  for (const auto& [z, az] : collars) {
    const Eigen::Vector3d out(std::cos(az * kPi / 180), std::sin(az * kPi / 180), 0);
    const Eigen::Vector3d collar = lean * Eigen::Vector3d(r * out + Eigen::Vector3d(0, 0, z));
    test::Surface leaf = FlatLeaf(Eigen::Vector3d::Zero(), leaf_angle, az, 0.25, 0.04);
    auto base = leaf.point;
    leaf.point = [=](double u, double v) { return Eigen::Vector3d(collar + base(u, v)); };
    Sample(leaf, kSpacing, 0.0002, LabelValue(Label::kLeaf), seed++, &p);
  }
  EstimateNormalsAndCurvature(p, 15, true);
  return p;
}

TEST(PhenotypePlant, OneLeaf) {
  const PlantResult r = MeasurePlant(Plant({{0.2, 90}}), PhenotypeOptions{}, "test");
  ASSERT_EQ(r.node_count, 1);
  ASSERT_EQ(r.leaf_count, 1);
  EXPECT_NEAR(*r.phytomers[0].node_height_m, 0.2, 0.005);
  EXPECT_NEAR(*r.phytomers[0].internode_length_m, 0.2, 0.006);
  EXPECT_NEAR(*r.phytomers[0].stem_diameter_m, 0.016, 0.02 * 0.016);
  EXPECT_NEAR(r.phytomers[0].leaf->length_m, 0.25, 0.03 * 0.25);
  EXPECT_NEAR(r.phytomers[0].leaf->angle_deg, 50, 2.0);
  EXPECT_NEAR(r.phytomers[0].leaf->azimuth_deg, 90, kAzimuthTolDeg);
  EXPECT_EQ(r.status, "ok");
}

// A reconstruction loses the corner between blade and stem: the upper blade's first 1.5 cm is
// cut away, so none of it meets the expanded cylinder. The blade base within nodes.reach_m still
// gives its node, extrapolated along the blade to the stem surface; with the reach off it is lost.
TEST(PhenotypePlant, BladeWithOccludedCollarStillGivesItsNode) {
  PlantPoints full = Plant({{0.12, 0}, {0.30, 180}});
  PlantPoints p;
  const Eigen::Vector3d hidden_collar(-0.008, 0, 0.30);
  for (size_t i = 0; i < full.position.size(); ++i) {
    if (full.label[i] == LabelValue(Label::kLeaf) && (full.position[i] - hidden_collar).norm() < 0.015) continue;
    p.position.push_back(full.position[i]);
    p.normal.push_back(full.normal[i]);
    p.curvature.push_back(full.curvature[i]);
    p.label.push_back(full.label[i]);
    p.source.push_back(p.source.size());
  }
  const PlantResult r = MeasurePlant(p, PhenotypeOptions{}, "test");
  ASSERT_EQ(r.node_count, 2);
  EXPECT_FALSE(r.nodes[0].extrapolated);
  EXPECT_TRUE(r.nodes[1].extrapolated);
  EXPECT_NEAR(r.nodes[1].z, 0.30, 0.005);
  ASSERT_EQ(r.leaf_count, 2);
  EXPECT_NEAR(r.phytomers[1].leaf->azimuth_deg, 180, kAzimuthTolDeg);

  PhenotypeOptions shell_only;
  shell_only.node_reach_m = 0;
  EXPECT_EQ(MeasurePlant(p, shell_only, "test").node_count, 1);
}

TEST(PhenotypePlant, TwoLeavesAtTheSameNode) {
  const PlantResult r = MeasurePlant(Plant({{0.1, 0}, {0.25, 0}, {0.25, 180}}), PhenotypeOptions{}, "test");
  EXPECT_EQ(r.node_count, 2);
  ASSERT_EQ(r.leaf_count, 3);
  ASSERT_EQ(r.phytomers.size(), 3u);
  EXPECT_NEAR(*r.phytomers[1].node_height_m, 0.25, 0.005);
  EXPECT_NEAR(*r.phytomers[2].node_height_m, 0.25, 0.005);
  // The second blade of a node has no stem section of its own: not measured, not 0.
  EXPECT_TRUE(r.phytomers[1].internode_length_m.has_value());
  EXPECT_FALSE(r.phytomers[2].internode_length_m.has_value());
  for (size_t k = 1; k < 3; ++k) EXPECT_NEAR(r.phytomers[k].leaf->length_m, 0.25, 0.03 * 0.25) << k;
  const double a1 = r.phytomers[1].leaf->azimuth_deg, a2 = r.phytomers[2].leaf->azimuth_deg;
  EXPECT_NEAR(std::abs(std::remainder(a1 - a2, 360.0)), 180, 2 * kAzimuthTolDeg);
}

TEST(PhenotypePlant, StemLeaning20DegreesWithLeaves) {
  const PlantResult r = MeasurePlant(Plant({{0.08, 0}, {0.18, 180}, {0.3, 0}}, 20, 60), PhenotypeOptions{}, "test");
  ASSERT_EQ(r.node_count, 3);
  ASSERT_EQ(r.leaf_count, 3);
  const double c = std::cos(20 * kPi / 180);
  const double heights[] = {0.08 * c, 0.18 * c, 0.3 * c};  // z of the collars on the leaning axis
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(*r.phytomers[k].node_height_m, heights[k], 0.006) << k;
    EXPECT_NEAR(*r.phytomers[k].stem_diameter_m, 0.016, 0.03 * 0.016) << k;
    EXPECT_NEAR(r.phytomers[k].leaf->length_m, 0.25, 0.03 * 0.25) << k;
  }
  // Internodes are measured along the leaning axis.
  EXPECT_NEAR(*r.phytomers[1].internode_length_m, 0.10, 0.006);
}

// Two blades on the same side that cross, as on the reconstructions: a steep lower blade (15 deg
// from vertical) runs up past the base of a flatter one (50 deg) 8 cm above it, and the two
// surfaces cross 3.6 cm out along the upper blade, 10.7 cm along the lower. With a millimetre of
// noise, smoothed as phenotype smooths fused clouds, the normals turn gradually across the
// crossing; the upper blade's seeds reach it first, and without the continuity test (leaves.
// continuity_angle_deg, pass_through_m) its region takes the lower blade's outer part. With it,
// the lower blade keeps its length; the upper one keeps the lower blade's points within about
// 1.5 cm beyond the crossing (where the smoothed normals have not yet turned by the limit),
// which bends its midrib there and lengthens it by 7-8 %, hence the wider tolerance.
TEST(PhenotypePlant, CrossingSameSideBladesKeepTheirOwnLength) {
  const double r = 0.006, lower_length = 0.30, upper_length = 0.20, width = 0.04, noise = 0.001, spacing = 0.0016;
  PlantPoints p;
  Sample(Stem(r, 0.40), spacing, noise, LabelValue(Label::kStem), 31, &p);
  Sample(FlatLeaf(Eigen::Vector3d(r, 0, 0.05), 15, 0, lower_length, width), spacing, noise, LabelValue(Label::kLeaf), 32, &p);
  Sample(FlatLeaf(Eigen::Vector3d(r, 0, 0.13), 50, 0, upper_length, width), spacing, noise, LabelValue(Label::kLeaf), 33, &p);
  PhenotypeOptions o;
  EstimateNormalsAndCurvature(p, o.normal_k, false);
  ASSERT_GT(SmoothLeafSurface(p, o).moved, 0u);
  EstimateNormalsAndCurvature(p, o.normal_k, true);

  auto lengths = [&](const PhenotypeOptions& options) {
    const PlantResult r = MeasurePlant(p, options, "test");
    std::vector<double> out;
    for (const auto& ph : r.phytomers) out.push_back(ph.leaf ? ph.leaf->length_m : 0.0);
    return out;
  };
  ASSERT_GT(o.leaf_continuity_angle_deg, 0.0);
  const std::vector<double> kept = lengths(o);
  ASSERT_EQ(kept.size(), 2u);
  EXPECT_NEAR(kept[0], lower_length, 0.05 * lower_length);
  EXPECT_NEAR(kept[1], upper_length, 0.10 * upper_length);

  PhenotypeOptions off = o;
  off.leaf_continuity_angle_deg = 0;
  off.leaf_pass_through_m = 0;
  const std::vector<double> lost = lengths(off);
  ASSERT_EQ(lost.size(), 2u);
  EXPECT_LT(lost[0], 0.6 * lower_length) << "the upper blade's region takes the lower blade's outer part";
  EXPECT_GT(lost[1], 1.3 * upper_length);
}

TEST(PhenotypePlant, StemWithoutLeavesHasNoNodesAndSaysSo) {
  const PlantResult r = MeasurePlant(Plant({}), PhenotypeOptions{}, "test");
  EXPECT_EQ(r.node_count, 0);
  EXPECT_EQ(r.status, "no_nodes");
  EXPECT_FALSE(r.stem_diameter_mean_m.has_value());
}

TEST(PhenotypeEvaluate, HungarianFindsTheMinimumCostAssignment) {
  const std::vector<std::vector<double>> cost = {{4, 1, 3}, {2, 0, 5}, {3, 2, 2}};
  const std::vector<int> a = HungarianAssign(cost);
  EXPECT_EQ(a, (std::vector<int>{1, 0, 2}));
  const std::vector<int> wide = HungarianAssign({{5, 1, 9}});
  EXPECT_EQ(wide, (std::vector<int>{1}));
  const std::vector<int> tall = HungarianAssign({{5}, {1}});
  EXPECT_EQ(tall, (std::vector<int>{-1, 0}));
}

}  // namespace
}  // namespace phenopod
