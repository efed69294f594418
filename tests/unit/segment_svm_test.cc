// The batched SVM predictor against libsvm's svm_predict and svm_predict_probability; the model
// file's layout check and missing-file message; PR-AUC on known cases.
#include <random>

#include <gtest/gtest.h>

#include "phenopod/core/error.h"
#include "phenopod/segment/svm.h"
#include "test_support.h"

namespace phenopod {
namespace {

void Blobs(int n, unsigned seed, FeatureMatrix& x, std::vector<bool>& y) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0, 1);
  x.resize(n, 5);
  y.resize(n);
  for (int i = 0; i < n; ++i) {
    y[i] = i % 3 == 0;
    for (int c = 0; c < 5; ++c) x(i, c) = g(rng) * (c + 1) + (y[i] ? 1.2f : 0.0f) * (c % 2 ? 1 : -1);
  }
}

TEST(SegmentSvm, FastPredictEqualsLibsvm) {
  FeatureMatrix x, t;
  std::vector<bool> y, yt;
  Blobs(1500, 1, x, y);
  Blobs(3000, 2, t, yt);
  SvmTrainParams p;
  p.gamma = 0.5;
  p.C = 3;
  SvmModel m = SvmModel::Train(x, y, p, "test-layout", {"a", "b", "c", "d", "e"});
  ASSERT_GT(m.support_vectors(), 10);
  std::vector<double> prob_libsvm;
  const std::vector<bool> libsvm = m.LibsvmPredict(t, &prob_libsvm);
  const std::vector<double> dec = m.Decision(t);
  size_t correct = 0;
  for (Eigen::Index i = 0; i < t.rows(); ++i) {
    EXPECT_EQ(dec[i] > 0, libsvm[i]) << i << " decision " << dec[i];
    // libsvm couples the pairwise probability iteratively (tolerance 0.005 / k): close, not equal.
    constexpr double kProbTolerance = 1e-2;
    EXPECT_NEAR(m.ProbabilityStem(dec[i]), prob_libsvm[i], kProbTolerance) << i;
    correct += libsvm[i] == yt[i];
  }
  // The float path, fused AVX2 kernel and Eigen expressions alike, against double evaluated as
  // libsvm does: decision values close, signs identical.
  const std::vector<double> exact = m.DecisionExact(t);
  for (bool avx2 : {true, false}) {
    m.set_use_avx2(avx2);
    SvmModel::DecisionStats stats;
    const std::vector<double> fast = m.Decision(t, &stats);
    constexpr double kDecisionTolerance = 1e-4;
    for (size_t i = 0; i < fast.size(); ++i) {
      EXPECT_NEAR(fast[i], exact[i], kDecisionTolerance) << i << " avx2 " << avx2;
      EXPECT_EQ(fast[i] > 0, libsvm[i]) << i << " avx2 " << avx2;
    }
    EXPECT_LT(stats.double_rows, fast.size() / 10) << "the float bound should rarely reach 0";
  }
  m.set_use_avx2(true);
  // Overlapping blobs: a sanity bound on the classifier, not the point of the test.
  EXPECT_GT(double(correct) / t.rows(), 0.7);
}

TEST(SegmentSvm, SaveLoadRoundTripAndLayoutRefusal) {
  test::TempDir dir;
  FeatureMatrix x;
  std::vector<bool> y;
  Blobs(600, 3, x, y);
  SvmTrainParams p;
  const SvmModel m = SvmModel::Train(x, y, p, "fpfh33[k=125]+mode_distance[whole]", {"a", "b", "c", "d", "e"});
  const auto path = dir.path() / "m.model";
  m.Save(path, {{"note", "test"}});
  const SvmModel back = SvmModel::Load(path, "fpfh33[k=125]+mode_distance[whole]");
  EXPECT_EQ(back.Decision(x), m.Decision(x));
  try {
    SvmModel::Load(path, "fpfh33[k=60]");
    FAIL() << "a model of another layout was accepted";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("fpfh33[k=125]+mode_distance[whole]"), std::string::npos) << what;
    EXPECT_NE(what.find("fpfh33[k=60]"), std::string::npos) << what;
    EXPECT_NE(what.find("m.model"), std::string::npos) << what;
  }
  try {
    SvmModel::Load(dir.path() / "absent.model", "");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("does not exist"), std::string::npos) << e.what();
  }
  test::WriteBytes(dir.path() / "bad.model", "{\"format\": \"phenopod.segment_model\", \"version\": 2}");
  EXPECT_THROW(SvmModel::Load(dir.path() / "bad.model", ""), InputError);
}

TEST(SegmentSvm, PrAucKnownCases) {
  EXPECT_DOUBLE_EQ(PrAuc({3, 2, 1, 0}, {true, true, false, false}), 1.0);
  // Ranking: pos, neg, pos, neg -> AP = 0.5 * 1 + 0.5 * (2/3).
  EXPECT_NEAR(PrAuc({3, 2, 1, 0}, {true, false, true, false}), 0.5 + 1.0 / 3.0, 1e-12);
}

}  // namespace
}  // namespace phenopod
