#include "phenopod/segment/features.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>
#include <limits>
#include <numeric>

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

// Spreads the low 10 bits of v to every third bit (Morton interleave).
uint32_t Spread3(uint32_t v) {
  v &= 0x3ff;
  v = (v | (v << 16)) & 0x030000ff;
  v = (v | (v << 8)) & 0x0300f00f;
  v = (v | (v << 4)) & 0x030c30c3;
  v = (v | (v << 2)) & 0x09249249;
  return v;
}

// Exact k nearest neighbours (kk per point) by a uniform grid, for the points the tree search
// does not need: cells about the median k-th neighbour distance wide; each cell's queries share
// one candidate list (the points of the 3x3x3 cells around it), take the kk smallest
// (distance, index) pairs of it, and keep them when the kk-th is nearer than the block's boundary
// (then no point outside can be nearer). Queries that fail that, or whose block holds too few or
// too many candidates, go through the tree. The distances are computed as nanoflann's
// L2_Simple_Adaptor does, so the lists are the tree's up to the order of exact ties (checked
// identical on the bench cloud). Written here because neither nanoflann nor PCL has a grid kNN;
// measurably faster: k = 125 on the 200k-point bench cloud (spatially ordered, 2 threads, load
// ~9) took 2.75 s CPU against 3.48 s for nanoflann's knnSearch alone.
void GridKnn(const Points3f& points, size_t kk, const KdTree& tree, Neighbourhoods& out) {
  const size_t n = points.size();
  auto tree_search = [&](size_t i) { tree.knnSearch(points[i].data(), kk, &out.index[i * kk], &out.dist2[i * kk]); };
  auto tree_all = [&] {
    const int blocks = static_cast<int>((n + kBlock - 1) / kBlock);
    ParallelFor(blocks, [&](int b) {
      const size_t end = std::min(n, static_cast<size_t>(b + 1) * kBlock);
      for (size_t i = static_cast<size_t>(b) * kBlock; i < end; ++i) tree_search(i);
    });
  };
  // Cell size: 1.2 times the median k-th neighbour distance of up to 512 points spread over the
  // cloud (1.0 and 1.3 measured the same, 0.8 and 1.6 slower).
  std::vector<float> kth;
  {
    std::vector<uint32_t> index(kk);
    std::vector<float> dist2(kk);
    const size_t samples = std::min<size_t>(n, 512);
    for (size_t s = 0; s < samples; ++s) {
      tree.knnSearch(points[s * n / samples].data(), kk, index.data(), dist2.data());
      kth.push_back(dist2[kk - 1]);
    }
  }
  std::nth_element(kth.begin(), kth.begin() + static_cast<long>(kth.size() / 2), kth.end());
  const float cell = std::sqrt(kth[kth.size() / 2]) * 1.2f;
  Eigen::Vector3f lo = points[0], hi = points[0];
  for (const auto& p : points) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  constexpr int kBits = 20;
  if (!(cell > 0) || (hi - lo).maxCoeff() / cell > float((1 << kBits) - 4)) return tree_all();
  const float inv = 1.0f / cell;
  auto cell_of = [&](const Eigen::Vector3f& p) {
    return Eigen::Vector3i(static_cast<int>((p.x() - lo.x()) * inv) + 1, static_cast<int>((p.y() - lo.y()) * inv) + 1,
                           static_cast<int>((p.z() - lo.z()) * inv) + 1);
  };
  auto key_of = [](const Eigen::Vector3i& c) {
    return (static_cast<uint64_t>(c.x()) << (2 * kBits)) | (static_cast<uint64_t>(c.y()) << kBits) |
           static_cast<uint64_t>(c.z());
  };
  std::vector<std::pair<uint64_t, uint32_t>> keyed(n);
  for (size_t i = 0; i < n; ++i) keyed[i] = {key_of(cell_of(points[i])), static_cast<uint32_t>(i)};
  std::sort(keyed.begin(), keyed.end());
  std::vector<uint32_t> starts;  // cell c holds keyed[starts[c] .. starts[c + 1])
  std::unordered_map<uint64_t, uint32_t> cell_index;
  for (size_t i = 0; i < n; ++i) {
    if (i == 0 || keyed[i].first != keyed[i - 1].first) {
      cell_index.emplace(keyed[i].first, static_cast<uint32_t>(starts.size()));
      starts.push_back(static_cast<uint32_t>(i));
    }
  }
  const int cells = static_cast<int>(starts.size());
  starts.push_back(static_cast<uint32_t>(n));
  const size_t max_candidates = 16 * kk + 256;
  ParallelFor(cells, [&](int c) {
    std::vector<float> cx, cy, cz, d2;
    std::vector<uint32_t> cid;
    std::vector<std::pair<float, uint32_t>> pairs;
    const uint32_t first = keyed[starts[static_cast<size_t>(c)]].second;
    const Eigen::Vector3i home = cell_of(points[first]);
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const auto it = cell_index.find(key_of(home + Eigen::Vector3i(dx, dy, dz)));
          if (it == cell_index.end()) continue;
          for (uint32_t j = starts[it->second]; j < starts[it->second + 1]; ++j) {
            const Eigen::Vector3f& q = points[keyed[j].second];
            cx.push_back(q.x());
            cy.push_back(q.y());
            cz.push_back(q.z());
            cid.push_back(keyed[j].second);
          }
        }
    const size_t m = cid.size();
    // The block's faces: home - 1 .. home + 2 cells (the +1 offset of cell_of undone).
    const Eigen::Vector3f block_lo = lo + (home.cast<float>() - Eigen::Vector3f::Constant(2.0f)) * cell;
    const Eigen::Vector3f block_hi = lo + (home.cast<float>() + Eigen::Vector3f::Constant(1.0f)) * cell;
    d2.resize(m);
    for (uint32_t r = starts[static_cast<size_t>(c)]; r < starts[static_cast<size_t>(c) + 1]; ++r) {
      const size_t i = keyed[r].second;
      if (m < kk || m > max_candidates) {
        tree_search(i);
        continue;
      }
      const Eigen::Vector3f& q = points[i];
      for (size_t j = 0; j < m; ++j) {
        const float ex = q.x() - cx[j], ey = q.y() - cy[j], ez = q.z() - cz[j];
        d2[j] = ex * ex + ey * ey + ez * ez;
      }
      pairs.resize(m);
      for (size_t j = 0; j < m; ++j) pairs[j] = {d2[j], cid[j]};
      std::nth_element(pairs.begin(), pairs.begin() + static_cast<long>(kk - 1), pairs.end());
      const float reach = std::min((q - block_lo).minCoeff(), (block_hi - q).minCoeff());
      // Strictly inside the block, with a margin for the rounding of reach itself.
      if (!(reach > 0) || !(pairs[kk - 1].first < reach * reach * 0.999f)) {
        tree_search(i);
        continue;
      }
      std::sort(pairs.begin(), pairs.begin() + static_cast<long>(kk));
      for (size_t j = 0; j < kk; ++j) {
        out.dist2[i * kk + j] = pairs[j].first;
        out.index[i * kk + j] = pairs[j].second;
      }
    }
  });
}

}  // namespace

std::vector<uint32_t> SpatialOrder(const Points3f& points) {
  const size_t n = points.size();
  std::vector<uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  if (n == 0) return order;
  Eigen::Vector3f lo = points[0], hi = points[0];
  for (const auto& p : points) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const float extent = std::max((hi - lo).maxCoeff(), 1e-12f);
  const float scale = 1023.0f / extent;
  std::vector<std::pair<uint32_t, uint32_t>> keyed(n);
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f q = (points[i] - lo) * scale;
    const uint32_t code = Spread3(static_cast<uint32_t>(q.x())) | (Spread3(static_cast<uint32_t>(q.y())) << 1) |
                          (Spread3(static_cast<uint32_t>(q.z())) << 2);
    keyed[i] = {code, static_cast<uint32_t>(i)};
  }
  std::sort(keyed.begin(), keyed.end());
  for (size_t i = 0; i < n; ++i) order[i] = keyed[i].second;
  return order;
}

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
    GridKnn(points, kk, tree, out);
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
