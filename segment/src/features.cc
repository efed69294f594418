#include "phenopod/segment/features.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Eigenvalues>
#include <nanoflann.hpp>

#include "phenopod/core/error.h"
#include "phenopod/core/parallel.h"

namespace phenopod {
namespace {

struct CloudAdaptor {
  const Points3f& points;
  size_t kdtree_get_point_count() const { return points.size(); }
  float kdtree_get_pt(size_t i, size_t dim) const { return points[i][static_cast<int>(dim)]; }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};
using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, CloudAdaptor>,
                                                   CloudAdaptor, 3, uint32_t>;

// Points are processed in blocks so that one thread's queries stay close in memory.
constexpr int kBlock = 256;

}  // namespace

Neighbourhoods FindNeighbours(const Points3f& points, int k, double radius) {
  if (k < 1 && radius <= 0) throw InternalError("FindNeighbours: need k >= 1 or radius > 0");
  Neighbourhoods out;
  const size_t n = points.size();
  out.offset.assign(n + 1, 0);
  if (n == 0) return out;
  CloudAdaptor adaptor{points};
  KdTree tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  tree.buildIndex();
  const int blocks = static_cast<int>((n + kBlock - 1) / kBlock);
  if (radius <= 0) {
    const size_t kk = std::min<size_t>(static_cast<size_t>(k), n);
    out.index.resize(n * kk);
    out.dist2.resize(n * kk);
    for (size_t i = 0; i <= n; ++i) out.offset[i] = static_cast<uint32_t>(i * kk);
    ParallelFor(blocks, [&](int b) {
      const size_t end = std::min(n, static_cast<size_t>(b + 1) * kBlock);
      for (size_t i = static_cast<size_t>(b) * kBlock; i < end; ++i)
        tree.knnSearch(points[i].data(), kk, &out.index[i * kk], &out.dist2[i * kk]);
    });
    return out;
  }
  std::vector<std::vector<std::pair<uint32_t, float>>> lists(n);
  const float r2 = static_cast<float>(radius * radius);
  ParallelFor(blocks, [&](int b) {
    const size_t end = std::min(n, static_cast<size_t>(b + 1) * kBlock);
    for (size_t i = static_cast<size_t>(b) * kBlock; i < end; ++i)
      tree.radiusSearch(points[i].data(), r2, lists[i], nanoflann::SearchParams(32, 0.0f, true));
  });
  for (size_t i = 0; i < n; ++i) out.offset[i + 1] = out.offset[i] + static_cast<uint32_t>(lists[i].size());
  out.index.resize(out.offset[n]);
  out.dist2.resize(out.offset[n]);
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = 0; j < lists[i].size(); ++j) {
      out.index[out.offset[i] + j] = lists[i][j].first;
      out.dist2[out.offset[i] + j] = lists[i][j].second;
    }
  }
  return out;
}

Neighbourhoods FirstNeighbours(const Neighbourhoods& in, int k) {
  Neighbourhoods out;
  const size_t n = in.size();
  out.offset.assign(n + 1, 0);
  for (size_t i = 0; i < n; ++i)
    out.offset[i + 1] = out.offset[i] + std::min<uint32_t>(in.Count(i), static_cast<uint32_t>(k));
  out.index.resize(out.offset[n]);
  out.dist2.resize(out.offset[n]);
  for (size_t i = 0; i < n; ++i) {
    std::copy_n(in.index.begin() + in.offset[i], out.Count(i), out.index.begin() + out.offset[i]);
    std::copy_n(in.dist2.begin() + in.offset[i], out.Count(i), out.dist2.begin() + out.offset[i]);
  }
  return out;
}

SurfaceFeatures PcaNormals(const Points3f& points, const Neighbourhoods& nb, const Points3f* orient,
                           const Eigen::Vector2f& axis_xy) {
  const size_t n = points.size();
  SurfaceFeatures out;
  out.normals.resize(n);
  out.curvature.resize(n);
  const int blocks = static_cast<int>((n + kBlock - 1) / kBlock);
  ParallelFor(blocks, [&](int b) {
    const size_t end = std::min(n, static_cast<size_t>(b + 1) * kBlock);
    for (size_t i = static_cast<size_t>(b) * kBlock; i < end; ++i) {
      const uint32_t count = nb.Count(i);
      const uint32_t* idx = &nb.index[nb.offset[i]];
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      for (uint32_t j = 0; j < count; ++j) mean += points[idx[j]].cast<double>();
      mean /= std::max<uint32_t>(count, 1);
      Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
      for (uint32_t j = 0; j < count; ++j) {
        const Eigen::Vector3d d = points[idx[j]].cast<double>() - mean;
        cov.noalias() += d * d.transpose();
      }
      Eigen::Vector3f normal(0, 0, 1);
      float curvature = 0;
      if (count >= 3) {
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
        eig.computeDirect(cov);
        const Eigen::Vector3d ev = eig.eigenvalues().cwiseMax(0.0);
        normal = eig.eigenvectors().col(0).cast<float>().normalized();
        const double sum = ev.sum();
        curvature = sum > 0 ? static_cast<float>(ev[0] / sum) : 0.0f;
      }
      bool flip;
      if (orient != nullptr) {
        flip = normal.dot((*orient)[i]) < 0;
      } else {
        const Eigen::Vector2f out_dir = points[i].head<2>() - axis_xy;
        flip = normal.head<2>().dot(out_dir) < 0;
      }
      out.normals[i] = flip ? Eigen::Vector3f(-normal) : normal;
      out.curvature[i] = curvature;
    }
  });
  return out;
}

bool PairFeatures(const Eigen::Vector3f& p1, const Eigen::Vector3f& n1, const Eigen::Vector3f& p2,
                  const Eigen::Vector3f& n2, float& f1, float& f2, float& f3) {
  Eigen::Vector3f dp = p2 - p1;
  const float f4 = dp.norm();
  if (f4 == 0.0f) return false;
  Eigen::Vector3f u = n1, t = n2;
  const float angle1 = n1.dot(dp) / f4;
  const float angle2 = n2.dot(dp) / f4;
  // PCL compares acos(|angle1|) > acos(|angle2|); acos is decreasing, so this is the same test
  // without two acos calls per pair (they can differ only where float acos rounds to a tie).
  if (std::fabs(angle1) < std::fabs(angle2)) {
    u = n2;
    t = n1;
    dp = -dp;
    f3 = -angle2;
  } else {
    f3 = angle1;
  }
  Eigen::Vector3f v = dp.cross(u);
  const float v_norm = v.norm();
  if (v_norm == 0.0f) return false;
  v /= v_norm;
  const Eigen::Vector3f w = u.cross(v);
  f2 = v.dot(t);
  f1 = std::atan2(w.dot(t), u.dot(t));
  return true;
}

std::vector<float> ComputeFpfh(const Points3f& points, const Points3f& normals,
                               const Neighbourhoods& nb) {
  const size_t n = points.size();
  constexpr int B = kFpfhBinsPerAngle;
  constexpr float kInvTwoPi = static_cast<float>(1.0 / (2.0 * M_PI));
  std::vector<float> spfh(n * kFpfhBins, 0.0f);
  const int blocks = static_cast<int>((n + kBlock - 1) / kBlock);
  auto bin = [](float v) { return std::clamp(static_cast<int>(std::floor(v)), 0, B - 1); };
  ParallelFor(blocks, [&](int b) {
    const size_t end = std::min(n, static_cast<size_t>(b + 1) * kBlock);
    for (size_t i = static_cast<size_t>(b) * kBlock; i < end; ++i) {
      const uint32_t count = nb.Count(i);
      if (count < 2) continue;
      const uint32_t* idx = &nb.index[nb.offset[i]];
      float* h = &spfh[i * kFpfhBins];
      const float incr = 100.0f / static_cast<float>(count - 1);
      for (uint32_t j = 0; j < count; ++j) {
        if (idx[j] == i) continue;
        float f1, f2, f3;
        if (!PairFeatures(points[i], normals[i], points[idx[j]], normals[idx[j]], f1, f2, f3)) continue;
        h[bin(B * ((f1 + static_cast<float>(M_PI)) * kInvTwoPi))] += incr;
        h[B + bin(B * ((f2 + 1.0f) * 0.5f))] += incr;
        h[2 * B + bin(B * ((f3 + 1.0f) * 0.5f))] += incr;
      }
    }
  });
  std::vector<float> fpfh(n * kFpfhBins, 0.0f);
  ParallelFor(blocks, [&](int b) {
    const size_t end = std::min(n, static_cast<size_t>(b + 1) * kBlock);
    for (size_t i = static_cast<size_t>(b) * kBlock; i < end; ++i) {
      float acc[kFpfhBins] = {};
      for (uint32_t j = nb.offset[i]; j < nb.offset[i + 1]; ++j) {
        if (nb.dist2[j] == 0) continue;  // the query itself (and exact duplicates), as PCL
        const float w = 1.0f / nb.dist2[j];
        const float* s = &spfh[static_cast<size_t>(nb.index[j]) * kFpfhBins];
        for (int d = 0; d < kFpfhBins; ++d) acc[d] += s[d] * w;
      }
      float* out = &fpfh[i * kFpfhBins];
      for (int part = 0; part < 3; ++part) {
        double sum = 0;
        for (int d = 0; d < B; ++d) sum += acc[part * B + d];
        const double scale = sum != 0 ? 100.0 / sum : 0.0;
        for (int d = 0; d < B; ++d) out[part * B + d] = static_cast<float>(acc[part * B + d] * scale);
      }
    }
  });
  return fpfh;
}

}  // namespace phenopod
