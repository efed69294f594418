// Local features against known answers: PCA normals on a plane and a cylinder, and FPFH against
// PCL's FPFHEstimationOMP on the same cloud and neighbourhoods.
#include <algorithm>
#include <random>

#include <gtest/gtest.h>
#include <pcl/features/fpfh_omp.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include "phenopod/segment/features.h"

namespace phenopod {
namespace {

// A wavy, noisy surface patch with normals: curved enough that every FPFH bin range is used.
void WavySurface(int n, unsigned seed, Points3f& p, Points3f& nrm) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-0.05f, 0.05f);
  for (int i = 0; i < n; ++i) {
    const float x = u(rng), y = u(rng);
    const float z = 0.01f * std::sin(60 * x) * std::cos(40 * y);
    const Eigen::Vector3f normal =
        Eigen::Vector3f(-0.6f * std::cos(60 * x) * std::cos(40 * y), 0.4f * std::sin(60 * x) * std::sin(40 * y), 1).normalized();
    p.emplace_back(x, y, z);
    nrm.push_back(normal);
  }
}

TEST(SegmentFeatures, FpfhMatchesPclFpfhEstimationOmp) {
  Points3f p, nrm;
  WavySurface(3000, 7, p, nrm);
  constexpr int k = 40;
  const Neighbourhoods nb = FindNeighbours(p, k);
  const std::vector<float> ours = ComputeFpfh(p, nrm, nb);

  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
  for (size_t i = 0; i < p.size(); ++i) {
    cloud->push_back(pcl::PointXYZ(p[i].x(), p[i].y(), p[i].z()));
    normals->push_back(pcl::Normal(nrm[i].x(), nrm[i].y(), nrm[i].z()));
  }
  pcl::FPFHEstimationOMP<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> fpfh(2);
  fpfh.setInputCloud(cloud);
  fpfh.setInputNormals(normals);
  fpfh.setSearchMethod(pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
  fpfh.setKSearch(k);
  pcl::PointCloud<pcl::FPFHSignature33> reference;
  fpfh.compute(reference);
  ASSERT_EQ(reference.size(), p.size());

  // Histogram entries are percentages (each third sums to 100). Float rounding in the binning
  // (a pair feature exactly on a bin edge) may move one pair of one neighbour's SPFH, so allow
  // a small absolute difference per bin and require the mean to be tiny.
  constexpr float kBinTolerance = 0.5f;      // percentage points, any single bin
  constexpr double kMeanTolerance = 1e-3;    // percentage points, mean over all bins
  double sum = 0;
  float worst = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    for (int b = 0; b < kFpfhBins; ++b) {
      const float d = std::abs(ours[i * kFpfhBins + b] - reference[i].histogram[b]);
      worst = std::max(worst, d);
      sum += d;
    }
  }
  EXPECT_LT(worst, kBinTolerance);
  EXPECT_LT(sum / (p.size() * kFpfhBins), kMeanTolerance);
  // Each third sums to 100.
  for (int part = 0; part < 3; ++part) {
    float s = 0;
    for (int b = 0; b < kFpfhBinsPerAngle; ++b) s += ours[part * kFpfhBinsPerAngle + b];
    EXPECT_NEAR(s, 100.0f, 1e-3f);
  }
}

// The grid k-nearest-neighbour search (with its tree fallback) against brute force, on a surface
// with a dense and a sparse part (cells too full, too empty and boundary cases) and on points
// stored in a spatial order, as the stage stores them.
TEST(SegmentFeatures, KnnMatchesBruteForce) {
  Points3f p, nrm;
  WavySurface(2500, 11, p, nrm);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0.2f, 0.6f);
  for (int i = 0; i < 300; ++i) p.emplace_back(u(rng), u(rng), u(rng));  // a sparse blob
  const std::vector<uint32_t> order = SpatialOrder(p);
  std::vector<uint32_t> sorted_order = order;
  std::sort(sorted_order.begin(), sorted_order.end());
  for (size_t i = 0; i < p.size(); ++i) ASSERT_EQ(sorted_order[i], i);  // a permutation
  Points3f q(p.size());
  for (size_t i = 0; i < p.size(); ++i) q[i] = p[order[i]];
  for (const Points3f* cloud : {&p, &q}) {
    for (int k : {1, 15, 125}) {
      const Neighbourhoods nb = FindNeighbours(*cloud, k);
      ASSERT_EQ(nb.size(), cloud->size());
      for (size_t i = 0; i < cloud->size(); ++i) {
        std::vector<float> brute;
        for (const auto& o : *cloud) {
          const Eigen::Vector3f d = (*cloud)[i] - o;
          brute.push_back(d.x() * d.x() + d.y() * d.y() + d.z() * d.z());
        }
        std::sort(brute.begin(), brute.end());
        ASSERT_EQ(nb.Count(i), static_cast<uint32_t>(k));
        for (int j = 0; j < k; ++j) {
          const uint32_t at = nb.offset[i] + static_cast<uint32_t>(j);
          // Exact: the k smallest squared distances, nearest first, each that of its index.
          ASSERT_EQ(nb.dist2[at], brute[static_cast<size_t>(j)]) << "point " << i << " k " << k << " rank " << j;
          const Eigen::Vector3f d = (*cloud)[i] - (*cloud)[nb.index[at]];
          ASSERT_EQ(nb.dist2[at], d.x() * d.x() + d.y() * d.y() + d.z() * d.z());
        }
      }
    }
  }
}

TEST(SegmentFeatures, RadiusNeighbourhoodsFindEveryPointWithin) {
  Points3f p, nrm;
  WavySurface(500, 3, p, nrm);
  const double r = 0.01;
  const Neighbourhoods nb = FindNeighbours(p, 0, r);
  for (size_t i = 0; i < p.size(); i += 37) {
    size_t brute = 0;
    for (const auto& q : p) brute += (q - p[i]).squaredNorm() <= r * r;
    EXPECT_EQ(nb.Count(i), brute) << i;
  }
}

TEST(SegmentFeatures, PcaNormalsAndCurvatureOnPlaneAndCylinder) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-1, 1);
  Points3f plane, cyl;
  for (int i = 0; i < 2000; ++i) plane.emplace_back(0.05f * u(rng), 0.05f * u(rng), 0.0f);
  const float radius = 0.01f;
  for (int i = 0; i < 4000; ++i) {
    const float a = static_cast<float>(M_PI) * u(rng);
    cyl.emplace_back(radius * std::cos(a), radius * std::sin(a), 0.1f * u(rng));
  }
  const SurfaceFeatures sp = PcaNormals(plane, FindNeighbours(plane, 15), nullptr, Eigen::Vector2f(0, 0));
  for (size_t i = 0; i < plane.size(); ++i) {
    EXPECT_NEAR(std::abs(sp.normals[i].z()), 1.0f, 1e-5f);
    EXPECT_LT(sp.curvature[i], 1e-6f);
  }
  // On the cylinder, normals point radially outwards from the xy axis (the orientation rule).
  const SurfaceFeatures sc = PcaNormals(cyl, FindNeighbours(cyl, 15), nullptr, Eigen::Vector2f(0, 0));
  // A 15-point patch on a 1 cm radius cylinder spans enough of the curvature, with random
  // sampling, to tilt its PCA plane by several degrees at a few points: bound the mean and the worst.
  constexpr double kMeanCos = 0.998;   // about 3.6 degrees
  constexpr float kWorstCos = 0.97f;   // about 14 degrees
  double mean = 0;
  for (size_t i = 0; i < cyl.size(); ++i) {
    const Eigen::Vector3f radial = Eigen::Vector3f(cyl[i].x(), cyl[i].y(), 0).normalized();
    const float c = sc.normals[i].dot(radial);
    EXPECT_GT(c, kWorstCos) << i;
    mean += c / cyl.size();
  }
  EXPECT_GT(mean, kMeanCos);
  // Curvature of the cylinder patch is clearly above the plane's.
  double mean_curv = 0;
  for (float c : sc.curvature) mean_curv += c / sc.curvature.size();
  EXPECT_GT(mean_curv, 1e-3);
}

TEST(SegmentFeatures, IsolatedPointGetsZeroHistogram) {
  Points3f p = {Eigen::Vector3f(0, 0, 0)};
  Points3f n = {Eigen::Vector3f(0, 0, 1)};
  const std::vector<float> f = ComputeFpfh(p, n, FindNeighbours(p, 10));
  for (float v : f) EXPECT_EQ(v, 0.0f);
}

}  // namespace
}  // namespace phenopod
