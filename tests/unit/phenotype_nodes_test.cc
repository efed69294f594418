// Nodes from occluded collars on synthetic geometry with known answers.
#include <gtest/gtest.h>

#include "phenotype_synthetic.h"

namespace phenopod {
namespace {

using test::FlatLeaf;
using test::Sample;
using test::Stem;

constexpr double kSpacing = 0.002;
constexpr double kNodeTol = 0.01;  // extrapolated node height within 1 cm (the evaluation's gate is 2 cm)

// Two blades on the same side whose bases both miss the expanded shell (they start 7 mm from the
// stem surface, the reconstruction's hidden collar corner) and lie within the reach: a steep one
// (15 deg from vertical) at 5 cm and a flatter one (50 deg) 8 cm above it. Within the 3 cm reach
// the steep blade climbs past the upper blade's base, so along the axis the two bases form one
// cluster; as surfaces they are apart, and each gives a node, extrapolated back along its blade
// to the stem radius.
TEST(PhenotypeNodes, SameSideBasesChainedAlongTheAxisGiveTwoNodes) {
  const double r = 0.006, gap = 0.007;
  PlantPoints p;
  Sample(Stem(r, 0.3), kSpacing, 0.0, LabelValue(Label::kStem), 1, &p);
  const Eigen::Vector3d a0(r + gap, 0, 0.05), b0(r + gap, 0, 0.13);
  Sample(FlatLeaf(a0, 15, 0, 0.25, 0.03), kSpacing, 0.0, LabelValue(Label::kLeaf), 2, &p);
  Sample(FlatLeaf(b0, 50, 0, 0.2, 0.03), kSpacing, 0.0, LabelValue(Label::kLeaf), 3, &p);
  p.curvature.assign(p.position.size(), 0.0);
  // The blade lines meet the stem radius this far below their first point.
  const double za = a0.z() - gap / std::tan(15 * test::kPi / 180), zb = b0.z() - gap / std::tan(50 * test::kPi / 180);

  const PhenotypeOptions o;
  ASSERT_GT(o.node_reach_edge_m, 0.0);
  const StemModel stem = FitStem(p, o, "test");
  ASSERT_FALSE(stem.empty());
  const std::vector<Node> nodes = FindNodes(stem, p, o);
  ASSERT_EQ(nodes.size(), 2u);
  EXPECT_TRUE(nodes[0].extrapolated);
  EXPECT_TRUE(nodes[1].extrapolated);
  EXPECT_NEAR(nodes[0].z, za, kNodeTol);
  EXPECT_NEAR(nodes[1].z, zb, kNodeTol);
  for (const auto& n : nodes) EXPECT_GT(n.leaves.at(0).direction.x(), 0.9);

  // Clustered along the axis instead (nodes.reach_edge_m = 0), the two bases are one node.
  PhenotypeOptions axial = o;
  axial.node_reach_edge_m = 0;
  EXPECT_EQ(FindNodes(stem, p, axial).size(), 1u);
}

// A blade (30 deg from vertical) whose first 3 mm out from the stem surface are missing, as the
// hidden collar corner of a turntable reconstruction: its junction still lies in the shell, but
// the lowest shell points sit 5 mm above the collar. The base patch's line puts the node back at
// the collar (nodes.shell_base_height).
TEST(PhenotypeNodes, ShellNodeWithHiddenCornerTakesTheBaseLineHeight) {
  const double r = 0.006, gap = 0.003, angle = 30;
  PlantPoints p;
  Sample(Stem(r, 0.3), kSpacing, 0.0, LabelValue(Label::kStem), 1, &p);
  const Eigen::Vector3d a0(r + gap, 0, 0.10);
  Sample(FlatLeaf(a0, angle, 0, 0.25, 0.03), kSpacing, 0.0, LabelValue(Label::kLeaf), 2, &p);
  p.curvature.assign(p.position.size(), 0.0);
  const double collar = a0.z() - gap / std::tan(angle * test::kPi / 180);

  const PhenotypeOptions o;
  ASSERT_TRUE(o.node_shell_base_height);
  const StemModel stem = FitStem(p, o, "test");
  ASSERT_FALSE(stem.empty());
  const std::vector<Node> nodes = FindNodes(stem, p, o);
  ASSERT_EQ(nodes.size(), 1u);
  EXPECT_FALSE(nodes[0].extrapolated);
  EXPECT_NEAR(nodes[0].z, collar, 0.0015);

  PhenotypeOptions percentile = o;
  percentile.node_shell_base_height = false;
  const std::vector<Node> before = FindNodes(stem, p, percentile);
  ASSERT_EQ(before.size(), 1u);
  EXPECT_GT(before[0].z - collar, 0.004);
}

}  // namespace
}  // namespace phenopod
