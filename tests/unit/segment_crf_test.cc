// The permutohedral lattice against exact Gaussian filtering, the lattice mean field against
// brute-force O(N^2) mean field, and the CRF repairing a noisy labelling of a stem and a leaf.
#include <random>

#include <gtest/gtest.h>

#include "phenopod/segment/crf.h"

namespace phenopod {
namespace {

TEST(SegmentCrf, LatticeApproximatesNormalisedGaussianFilter) {
  std::mt19937 rng(2);
  std::uniform_real_distribution<float> u(0, 4);
  for (int d : {3, 6}) {
    const int n = 1500;
    std::vector<float> f(n * d), v(n);
    for (auto& x : f) x = u(rng);
    for (auto& x : v) x = u(rng) / 4;
    const PermutohedralLattice lattice(f, d);
    const std::vector<float> num = lattice.Filter(v, 1), den = lattice.Filter(std::vector<float>(n, 1.0f), 1);
    double err = 0;
    for (int i = 0; i < n; ++i) {
      double s = 0, w = 0;
      for (int j = 0; j < n; ++j) {
        double d2 = 0;
        for (int c = 0; c < d; ++c) d2 += (f[i * d + c] - f[j * d + c]) * (f[i * d + c] - f[j * d + c]);
        const double k = std::exp(-0.5 * d2);
        s += k * v[j];
        w += k;
      }
      err += std::abs(num[i] / den[i] - s / w);
    }
    // The lattice is an approximation (Adams et al. report a few per cent); the values lie in
    // [0, 1], so a mean absolute error of the normalised filter below 0.03 is a close match.
    constexpr double kMeanAbsTolerance = 0.03;
    EXPECT_LT(err / n, kMeanAbsTolerance) << "d = " << d;
  }
}

// A vertical stem (cylinder) with a horizontal leaf attached, noisy SVM probabilities.
void StemAndLeaf(int n, unsigned seed, std::vector<Eigen::Vector3f>& p, std::vector<Eigen::Vector3f>& nrm,
                 std::vector<bool>& stem) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  for (int i = 0; i < n; ++i) {
    if (i % 2 == 0) {
      const float a = 2 * static_cast<float>(M_PI) * u(rng);
      p.emplace_back(0.01f * std::cos(a), 0.01f * std::sin(a), 0.3f * u(rng));
      nrm.emplace_back(std::cos(a), std::sin(a), 0.0f);
      stem.push_back(true);
    } else {
      p.emplace_back(0.01f + 0.25f * u(rng), 0.04f * (u(rng) - 0.5f), 0.15f);
      nrm.emplace_back(0.0f, 0.0f, 1.0f);
      stem.push_back(false);
    }
  }
}

std::vector<float> NoisyProbabilities(const std::vector<bool>& stem, unsigned seed, double flip) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  std::vector<float> prob(stem.size());
  for (size_t i = 0; i < stem.size(); ++i) {
    const bool says_stem = (u(rng) < flip) ? !stem[i] : stem[i];
    prob[i] = says_stem ? 0.6f + 0.3f * u(rng) : 0.1f + 0.3f * u(rng);
  }
  return prob;
}

double Accuracy(const std::vector<float>& q, const std::vector<bool>& stem) {
  size_t ok = 0;
  for (size_t i = 0; i < q.size(); ++i) ok += (q[i] > 0.5f) == stem[i];
  return double(ok) / double(q.size());
}

TEST(SegmentCrf, LatticeMeanFieldMatchesBruteForce) {
  std::vector<Eigen::Vector3f> p, nrm;
  std::vector<bool> stem;
  StemAndLeaf(1200, 4, p, nrm, stem);
  const std::vector<float> prob = NoisyProbabilities(stem, 5, 0.2);
  CrfOptions o;
  o.theta_p = 0.02;
  o.theta_pn = 0.03;
  const std::vector<float> fast = DenseCrf(p, nrm, prob, o).q_stem;
  const std::vector<float> exact = BruteForceMeanField(p, nrm, prob, o);
  double diff = 0;
  size_t agree = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    diff += std::abs(fast[i] - exact[i]);
    agree += (fast[i] > 0.5f) == (exact[i] > 0.5f);
  }
  constexpr double kMeanMarginalTolerance = 0.03;
  constexpr double kLabelAgreement = 0.98;
  EXPECT_LT(diff / p.size(), kMeanMarginalTolerance);
  EXPECT_GT(double(agree) / p.size(), kLabelAgreement);
}

TEST(SegmentCrf, ImprovesANoisyLabelling) {
  std::vector<Eigen::Vector3f> p, nrm;
  std::vector<bool> stem;
  StemAndLeaf(20000, 6, p, nrm, stem);
  const std::vector<float> prob = NoisyProbabilities(stem, 7, 0.25);
  const double before = Accuracy(prob, stem);
  CrfOptions o;
  const CrfResult r = DenseCrf(p, nrm, prob, o);
  const double after = Accuracy(r.q_stem, stem);
  EXPECT_NEAR(before, 0.75, 0.02);
  EXPECT_GT(after, 0.95) << "before " << before;
  EXPECT_GT(r.lattice_points_smooth, 0u);
}

TEST(SegmentCrf, ZeroIterationsIsTheInput) {
  std::vector<Eigen::Vector3f> p = {{0, 0, 0}, {1, 0, 0}}, n = {{0, 0, 1}, {0, 0, 1}};
  CrfOptions o;
  o.iterations = 0;
  EXPECT_EQ(DenseCrf(p, n, {0.2f, 0.9f}, o).q_stem, (std::vector<float>{0.2f, 0.9f}));
}

}  // namespace
}  // namespace phenopod
