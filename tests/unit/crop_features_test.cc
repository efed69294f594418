// segment crop's features against known answers: the pixel-window neighbour search equals PCL's
// kd-tree radius search exactly; curvature of a plane and of a sphere; API; the sparse-noise
// filter; bad frames.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "phenopod/segment/crop.h"
#include "phenopod/simulate/random.h"
#include "unit/test_support.h"

namespace phenopod::crop {
namespace {

constexpr int kW = 176, kH = 144;
constexpr double kF = 223;
constexpr float kCurvatureTolerance = 1e-4f;  // float moments vs the same formula

// A frame whose pixel (u, v) sees depth(u, v) along its pinhole ray.
template <class Depth>
Frame MakeFrame(Depth depth) {
  Frame f;
  f.width = kW;
  f.height = kH;
  const size_t n = f.size();
  f.x.resize(n);
  f.y.resize(n);
  f.z.resize(n);
  f.amplitude.assign(n, 100.0f);
  f.valid.assign(n, 1);
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u) {
      const size_t i = static_cast<size_t>(v) * kW + u;
      const double z = depth(u, v);
      f.z[i] = static_cast<float>(z);
      f.x[i] = static_cast<float>((u + 0.5 - kW / 2.0) / kF * z);
      f.y[i] = static_cast<float>((v + 0.5 - kH / 2.0) / kF * z);
    }
  return f;
}

TEST(CropFeatures, WindowSearchEqualsPclRadiusSearch) {
  sim::Rng rng(7);
  // A tilted plane at 0.6-1.0 m with a 3 cm step, noise and a few far outliers.
  Frame f = MakeFrame([&](int u, int v) {
    double z = 0.6 + 0.4 * v / kH + (u > 90 ? 0.03 : 0.0) + rng.Normal(0, 0.004);
    if (rng.Bernoulli(0.01)) z *= rng.Uniform(0.5, 1.5);
    return z;
  });
  for (size_t i = 0; i < f.size(); i += 97) {
    f.valid[i] = 0;
    f.x[i] = f.y[i] = f.z[i] = std::nanf("");
  }
  CropOptions o;
  Features ours, pcl;
  ComputeNeighbours(f, o, &ours);
  ComputeNeighboursPcl(f, o, &pcl);
  EXPECT_NEAR(ours.focal_px, kF, 0.5);
  size_t total = 0;
  for (size_t i = 0; i < f.size(); ++i) {
    ASSERT_EQ(ours.nc[i], pcl.nc[i]) << "pixel " << i;
    total += ours.nc[i];
    std::vector<int32_t> a(ours.adj.begin() + ours.start[i], ours.adj.begin() + ours.start[i + 1]);
    std::vector<int32_t> b(pcl.adj.begin() + pcl.start[i], pcl.adj.begin() + pcl.start[i + 1]);
    std::sort(a.begin(), a.end());
    std::sort(b.begin(), b.end());
    ASSERT_EQ(a, b) << "pixel " << i;
    ASSERT_EQ(std::isnan(ours.curvature[i]), std::isnan(pcl.curvature[i]));
    if (!std::isnan(ours.curvature[i])) {
      ASSERT_NEAR(ours.curvature[i], pcl.curvature[i], kCurvatureTolerance);
    }
  }
  EXPECT_GT(total, f.size() * 3) << "the test frame should have neighbours";
}

// Points so close that their window is capped by max_window (here a band at 0.3 m next to one
// at 0.9 m): the graph is PCL's radius graph restricted to pixel offsets within max_window, and
// symmetric (SearchSymmetric handles capped and uncapped ends alike).
TEST(CropFeatures, CappedWindowsKeepTheRadiusPairsWithinTheWindow) {
  sim::Rng rng(5);
  Frame f = MakeFrame([&](int u, int) { return (u < 60 ? 0.3 : 0.9) + rng.Normal(0, 0.002); });
  CropOptions o;
  o.max_window_px = 5;
  Features ours, pcl;
  ComputeNeighbours(f, o, &ours);
  ComputeNeighboursPcl(f, o, &pcl);
  size_t dropped = 0, kept = 0;
  for (size_t i = 0; i < f.size(); ++i) {
    std::vector<int32_t> expected;
    for (int32_t k = pcl.start[i]; k < pcl.start[i + 1]; ++k) {
      const int32_t j = pcl.adj[static_cast<size_t>(k)];
      const int du = j % kW - static_cast<int>(i % kW), dv = j / kW - static_cast<int>(i / kW);
      if (std::abs(du) <= o.max_window_px && std::abs(dv) <= o.max_window_px) expected.push_back(j);
      else ++dropped;
    }
    std::sort(expected.begin(), expected.end());
    const std::vector<int32_t> got(ours.adj.begin() + ours.start[i], ours.adj.begin() + ours.start[i + 1]);
    ASSERT_EQ(got, expected) << "pixel " << i;  // sorted: pixel order
    kept += got.size();
  }
  EXPECT_GT(dropped, 0u) << "the close band should have neighbours beyond the capped window";
  EXPECT_GT(kept, f.size() * 3);
}

TEST(CropFeatures, CurvatureOnlyWhereWantedEqualsTheFullPass) {
  sim::Rng rng(11);
  const Frame f = MakeFrame([&](int u, int v) { return 0.7 + 0.3 * v / kH + 0.02 * std::sin(u * 0.2) + rng.Normal(0, 0.003); });
  CropOptions o;
  Features full, lazy;
  ComputeNeighbours(f, o, &full);
  ComputeNeighbours(f, o, &lazy, false);
  std::vector<uint8_t> wanted(f.size(), 0);
  for (size_t i = 0; i < f.size(); i += 3) wanted[i] = 1;
  ComputeCurvature(f, o, wanted, &lazy);
  EXPECT_EQ(lazy.nc, full.nc);
  ASSERT_EQ(lazy.start.back(), full.start.back());
  EXPECT_TRUE(std::equal(lazy.adj.begin(), lazy.adj.begin() + lazy.start.back(), full.adj.begin()));
  size_t defined = 0;
  for (size_t i = 0; i < f.size(); ++i) {
    if (!wanted[i]) {
      ASSERT_TRUE(std::isnan(lazy.curvature[i])) << "pixel " << i;
      continue;
    }
    ASSERT_EQ(std::isnan(lazy.curvature[i]), std::isnan(full.curvature[i])) << "pixel " << i;
    if (!std::isnan(full.curvature[i])) {
      ASSERT_EQ(lazy.curvature[i], full.curvature[i]) << "pixel " << i;  // the same computation
      ++defined;
    }
  }
  EXPECT_GT(defined, f.size() / 4);
  // delta against an independent eigen-decomposition (Eigen's iterative solver, double) of the
  // covariance of each point and its neighbours.
  for (size_t i = 0; i < f.size(); i += 7) {
    if (std::isnan(full.curvature[i])) continue;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    std::vector<Eigen::Vector3d> pts{{f.x[i], f.y[i], f.z[i]}};
    for (int32_t k = full.start[i]; k < full.start[i + 1]; ++k) {
      const size_t j = static_cast<size_t>(full.adj[static_cast<size_t>(k)]);
      pts.emplace_back(f.x[j], f.y[j], f.z[j]);
    }
    for (const auto& p : pts) mean += p;
    mean /= static_cast<double>(pts.size());
    Eigen::Matrix3d c = Eigen::Matrix3d::Zero();
    for (const auto& p : pts) c += (p - mean) * (p - mean).transpose();
    c /= static_cast<double>(pts.size());
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(c);
    ASSERT_NEAR(full.curvature[i], es.eigenvalues()(0) / c.trace(), kCurvatureTolerance) << "pixel " << i;
  }
}

TEST(CropFeatures, CurvatureOfPlaneAndSphere) {
  CropOptions o;
  Features plane_f, sphere_f;
  const Frame plane = MakeFrame([](int, int) { return 0.8; });
  ComputeNeighbours(plane, o, &plane_f);
  const size_t centre = static_cast<size_t>(kH / 2) * kW + kW / 2;
  EXPECT_LT(plane_f.curvature[centre], 1e-4f);
  // ~4 mm pixels, 10 mm radius: about pi (10/3.6)^2 - 1 = 23 neighbours on a facing plane.
  EXPECT_GE(plane_f.nc[centre], 18);
  EXPECT_LE(plane_f.nc[centre], 28);
  // Isotropic noise of sigma comparable to the radius: delta near its maximum 1/3 is not
  // reachable on a surface; it stays well above the plane's.
  sim::Rng rng(3);
  const Frame rough = MakeFrame([&](int, int) { return 0.8 + rng.Normal(0, 0.006); });
  ComputeNeighbours(rough, o, &sphere_f);
  EXPECT_GT(sphere_f.curvature[centre] > 0 ? sphere_f.curvature[centre] : 0, 0.02f);
  EXPECT_LT(sphere_f.nc[centre], plane_f.nc[centre]);
}

TEST(CropFeatures, ApiIsThePercentileWithinTheColumn) {
  Frame f = MakeFrame([](int, int) { return 0.8; });
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u) f.amplitude[static_cast<size_t>(v) * kW + u] = static_cast<float>(v);  // rank = row
  Features feat;
  ComputeApi(f, &feat);
  EXPECT_FLOAT_EQ(feat.api[0], 0.0f);
  EXPECT_NEAR(feat.api[static_cast<size_t>(72) * kW + 5], 72.0 / kH, 1e-6);
  EXPECT_NEAR(feat.api[static_cast<size_t>(kH - 1) * kW + 9], (kH - 1.0) / kH, 1e-6);
}

TEST(CropFeatures, SparseRegionsUnderFourPointsAreRemoved) {
  // Background far away (invalid), a 3-point cluster and a 4-point cluster.
  Frame f = MakeFrame([](int, int) { return 1.2; });
  std::fill(f.valid.begin(), f.valid.end(), 0);
  auto set = [&](int u, int v, double z) {
    const size_t i = static_cast<size_t>(v) * kW + u;
    f.valid[i] = 1;
    f.z[i] = static_cast<float>(z);
    f.x[i] = static_cast<float>((u + 0.5 - kW / 2.0) / kF * z);
    f.y[i] = static_cast<float>((v + 0.5 - kH / 2.0) / kF * z);
  };
  for (int k = 0; k < 3; ++k) set(20 + k, 20, 0.8);
  for (int k = 0; k < 4; ++k) set(60 + k, 60, 0.8);
  for (size_t i = 0; i < f.size(); ++i)
    if (!f.valid[i]) f.x[i] = f.y[i] = f.z[i] = std::nanf("");
  CropOptions o;
  Features feat;
  ComputeNeighbours(f, o, &feat);
  RemoveSparseRegions(o, feat, &f);
  EXPECT_EQ(f.valid[static_cast<size_t>(20) * kW + 21], 0);
  EXPECT_EQ(f.valid[static_cast<size_t>(60) * kW + 61], 1);
}

TEST(CropFeatures, BadFramesNameTheFileAndTheProblem) {
  CropOptions o;
  PcdCloud c;
  c.width = 10;
  c.height = 10;
  c.field_names = {"x", "y", "z", "intensity"};
  c.fields.assign(4, std::vector<double>(100, 1.0));
  const std::filesystem::path file = "frames/f0001.pcd";
  EXPECT_TRUE(test::FailsWithInputError([&] { FrameFromCloud(c, file, o); }, file, {"frame is 10x10, expected 176x144"}));
  c.width = kW;
  c.height = kH;
  c.field_names = {"x", "y", "z"};
  c.fields.assign(3, std::vector<double>(c.size(), 1.0));
  EXPECT_TRUE(test::FailsWithInputError([&] { FrameFromCloud(c, file, o); }, file, {"no 'intensity' field"}));
  c.field_names = {"x", "y", "z", "intensity"};
  c.fields.assign(4, std::vector<double>(c.size(), std::nan("")));
  EXPECT_TRUE(test::FailsWithInputError([&] { FrameFromCloud(c, file, o); }, file, {"NaN or zero everywhere"}));
  c.fields.assign(4, std::vector<double>(c.size(), 0.0));
  EXPECT_TRUE(test::FailsWithInputError([&] { FrameFromCloud(c, file, o); }, file, {"NaN or zero everywhere"}));
}

}  // namespace
}  // namespace phenopod::crop

namespace phenopod::crop {
namespace {

// LabelRuns8 against OpenCV's 8-connected labelling: the same components, numbered by their
// first pixel in raster order; on random masks of every density and on blobs.
TEST(CropRegions, RunLabellingEqualsOpenCvComponents) {
  sim::Rng rng(17);
  for (int trial = 0; trial < 60; ++trial) {
    const int w = trial % 3 == 0 ? kW : 5 + trial, h = trial % 3 == 0 ? kH : 3 + trial / 2;
    std::vector<uint8_t> mask(static_cast<size_t>(w) * h);
    const double density = (trial % 10) / 10.0 + 0.05;
    if (trial % 2) {
      for (auto& m : mask) m = rng.Uniform() < density;
    } else {  // discs, touching and not
      std::fill(mask.begin(), mask.end(), 0);
      for (int d = 0; d < 12; ++d) {
        const double cu = rng.Uniform() * w, cv = rng.Uniform() * h, r = 1 + rng.Uniform() * 6;
        for (int v = 0; v < h; ++v)
          for (int u = 0; u < w; ++u)
            if ((u - cu) * (u - cu) + (v - cv) * (v - cv) <= r * r) mask[static_cast<size_t>(v) * w + u] = 1;
      }
    }
    cv::Mat ref;
    const int count = cv::connectedComponents(cv::Mat(h, w, CV_8U, mask.data()), ref, 8, CV_32S);
    Runs runs;
    LabelRuns8(mask.data(), w, h, &runs);
    ASSERT_EQ(runs.count, count) << "trial " << trial;
    std::vector<int32_t> ours(mask.size(), 0);
    for (size_t k = 0; k < runs.size(); ++k)
      for (int32_t i = runs.begin[k]; i < runs.end[k]; ++i) ours[static_cast<size_t>(i)] = runs.label[k];
    // The same partition, and components numbered in the order of their first pixel.
    std::vector<int32_t> to_ref(static_cast<size_t>(count), -1), to_ours(static_cast<size_t>(count), -1);
    int32_t next = 1;
    for (size_t i = 0; i < mask.size(); ++i) {
      const int32_t a = ours[i], b = ref.ptr<int32_t>(0)[i];
      ASSERT_EQ(a == 0, b == 0) << "trial " << trial << " pixel " << i;
      if (!a) continue;
      if (to_ref[static_cast<size_t>(a)] < 0) {
        ASSERT_EQ(a, next++) << "trial " << trial;
        ASSERT_LT(to_ours[static_cast<size_t>(b)], 0) << "trial " << trial;
        to_ref[static_cast<size_t>(a)] = b;
        to_ours[static_cast<size_t>(b)] = a;
      }
      ASSERT_EQ(to_ref[static_cast<size_t>(a)], b) << "trial " << trial << " pixel " << i;
    }
  }
}

}  // namespace
}  // namespace phenopod::crop
