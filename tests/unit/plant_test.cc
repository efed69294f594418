// The procedural sorghum model: its ground truth agrees with its construction parameters, and it
// is deterministic for a seed.
#include <gtest/gtest.h>

#include <cmath>

#include "phenopod/simulate/plant.h"

namespace phenopod::sim {
namespace {

// The midrib is integrated at unit speed, so its arc length is the drawn length up to rounding.
constexpr double kLengthRelativeTolerance = 1e-9;
// Max width: the across-blade polyline of a V-folded blade is W * sqrt(1 + fold^2); float
// vertices and the discrete rows (the widest point is a row) leave well under 0.5 %.
constexpr double kWidthRelativeTolerance = 0.005;
// The chord to 10 % of the length averages the blade angle over its first tenth, where droop
// has added droop * 0.01 / 3 (at most 0.5 deg) and curl tilts it a little more.
constexpr double kAngleToleranceDeg = 1.5;

PlantOptions Field() { return PlantOptions{}; }

TEST(Plant, LeafTraitsMatchConstruction) {
  for (uint64_t seed : {1u, 2u, 3u, 42u, 1234u}) {
    const Plant plant = BuildSorghum(Field(), seed, Eigen::Vector3d::Zero());
    ASSERT_FALSE(plant.leaves.empty());
    for (const LeafTruth& leaf : plant.leaves) {
      EXPECT_NEAR(leaf.leaf_length_m, leaf.length_param_m, kLengthRelativeTolerance * leaf.length_param_m)
          << "seed " << seed << " phytomer " << leaf.phytomer;
      const double folded = leaf.max_width_param_m * std::sqrt(1 + Field().blade_fold * Field().blade_fold);
      EXPECT_NEAR(leaf.leaf_max_width_m, folded, kWidthRelativeTolerance * folded) << "seed " << seed;
      EXPECT_NEAR(leaf.leaf_angle_deg, leaf.insertion_angle_deg, kAngleToleranceDeg)
          << "seed " << seed << " phytomer " << leaf.phytomer;
      // The blade is narrower than its bounding ribbon and wider than half of it.
      EXPECT_LT(leaf.leaf_area_m2, leaf.leaf_length_m * folded);
      EXPECT_GT(leaf.leaf_area_m2, 0.4 * leaf.leaf_length_m * folded);
    }
  }
}

TEST(Plant, ParametersStayInTheirRanges) {
  const PlantOptions o = Field();
  for (uint64_t seed = 1; seed <= 20; ++seed) {
    const Plant plant = BuildSorghum(o, seed, Eigen::Vector3d::Zero());
    const int nodes = static_cast<int>(plant.leaves.size());
    EXPECT_GE(nodes, o.node_count_min);
    EXPECT_LE(nodes, o.node_count_max);
    EXPECT_GE(plant.base_diameter_m, o.base_diameter_m.min);
    EXPECT_LE(plant.base_diameter_m, o.base_diameter_m.max);
    for (const LeafTruth& leaf : plant.leaves) {
      EXPECT_GE(leaf.leaf_length_m, o.leaf_length_m.min - 1e-9);
      EXPECT_LE(leaf.leaf_length_m, o.leaf_length_m.max + 1e-9);
      EXPECT_GE(leaf.insertion_angle_deg, o.insertion_angle_deg.min - 1e-9);
      EXPECT_LE(leaf.insertion_angle_deg, o.insertion_angle_deg.max + 1e-9);
    }
  }
}

TEST(Plant, InternodesGrowAndNodesClimb) {
  const Plant plant = BuildSorghum(Field(), 7, Eigen::Vector3d::Zero());
  for (size_t k = 1; k < plant.leaves.size(); ++k) {
    EXPECT_GT(plant.leaves[k].node_height_m, plant.leaves[k - 1].node_height_m);
    EXPECT_GT(plant.leaves[k].internode_length_m, plant.leaves[k - 1].internode_length_m);
  }
  // Internode lengths add up to the arc length from the base to the top node.
  double sum = 0;
  for (const auto& leaf : plant.leaves) sum += leaf.internode_length_m;
  // Both sides are numeric quadratures of the same smooth curve.
  constexpr double kQuadratureTolerance = 1e-6;
  EXPECT_NEAR(sum, plant.axis.ArcLength(0, plant.collar_heights.back()), kQuadratureTolerance * sum);
  EXPECT_GE(sum, plant.collar_heights.back());  // a leaning axis is longer than its height
}

TEST(Plant, PhyllotaxisAlternates) {
  const Plant plant = BuildSorghum(Field(), 11, Eigen::Vector3d::Zero());
  for (size_t k = 1; k < plant.leaves.size(); ++k) {
    double d = std::fabs(plant.leaves[k].azimuth_param_deg - plant.leaves[k - 1].azimuth_param_deg);
    d = std::fmod(d, 360.0);
    if (d > 180) d = 360 - d;
    // 180 deg apart, with N(0, 15 deg) jitter on each: the difference stays well above 90 deg.
    EXPECT_GT(d, 90.0) << "phytomers " << k << " and " << k + 1;
  }
}

TEST(Plant, StemDiameterMatchesConstructionAndTapers) {
  const Plant plant = BuildSorghum(Field(), 5, Eigen::Vector3d::Zero());
  EXPECT_NEAR(StemDiameterAt(plant, 0), plant.base_diameter_m, 1e-12);
  for (size_t k = 0; k < plant.leaves.size(); ++k) {
    const double z0 = k == 0 ? 0 : plant.collar_heights[k - 1];
    const double mid = 0.5 * (z0 + plant.collar_heights[k]);
    EXPECT_DOUBLE_EQ(plant.leaves[k].stem_diameter_m, StemDiameterAt(plant, mid));
    if (k > 0) {
      EXPECT_LT(plant.leaves[k].stem_diameter_m, plant.leaves[k - 1].stem_diameter_m);
    }
  }
}

TEST(Plant, HeightIsTheHighestPoint) {
  const Plant plant = BuildSorghum(Field(), 9, Eigen::Vector3d::Zero());
  float highest = -1;
  for (const auto& p : plant.mesh.positions) highest = std::max(highest, p.z());
  EXPECT_DOUBLE_EQ(plant.plant_height_m, highest);
  EXPECT_GT(plant.plant_height_m, plant.collar_heights.back());
}

TEST(Plant, NoBladeGoesBelowTheGround) {
  for (uint64_t seed = 1; seed <= 30; ++seed) {
    const Plant plant = BuildSorghum(Field(), seed, Eigen::Vector3d::Zero());
    for (const auto& leaf : plant.leaves)
      for (const auto& p : leaf.midrib) EXPECT_GT(p.z(), 0.0) << "seed " << seed;
  }
}

TEST(Plant, SameSeedSameMeshOtherSeedOtherPlant) {
  const Plant a = BuildSorghum(Field(), 17, Eigen::Vector3d::Zero());
  const Plant b = BuildSorghum(Field(), 17, Eigen::Vector3d::Zero());
  const Plant c = BuildSorghum(Field(), 18, Eigen::Vector3d::Zero());
  ASSERT_EQ(a.mesh.positions.size(), b.mesh.positions.size());
  for (size_t i = 0; i < a.mesh.positions.size(); ++i) ASSERT_EQ(a.mesh.positions[i], b.mesh.positions[i]);
  EXPECT_EQ(a.TruthJson().dump(), b.TruthJson().dump());
  EXPECT_NE(a.TruthJson().dump(), c.TruthJson().dump());
}

TEST(Plant, LabelsAndPhytomers) {
  const Plant plant = BuildSorghum(Field(), 4, Eigen::Vector3d::Zero());
  std::vector<int> stem_triangles(plant.leaves.size() + 1, 0), leaf_triangles(plant.leaves.size() + 1, 0);
  for (size_t t = 0; t < plant.mesh.triangle_count(); ++t) {
    const int id = plant.mesh.triangle_phytomer[t];
    ASSERT_GE(id, 0);
    ASSERT_LE(id, static_cast<int>(plant.leaves.size()));
    if (plant.mesh.triangle_label[t] == Label::kStem) ++stem_triangles[id];
    if (plant.mesh.triangle_label[t] == Label::kLeaf) ++leaf_triangles[id];
  }
  for (size_t k = 1; k <= plant.leaves.size(); ++k) {
    EXPECT_GT(stem_triangles[k], 0) << "phytomer " << k << " has no stem section";
    EXPECT_GT(leaf_triangles[k], 0) << "phytomer " << k << " has no blade";
  }
  const Plant other = BuildSorghum(Field(), 4, Eigen::Vector3d(1, 0, 0), Label::kOtherPlant);
  for (size_t t = 0; t < other.mesh.triangle_count(); ++t) {
    EXPECT_EQ(other.mesh.triangle_label[t], Label::kOtherPlant);
    EXPECT_EQ(other.mesh.triangle_phytomer[t], 0);
  }
}

}  // namespace
}  // namespace phenopod::sim
