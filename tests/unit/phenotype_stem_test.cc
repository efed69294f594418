// Stem cylinders on synthetic geometry with known answers.
#include <gtest/gtest.h>

#include "phenopod/core/error.h"
#include "phenotype_synthetic.h"

namespace phenopod {
namespace {

using test::Sample;
using test::Stem;

constexpr double kSpacing = 0.002;
constexpr double kNoise = 0.0003;          // 0.3 mm along the normal
constexpr double kRadiusRelTol = 0.02;     // 2 % of the radius
constexpr double kCentreTol = 0.0007;      // 0.7 mm

PlantPoints StemPoints(const test::Surface& s, uint32_t seed = 1) {
  PlantPoints p;
  Sample(s, kSpacing, kNoise, LabelValue(Label::kStem), seed, &p);
  p.curvature.assign(p.position.size(), 0.0);
  return p;
}

TEST(PhenotypeStem, NoisyCylinderOfKnownRadius) {
  const double r = 0.008, h = 0.3;
  const PlantPoints p = StemPoints(Stem(r, h));
  const PhenotypeOptions o;
  const StemModel stem = FitStem(p, o, "test");
  ASSERT_FALSE(stem.empty());
  for (double z : {0.05, 0.15, 0.25}) {
    EXPECT_NEAR(stem.RadiusAt(z), r, kRadiusRelTol * r) << z;
    EXPECT_NEAR(stem.CentreAt(z).head<2>().norm(), 0.0, kCentreTol) << z;
    const auto d = StemDiameterAt(stem, p, z, 0.01, o);
    ASSERT_TRUE(d);
    EXPECT_NEAR(*d, 2 * r, kRadiusRelTol * 2 * r) << z;
  }
  EXPECT_NEAR(stem.base_z, 0.0, 0.003);
  EXPECT_NEAR(stem.top_z, h, 0.003);
  EXPECT_NEAR(stem.ArcLength(0.0, 0.2), 0.2, 0.001);
}

TEST(PhenotypeStem, BentTaperedStem) {
  // Radius from 10 mm to 6 mm over 40 cm; the top is 2.4 cm off the base axis.
  const double r0 = 0.010, h = 0.4, taper = 0.4, bend = 0.15;
  const PlantPoints p = StemPoints(Stem(r0, h, taper, bend), 2);
  const PhenotypeOptions o;
  const StemModel stem = FitStem(p, o, "test");
  for (double z : {0.06, 0.14, 0.2, 0.28, 0.34}) {
    const double r = r0 * (1 - taper * z / h);
    const auto d = StemDiameterAt(stem, p, z, 0.01, o);
    ASSERT_TRUE(d) << z;
    EXPECT_NEAR(*d, 2 * r, kRadiusRelTol * 2 * r) << z;
    EXPECT_NEAR(stem.RadiusAt(z), r, 0.05 * r) << z;  // the blended pieces average 8 cm of taper
    EXPECT_NEAR(stem.CentreAt(z).x(), bend * z * z, 0.001) << z;
    EXPECT_NEAR(stem.CentreAt(z).y(), 0.0, 0.001) << z;
  }
  // Arc length of (bend z^2, z) from 0.1 to 0.3, by quadrature of sqrt(1 + (2 bend z)^2).
  double truth = 0;
  for (int i = 0; i < 2000; ++i) {
    const double z = 0.1 + 0.2 * (i + 0.5) / 2000;
    truth += std::sqrt(1 + 4 * bend * bend * z * z) * 0.2 / 2000;
  }
  EXPECT_NEAR(stem.ArcLength(0.1, 0.3), truth, 0.002 * truth);
}

TEST(PhenotypeStem, StemLeaning20Degrees) {
  const double r = 0.008;
  const PlantPoints p = StemPoints(Stem(r, 0.35, 0, 0, 20), 3);
  const PhenotypeOptions o;
  const StemModel stem = FitStem(p, o, "test");
  const double tan20 = std::tan(20 * test::kPi / 180);
  for (double z : {0.05, 0.15, 0.25}) {
    EXPECT_NEAR(stem.CentreAt(z).x(), z * tan20, 0.001) << z;
    const auto d = StemDiameterAt(stem, p, z, 0.01, o);
    ASSERT_TRUE(d);
    EXPECT_NEAR(*d, 2 * r, kRadiusRelTol * 2 * r) << z;
  }
  EXPECT_NEAR(stem.TangentAt(0.15).z(), std::cos(20 * test::kPi / 180), 0.005);
}

TEST(PhenotypeStem, NoStemPointsIsBadInputNamingTheFile) {
  PlantPoints p;
  test::Sample(test::FlatLeaf(Eigen::Vector3d(0, 0, 0.1), 45, 0, 0.2, 0.04), kSpacing, 0, LabelValue(Label::kLeaf), 1, &p);
  try {
    FitStem(p, PhenotypeOptions{}, "WORK/segment/labels.ply");
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("WORK/segment/labels.ply"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("0 stem-labelled"), std::string::npos);
  }
}

TEST(PhenotypeStem, PlantWithoutStemPointsHasStatusNoStemAndNothingMeasured) {
  // A pod view whose stem is hidden behind a leaf: the plant is reported, not refused.
  PlantPoints p;
  test::Sample(test::FlatLeaf(Eigen::Vector3d(0, 0, 0.1), 45, 0, 0.2, 0.04), kSpacing, 0, LabelValue(Label::kLeaf), 1, &p);
  EstimateNormalsAndCurvature(p, 15, false);
  const PlantResult r = MeasurePlant(p, PhenotypeOptions{}, "WORK/segment/labels.ply");
  EXPECT_EQ(r.status, "no_stem");
  ASSERT_EQ(r.warnings.size(), 1u);
  EXPECT_NE(r.warnings[0].find("0 stem-labelled"), std::string::npos) << r.warnings[0];
  EXPECT_TRUE(r.phytomers.empty());
  EXPECT_FALSE(r.plant_height_m || r.stem_diameter_mean_m || r.internode_length_mean_m);
  EXPECT_EQ(r.point_phytomer.size(), p.position.size());
  const Json j = r.ToJson();
  EXPECT_TRUE(j["node_count"].is_null() && j["leaf_count"].is_null() && j["leaf_area_total_m2"].is_null());
}

TEST(PhenotypeStem, RadiusLimitsExcludeAStemTooThick) {
  // A 5 cm radius "stem" with the default 3 cm upper limit: no piece fits, and the message says
  // which limits.
  const PlantPoints p = StemPoints(Stem(0.05, 0.2), 4);
  try {
    FitStem(p, PhenotypeOptions{}, "labels.ply");
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("radius limits"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace phenopod
