// reconstruct evaluate's accuracy against a sparse, Poisson-sampled ground truth: a cloud exactly
// on the surface scores what PerfectCloudAccuracy predicts, so the `perfect_accuracy` figure
// (and the warning beside it) tells a reader when a low accuracy is the ground truth's sampling.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "phenopod/core/labels.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/ply_vectors.h"
#include "phenopod/reconstruct/evaluate.h"

namespace phenopod {
namespace {

// A flat 20 x 20 cm leaf at z = 0, sampled uniformly at random with one sample per spacing^2,
// as the simulator samples its ground truth.
PlyCloud FlatLeaf(double spacing, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 0.2);
  const size_t n = static_cast<size_t>(0.2 * 0.2 / (spacing * spacing));
  std::vector<Eigen::Vector3d> positions(n), normals(n, Eigen::Vector3d::UnitZ());
  for (auto& p : positions) p = Eigen::Vector3d(u(rng), u(rng), 0.0);
  PlyCloud cloud;
  SetPointColumns(cloud, positions, normals);
  cloud.SetColumn("label", PlyType::kUInt8, std::vector<double>(n, LabelValue(Label::kLeaf)));
  return cloud;
}

// The median neighbour distance of a Poisson process with one sample per spacing^2.
double PoissonMedianNeighbour(double spacing) { return spacing * std::sqrt(std::log(2.0) / M_PI); }

// Tolerances of the comparison: the formula ignores the square's border, where samples have
// fewer neighbours (about 4 % of the area within 2 mm of the edge).
constexpr double kPerfectAccuracyTolerance = 0.03;

TEST(ReconstructEvaluate, PerfectCloudOnSparseGroundTruthScoresThePredictedCeiling) {
  const PlyCloud cloud = FlatLeaf(0.0005, 1);  // a cloud exactly on the surface
  for (const double gt_spacing : {0.004, 0.001}) {
    const PlyCloud gt = FlatLeaf(gt_spacing, 2);
    const double s = PoissonMedianNeighbour(gt_spacing);
    const auto figures = EvaluateCloud(cloud, gt, {0.001, 0.002, 0.005}, s);
    for (const auto& f : figures) {
      EXPECT_NEAR(f.plant_accuracy, PerfectCloudAccuracy(f.tolerance_m, s), kPerfectAccuracyTolerance)
          << "gt spacing " << gt_spacing << ", tolerance " << f.tolerance_m;
    }
  }
  // The default 4 mm sampling cannot show 2 mm accuracy; 1 mm sampling can.
  EXPECT_LT(PerfectCloudAccuracy(0.002, PoissonMedianNeighbour(0.004)), 0.6);
  EXPECT_GT(PerfectCloudAccuracy(0.002, PoissonMedianNeighbour(0.001)), 0.99);
}

}  // namespace
}  // namespace phenopod
