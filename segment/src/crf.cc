#include "phenopod/segment/crf.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "phenopod/core/error.h"
#include "phenopod/core/parallel.h"

namespace phenopod {
namespace {

// Open-addressing hash of integer lattice keys (d coordinates each) to dense vertex ids.
class KeyTable {
 public:
  KeyTable(int d, size_t expected) : d_(d) {
    size_t cap = 64;
    while (cap < 2 * expected) cap <<= 1;
    slots_.assign(cap, -1);
    keys_.reserve(expected * static_cast<size_t>(d));
  }
  // Vertex id of `key`; inserts it when `create`, else returns -1 when absent.
  int32_t Find(const int32_t* key, bool create) {
    size_t h = 0;
    for (int i = 0; i < d_; ++i) h = (h + static_cast<size_t>(static_cast<uint32_t>(key[i]))) * 2531011u;
    size_t mask = slots_.size() - 1;
    for (size_t s = h & mask;; s = (s + 1) & mask) {
      const int32_t id = slots_[s];
      if (id < 0) {
        if (!create) return -1;
        const int32_t fresh = static_cast<int32_t>(count_++);
        keys_.insert(keys_.end(), key, key + d_);
        slots_[s] = fresh;
        if (2 * count_ > slots_.size()) Grow();
        return fresh;
      }
      if (std::equal(key, key + d_, &keys_[static_cast<size_t>(id) * d_])) return id;
    }
  }
  size_t size() const { return count_; }
  const int32_t* Key(size_t id) const { return &keys_[id * d_]; }

 private:
  void Grow() {
    std::vector<int32_t> old(slots_.size() * 2, -1);
    old.swap(slots_);
    const size_t mask = slots_.size() - 1;
    for (size_t id = 0; id < count_; ++id) {
      size_t h = 0;
      for (int i = 0; i < d_; ++i) h = (h + static_cast<size_t>(static_cast<uint32_t>(keys_[id * d_ + i]))) * 2531011u;
      size_t s = h & mask;
      while (slots_[s] >= 0) s = (s + 1) & mask;
      slots_[s] = static_cast<int32_t>(id);
    }
  }
  int d_;
  size_t count_ = 0;
  std::vector<int32_t> slots_;
  std::vector<int32_t> keys_;
};

}  // namespace

// Follows Adams et al. 2010 and the layout of Kraehenbuehl's densecrf implementation.
PermutohedralLattice::PermutohedralLattice(const std::vector<float>& features, int d)
    : d_(d), n_(features.size() / static_cast<size_t>(d)) {
  const int d1 = d + 1;
  offset_.resize(n_ * d1);
  barycentric_.resize(n_ * d1);
  KeyTable table(d, n_ * d1 / 4 + 16);
  std::vector<int> canonical(d1 * d1);
  for (int i = 0; i <= d; ++i) {
    for (int j = 0; j <= d - i; ++j) canonical[i * d1 + j] = i;
    for (int j = d - i + 1; j <= d; ++j) canonical[i * d1 + j] = i - d1;
  }
  const double inv_std_dev = std::sqrt(2.0 / 3.0) * d1;
  std::vector<float> scale(d);
  for (int i = 0; i < d; ++i) scale[i] = static_cast<float>(inv_std_dev / std::sqrt(double((i + 2) * (i + 1))));
  std::vector<float> elevated(d1), rem0(d1), bary(d1 + 1);
  std::vector<int> rank(d1);
  std::vector<int32_t> key(d1);
  const float down = 1.0f / d1;
  for (size_t k = 0; k < n_; ++k) {
    const float* f = &features[k * d];
    float sm = 0;
    for (int j = d; j > 0; --j) {
      const float cf = f[j - 1] * scale[j - 1];
      elevated[j] = sm - j * cf;
      sm += cf;
    }
    elevated[0] = sm;
    int sum = 0;
    for (int i = 0; i <= d; ++i) {
      const float v = down * elevated[i];
      const float up = std::ceil(v) * d1, dn = std::floor(v) * d1;
      rem0[i] = (up - elevated[i] < elevated[i] - dn) ? up : dn;
      sum += static_cast<int>(std::lround(rem0[i] * down));
    }
    std::fill(rank.begin(), rank.end(), 0);
    for (int i = 0; i < d; ++i) {
      const float di = elevated[i] - rem0[i];
      for (int j = i + 1; j <= d; ++j) (di < elevated[j] - rem0[j] ? rank[i] : rank[j])++;
    }
    for (int i = 0; i <= d; ++i) {
      rank[i] += sum;
      if (rank[i] < 0) {
        rank[i] += d1;
        rem0[i] += d1;
      } else if (rank[i] > d) {
        rank[i] -= d1;
        rem0[i] -= d1;
      }
    }
    std::fill(bary.begin(), bary.end(), 0.0f);
    for (int i = 0; i <= d; ++i) {
      const float v = (elevated[i] - rem0[i]) * down;
      bary[d - rank[i]] += v;
      bary[d - rank[i] + 1] -= v;
    }
    bary[0] += 1.0f + bary[d1];
    for (int r = 0; r <= d; ++r) {
      for (int i = 0; i < d; ++i) key[i] = static_cast<int32_t>(rem0[i]) + canonical[r * d1 + rank[i]];
      offset_[k * d1 + r] = table.Find(key.data(), true) + 1;
      barycentric_[k * d1 + r] = bary[r];
    }
  }
  lattice_points_ = table.size();
  const size_t m = lattice_points_;
  blur_neighbours_.resize(static_cast<size_t>(d1) * m * 2);
  std::vector<int32_t> n1(d1), n2(d1);
  for (int j = 0; j <= d; ++j) {
    for (size_t i = 0; i < m; ++i) {
      const int32_t* kk = table.Key(i);
      for (int c = 0; c < d; ++c) {
        n1[c] = kk[c] - 1;
        n2[c] = kk[c] + 1;
      }
      if (j < d) {
        n1[j] = kk[j] + d;
        n2[j] = kk[j] - d;
      }
      blur_neighbours_[(j * m + i) * 2] = table.Find(n1.data(), false) + 1;
      blur_neighbours_[(j * m + i) * 2 + 1] = table.Find(n2.data(), false) + 1;
    }
  }
}

std::vector<float> PermutohedralLattice::Filter(const std::vector<float>& in, int v) const {
  const int d1 = d_ + 1;
  const size_t m = lattice_points_;
  std::vector<float> values((m + 1) * v, 0.0f), next((m + 1) * v, 0.0f);
  for (size_t i = 0; i < n_; ++i) {
    for (int j = 0; j < d1; ++j) {
      const size_t o = static_cast<size_t>(offset_[i * d1 + j]);
      const float w = barycentric_[i * d1 + j];
      for (int c = 0; c < v; ++c) values[o * v + c] += w * in[i * v + c];
    }
  }
  for (int j = 0; j <= d_; ++j) {
    const int32_t* nb = &blur_neighbours_[static_cast<size_t>(j) * m * 2];
    auto blur = [&](int b) {
      const size_t end = std::min(m, static_cast<size_t>(b + 1) * 4096);
      for (size_t i = static_cast<size_t>(b) * 4096; i < end; ++i) {
        const size_t a = static_cast<size_t>(nb[2 * i]), c2 = static_cast<size_t>(nb[2 * i + 1]);
        for (int c = 0; c < v; ++c)
          next[(i + 1) * v + c] = values[(i + 1) * v + c] + 0.5f * (values[a * v + c] + values[c2 * v + c]);
      }
    };
    const int blocks = static_cast<int>((m + 4095) / 4096);
    // A parallel region per axis costs more than it saves on small lattices (and much more on a
    // loaded machine, where OpenMP's barriers wait for descheduled threads).
    if (blocks >= 16) {
      ParallelFor(blocks, blur);
    } else {
      for (int b = 0; b < blocks; ++b) blur(b);
    }
    values.swap(next);
    // Slot 0 is "no neighbour" and must stay zero.
    for (int c = 0; c < v; ++c) values[c] = 0.0f;
  }
  const float alpha = 1.0f / (1.0f + std::pow(2.0f, -static_cast<float>(d_)));
  std::vector<float> out(n_ * v, 0.0f);
  for (size_t i = 0; i < n_; ++i) {
    for (int j = 0; j < d1; ++j) {
      const size_t o = static_cast<size_t>(offset_[i * d1 + j]);
      const float w = barycentric_[i * d1 + j] * alpha;
      for (int c = 0; c < v; ++c) out[i * v + c] += w * values[o * v + c];
    }
  }
  return out;
}

namespace {

constexpr float kProbFloor = 1e-4f;

void Unaries(const std::vector<float>& prob_stem, std::vector<float>& u_stem, std::vector<float>& u_leaf) {
  const size_t n = prob_stem.size();
  u_stem.resize(n);
  u_leaf.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const float p = std::clamp(prob_stem[i], kProbFloor, 1.0f - kProbFloor);
    u_stem[i] = -std::log(p);
    u_leaf[i] = -std::log(1.0f - p);
  }
}

// Q(stem) from unaries and the two normalised messages (each n x 2, stem first), Potts model.
float Update(float u_stem, float u_leaf, const float* m1, const float* m2, const CrfOptions& o) {
  const double e_stem = -u_stem + o.w_smooth * m1[0] + o.w_surface * m2[0];
  const double e_leaf = -u_leaf + o.w_smooth * m1[1] + o.w_surface * m2[1];
  return static_cast<float>(1.0 / (1.0 + std::exp(e_leaf - e_stem)));
}

void CheckInputs(const std::vector<Eigen::Vector3f>& points, const std::vector<Eigen::Vector3f>& normals,
                 const std::vector<float>& prob_stem) {
  if (points.size() != normals.size() || points.size() != prob_stem.size())
    throw InternalError("DenseCrf: points, normals and probabilities differ in count");
}

}  // namespace

CrfResult DenseCrf(const std::vector<Eigen::Vector3f>& points, const std::vector<Eigen::Vector3f>& normals,
                   const std::vector<float>& prob_stem, const CrfOptions& o) {
  CheckInputs(points, normals, prob_stem);
  const size_t n = points.size();
  CrfResult out;
  out.q_stem = prob_stem;
  if (n == 0 || o.iterations <= 0) return out;
  std::vector<float> f1(n * 3), f2(n * 6);
  for (size_t i = 0; i < n; ++i) {
    for (int c = 0; c < 3; ++c) {
      f1[i * 3 + c] = static_cast<float>(points[i][c] / o.theta_p);
      f2[i * 6 + c] = static_cast<float>(points[i][c] / o.theta_pn);
      f2[i * 6 + 3 + c] = static_cast<float>(normals[i][c] / o.theta_n);
    }
  }
  const PermutohedralLattice smooth(f1, 3), surface(f2, 6);
  out.lattice_points_smooth = smooth.lattice_points();
  out.lattice_points_surface = surface.lattice_points();
  const std::vector<float> ones(n, 1.0f);
  std::vector<float> norm1 = smooth.Filter(ones, 1), norm2 = surface.Filter(ones, 1);
  std::vector<float> u_stem, u_leaf;
  Unaries(prob_stem, u_stem, u_leaf);
  std::vector<float> q(n * 2);
  for (size_t i = 0; i < n; ++i) {
    q[2 * i] = std::clamp(prob_stem[i], kProbFloor, 1.0f - kProbFloor);
    q[2 * i + 1] = 1.0f - q[2 * i];
  }
  const auto start = std::chrono::steady_clock::now();
  for (int it = 0; it < o.iterations; ++it) {
    std::vector<float> m1 = smooth.Filter(q, 2), m2 = surface.Filter(q, 2);
    for (size_t i = 0; i < n; ++i) {
      const float a = 1.0f / std::max(norm1[i], 1e-20f), b = 1.0f / std::max(norm2[i], 1e-20f);
      const float mm1[2] = {m1[2 * i] * a, m1[2 * i + 1] * a}, mm2[2] = {m2[2 * i] * b, m2[2 * i + 1] * b};
      q[2 * i] = Update(u_stem[i], u_leaf[i], mm1, mm2, o);
      q[2 * i + 1] = 1.0f - q[2 * i];
    }
  }
  out.seconds_per_iteration =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() / o.iterations;
  for (size_t i = 0; i < n; ++i) out.q_stem[i] = q[2 * i];
  return out;
}

std::vector<float> BruteForceMeanField(const std::vector<Eigen::Vector3f>& points,
                                       const std::vector<Eigen::Vector3f>& normals,
                                       const std::vector<float>& prob_stem, const CrfOptions& o) {
  CheckInputs(points, normals, prob_stem);
  const size_t n = points.size();
  std::vector<float> u_stem, u_leaf;
  Unaries(prob_stem, u_stem, u_leaf);
  std::vector<float> q(n);
  for (size_t i = 0; i < n; ++i) q[i] = std::clamp(prob_stem[i], kProbFloor, 1.0f - kProbFloor);
  for (int it = 0; it < o.iterations; ++it) {
    std::vector<float> next(n);
    for (size_t i = 0; i < n; ++i) {
      double s1 = 0, n1 = 0, s2 = 0, n2 = 0;
      for (size_t j = 0; j < n; ++j) {
        const double dp = (points[i] - points[j]).squaredNorm(), dn = (normals[i] - normals[j]).squaredNorm();
        const double k1 = std::exp(-dp / (2 * o.theta_p * o.theta_p));
        const double k2 = std::exp(-dp / (2 * o.theta_pn * o.theta_pn) - dn / (2 * o.theta_n * o.theta_n));
        s1 += k1 * q[j];
        n1 += k1;
        s2 += k2 * q[j];
        n2 += k2;
      }
      const float m1[2] = {static_cast<float>(s1 / n1), static_cast<float>(1 - s1 / n1)};
      const float m2[2] = {static_cast<float>(s2 / n2), static_cast<float>(1 - s2 / n2)};
      next[i] = Update(u_stem[i], u_leaf[i], m1, m2, o);
    }
    q.swap(next);
  }
  return q;
}

}  // namespace phenopod
