#include "phenopod/reconstruct/patch_match.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <chrono>
#include <cstdint>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/parallel.h"

namespace phenopod {

void PatchMatchOptions::Declare(OptionSet& s) {
  s.Add("pod.mvs.window_radius", &window_radius, "PatchMatch window half-size, px", InRange(1, 15));
  s.Add("pod.mvs.window_step", &window_step, "PatchMatch window sampling step, px (sparse window)", InRange(1, 5));
  s.Add("pod.mvs.sigma_color", &sigma_color, "bilateral NCC weight: grey-level scale, DN", GreaterThan(0.0));
  s.Add("pod.mvs.sigma_spatial", &sigma_spatial, "bilateral NCC weight: distance scale, px", GreaterThan(0.0));
  s.Add("pod.mvs.top_k", &top_k, "view selection: a hypothesis costs the mean of its k best source views", InRange(1, 16));
  s.Add("pod.mvs.iterations", &iterations, "photometric checkerboard iterations", InRange(1, 20));
  s.Add("pod.mvs.geometric_iterations", &geometric_iterations, "geometric-consistency iterations (0 = none)", InRange(0, 20));
  s.Add("pod.mvs.geometric_weight", &geometric_weight, "weight of the forward-backward reprojection error in the cost, per px", InRange(0.0, 10.0));
  s.Add("pod.mvs.geometric_max_px", &geometric_max_px, "the forward-backward error is capped at this, px", GreaterThan(0.0));
  s.Add("pod.mvs.max_cost", &max_cost, "pixels with a final cost (1 - NCC) above this get no depth", InRange(0.01, 2.0));
  s.Add("pod.mvs.max_geometric_px", &max_geometric_px, "after the geometric pass, pixels whose mean forward-backward error exceeds this get no depth, px", GreaterThan(0.0));
  s.Add("pod.mvs.seed", &seed, "seed of the random initialisation and refinement", AtLeast(0));
  s.Add("pod.mvs.scales", &scales, "coarse-to-fine scales (1 = full resolution only; 2 = start at half resolution)", InRange(1, 4));
  s.Add("pod.mvs.upsampled_iterations", &upsampled_iterations, "geometric iterations on the upsampled maps at each finer scale", InRange(1, 20));
}

void PatchMatchOptions::Check() const { CheckDeclared(*this); }

namespace {

// A w x h map with no depth anywhere (depth 0 = none, cost 2 = worst).
DepthNormalMap EmptyMap(int w, int h) {
  DepthNormalMap out;
  out.depth.width = out.normal.width = w;
  out.depth.height = out.normal.height = h;
  out.depth.channels = 1;
  out.normal.channels = 3;
  out.depth.values.assign(static_cast<size_t>(w) * h, 0.0f);
  out.normal.values.assign(static_cast<size_t>(w) * h * 3, 0.0f);
  out.cost.assign(static_cast<size_t>(w) * h, 2.0f);
  return out;
}

// Deterministic per-pixel random numbers, independent of scheduling.
struct PixelRng {
  uint64_t state;
  PixelRng(uint64_t seed, uint64_t a, uint64_t b) : state(seed * 0x9E3779B97F4A7C15ULL ^ (a << 32) ^ b) { Next(); }
  uint64_t Next() {
    uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }
  float Uniform() { return static_cast<float>((Next() >> 40) * (1.0 / 16777216.0)); }
  float Symmetric() { return 2.0f * Uniform() - 1.0f; }
};

struct Hypothesis {
  float depth = 0;
  Eigen::Vector3f normal = -Eigen::Vector3f::UnitZ();
};

struct SourceGeometry {
  Eigen::Matrix3f r;      // source_from_reference rotation
  Eigen::Vector3f t;      // source_from_reference translation
  Eigen::Matrix3f k;      // source intrinsics
  Eigen::Matrix3f k_inv;
  const cv::Mat* grey = nullptr;
  const DenseMap* depth = nullptr;  // geometric pass: the source's photometric depth map
};

inline bool Sample(const cv::Mat& image, float x, float y, float* value) {
  // x, y in COLMAP pixel coordinates; the centre of pixel (0, 0) is (0.5, 0.5).
  x -= 0.5f;
  y -= 0.5f;
  if (!(x >= 0.0f && y >= 0.0f && x < image.cols - 1 && y < image.rows - 1)) return false;
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const float ax = x - x0, ay = y - y0;
  const float* row0 = image.ptr<float>(y0) + x0;
  const float* row1 = image.ptr<float>(y0 + 1) + x0;
  *value = (1 - ay) * ((1 - ax) * row0[0] + ax * row0[1]) + ay * ((1 - ax) * row1[0] + ax * row1[1]);
  return true;
}

class Solver {
 public:
  Solver(const std::vector<MvsView>& views, int reference, const std::vector<int>& sources,
         const PatchMatchOptions& o, const std::vector<DepthNormalMap>* previous)
      : o_(o), ref_(views.at(static_cast<size_t>(reference))), previous_(previous) {
    width_ = ref_.grey.cols;
    height_ = ref_.grey.rows;
    if (width_ < 2 * o.window_radius + 3 || height_ < 2 * o.window_radius + 3)
      throw InternalError("PatchMatch: the reference image is smaller than the matching window");
    k_inv_ref_ << 1.0f / ref_.fx, 0, -ref_.cx / ref_.fx, 0, 1.0f / ref_.fy, -ref_.cy / ref_.fy, 0, 0, 1;
    const Eigen::Matrix3d r_ref = ref_.camera_from_world_r;
    for (int s : sources) {
      const MvsView& v = views.at(static_cast<size_t>(s));
      SourceGeometry g;
      const Eigen::Matrix3d r = v.camera_from_world_r * r_ref.transpose();
      g.r = r.cast<float>();
      g.t = (v.camera_from_world_t - r * ref_.camera_from_world_t).cast<float>();
      g.k << v.fx, 0, v.cx, 0, v.fy, v.cy, 0, 0, 1;
      g.k_inv = g.k.inverse();
      g.grey = &v.grey;
      if (previous) {
        const DepthNormalMap& m = previous->at(static_cast<size_t>(s));
        if (m.depth.width != v.grey.cols || m.depth.height != v.grey.rows) continue;  // no map: not a source
        g.depth = &m.depth;
      }
      sources_.push_back(g);
    }
    if (sources_.empty()) throw InternalError("PatchMatch: no usable source view");
    top_k_ = std::min<int>(o.top_k, static_cast<int>(sources_.size()));
    for (int dy = -o.window_radius; dy <= o.window_radius; dy += o.window_step)
      for (int dx = -o.window_radius; dx <= o.window_radius; dx += o.window_step) offsets_.push_back({dx, dy});
    spatial_.resize(offsets_.size());
    for (size_t k = 0; k < offsets_.size(); ++k) {
      const double d2 = offsets_[k][0] * offsets_[k][0] + offsets_[k][1] * offsets_[k][1];
      spatial_[k] = static_cast<float>(-d2 / (2 * o.sigma_spatial * o.sigma_spatial));
    }
    const size_t n = static_cast<size_t>(width_) * height_;
    hyp_.resize(n);
    cost_.assign(n, 2.0f);
    geo_.assign(n, 0.0f);
    inv_min_ = static_cast<float>(1.0 / ref_.min_depth);
    inv_max_ = static_cast<float>(1.0 / ref_.max_depth);
  }

  DepthNormalMap Run() {
    const bool geometric = previous_ != nullptr;
    Initialise(geometric);
    const int iterations = geometric ? o_.geometric_iterations : o_.iterations;
    for (int it = 0; it < iterations; ++it)
      for (int colour = 0; colour < 2; ++colour)
        ParallelFor(height_, [&](int y) { SweepRow(y, colour, it); });
    return Result(geometric);
  }

 private:
  struct Window {
    std::array<float, 256> value, weight;
    int count = 0;
    float mean = 0, var = 0, wsum = 0;
    bool textured = false;
  };

  bool Inside(int x, int y) const {
    return x >= o_.window_radius && y >= o_.window_radius && x < width_ - o_.window_radius && y < height_ - o_.window_radius;
  }
  size_t Index(int x, int y) const { return static_cast<size_t>(y) * width_ + x; }

  Eigen::Vector3f Ray(float px, float py) const { return k_inv_ref_ * Eigen::Vector3f(px, py, 1.0f); }

  void ReferenceWindow(int x, int y, Window* w) const {
    const float centre = ref_.grey.at<float>(y, x);
    const float inv_c = static_cast<float>(-1.0 / (2 * o_.sigma_color * o_.sigma_color));
    double sw = 0, swv = 0;
    w->count = static_cast<int>(offsets_.size());
    for (size_t k = 0; k < offsets_.size(); ++k) {
      const float v = ref_.grey.at<float>(y + offsets_[k][1], x + offsets_[k][0]);
      const float d = v - centre;
      const float wt = std::exp(spatial_[k] + inv_c * d * d);
      w->value[k] = v;
      w->weight[k] = wt;
      sw += wt;
      swv += wt * v;
    }
    const double mean = swv / sw;
    double var = 0;
    for (size_t k = 0; k < offsets_.size(); ++k) var += w->weight[k] * (w->value[k] - mean) * (w->value[k] - mean);
    w->wsum = static_cast<float>(sw);
    w->mean = static_cast<float>(mean);
    w->var = static_cast<float>(var / sw);
    // Below about 1 DN of contrast the NCC is noise: such windows cannot be matched.
    w->textured = w->var > 1.0f;
  }

  // 1 - weighted NCC against one source, in [0, 2]; 2 when the window leaves the source.
  float PhotometricCost(const Window& w, int x, int y, const Eigen::Matrix3f& h, const SourceGeometry& g) const {
    // The homography applied to the window centre, then stepped per offset (h is column-major):
    // the product written out, because Eigen's 3x3 * 3x1 was not inlined here (8 % of the run).
    const float* m = h.data();
    const float bx = x + 0.5f, by = y + 0.5f;
    const float cx = m[0] * bx + m[3] * by + m[6], cy = m[1] * bx + m[4] * by + m[7], cz = m[2] * bx + m[5] * by + m[8];
    double s1 = 0, s2 = 0, s12 = 0;
    for (size_t k = 0; k < offsets_.size(); ++k) {
      const float dx = static_cast<float>(offsets_[k][0]), dy = static_cast<float>(offsets_[k][1]);
      const float qz = cz + m[2] * dx + m[5] * dy;
      if (qz <= 0) return 2.0f;
      const float inv = 1.0f / qz;
      float v;
      if (!Sample(*g.grey, (cx + m[0] * dx + m[3] * dy) * inv, (cy + m[1] * dx + m[4] * dy) * inv, &v)) return 2.0f;
      const float wt = w.weight[k];
      s1 += wt * v;
      s2 += wt * v * v;
      s12 += wt * v * (w.value[k] - w.mean);
    }
    const double mean_s = s1 / w.wsum;
    const double var_s = s2 / w.wsum - mean_s * mean_s;
    if (var_s < 1.0) return 2.0f;
    const double ncc = (s12 / w.wsum) / std::sqrt(var_s * w.var);
    return static_cast<float>(1.0 - std::clamp(ncc, -1.0, 1.0));
  }

  // Forward-backward reprojection error of the centre point through a source's depth map, px.
  float GeometricError(const Eigen::Vector3f& x_ref, int x, int y, const SourceGeometry& g) const {
    const float cap = static_cast<float>(o_.geometric_max_px);
    const Eigen::Vector3f xs = g.r * x_ref + g.t;
    if (xs.z() <= 0) return cap;
    const Eigen::Vector3f ps = g.k * xs;
    const int sx = static_cast<int>(std::floor(ps.x() / ps.z())), sy = static_cast<int>(std::floor(ps.y() / ps.z()));
    if (sx < 0 || sy < 0 || sx >= g.depth->width || sy >= g.depth->height) return cap;
    const float ds = g.depth->At(sy, sx);
    if (ds <= 0) return cap;
    const Eigen::Vector3f back_s = ds * (g.k_inv * Eigen::Vector3f(sx + 0.5f, sy + 0.5f, 1.0f));
    const Eigen::Vector3f back_r = g.r.transpose() * (back_s - g.t);
    if (back_r.z() <= 0) return cap;
    const float bx = static_cast<float>(ref_.fx) * back_r.x() / back_r.z() + static_cast<float>(ref_.cx);
    const float by = static_cast<float>(ref_.fy) * back_r.y() / back_r.z() + static_cast<float>(ref_.cy);
    const float err = std::hypot(bx - (x + 0.5f), by - (y + 0.5f));
    return std::min(err, cap);
  }

  // The aggregated cost of a hypothesis at a pixel (mean of the k best views); *geo gets the mean
  // forward-backward error of those views in the geometric pass.
  float Cost(const Window& w, int x, int y, const Hypothesis& hyp, bool geometric, float* geo = nullptr) const {
    const Eigen::Vector3f ray = Ray(x + 0.5f, y + 0.5f);
    const Eigen::Vector3f point = hyp.depth * ray;
    const float rho = hyp.normal.dot(point);
    if (rho >= -1e-6f) return 2.0f + (geometric ? static_cast<float>(o_.geometric_weight * o_.geometric_max_px) : 0.0f);
    std::array<std::pair<float, float>, 32> costs;
    const size_t n = std::min<size_t>(sources_.size(), costs.size());
    for (size_t s = 0; s < n; ++s) {
      const SourceGeometry& g = sources_[s];
      const Eigen::Matrix3f h = g.k * (g.r + g.t * hyp.normal.transpose() / rho) * k_inv_ref_;
      float c = PhotometricCost(w, x, y, h, g);
      float e = 0;
      if (geometric) {
        e = GeometricError(point, x, y, g);
        c += static_cast<float>(o_.geometric_weight) * e;
      }
      costs[s] = {c, e};
    }
    std::partial_sort(costs.begin(), costs.begin() + top_k_, costs.begin() + n,
                      [](const auto& a, const auto& b) { return a.first < b.first; });
    float sum = 0, esum = 0;
    for (int k = 0; k < top_k_; ++k) {
      sum += costs[static_cast<size_t>(k)].first;
      esum += costs[static_cast<size_t>(k)].second;
    }
    if (geo) *geo = esum / top_k_;
    return sum / top_k_;
  }

  Eigen::Vector3f RandomNormal(PixelRng& rng, const Eigen::Vector3f& ray) const {
    const Eigen::Vector3f view = -ray.normalized();
    for (int attempt = 0; attempt < 16; ++attempt) {
      Eigen::Vector3f n(rng.Symmetric(), rng.Symmetric(), rng.Symmetric());
      const float len = n.norm();
      if (len < 1e-3f || len > 1.0f) continue;
      n /= len;
      if (n.dot(view) < 0) n = -n;
      if (n.dot(view) > 0.5f) return n;  // within 60 deg of the viewing ray
    }
    return view;
  }

  float RandomDepth(PixelRng& rng) const { return 1.0f / (inv_max_ + rng.Uniform() * (inv_min_ - inv_max_)); }

  void Initialise(bool geometric) {
    ParallelFor(height_, [&](int y) {
      Window w;
      for (int x = 0; x < width_; ++x) {
        const size_t i = Index(x, y);
        if (!Inside(x, y)) continue;
        PixelRng rng(static_cast<uint64_t>(o_.seed), 0x1000, i);
        const Eigen::Vector3f ray = Ray(x + 0.5f, y + 0.5f);
        Hypothesis h;
        if (geometric && start_ && start_->depth.At(y, x) > 0) {
          h.depth = start_->depth.At(y, x);
          h.normal = Eigen::Vector3f(start_->normal.At(y, x, 0), start_->normal.At(y, x, 1), start_->normal.At(y, x, 2));
        } else {
          h.depth = RandomDepth(rng);
          h.normal = RandomNormal(rng, ray);
        }
        ReferenceWindow(x, y, &w);
        hyp_[i] = h;
        cost_[i] = w.textured ? Cost(w, x, y, h, geometric) : 2.0f;
      }
    });
  }

 public:
  const DepthNormalMap* start_ = nullptr;  // geometric pass: the reference's photometric map
  bool filter_ = true;                     // false: every hypothesis is kept (intermediate scales)

 private:
  void SweepRow(int y, int colour, int iteration) {
    // Adjacent pixels, and pixels 5 away for faster spread (both of the other colour).
    static constexpr std::array<std::array<int, 2>, 8> kNeighbours{{{0, -1}, {0, 1}, {-1, 0}, {1, 0},
                                                                    {0, -5}, {0, 5}, {-5, 0}, {5, 0}}};
    const bool geometric = previous_ != nullptr;
    Window w;
    for (int x = (y + colour) % 2; x < width_; x += 2) {
      if (!Inside(x, y)) continue;
      ReferenceWindow(x, y, &w);
      if (!w.textured) continue;
      const size_t i = Index(x, y);
      const Eigen::Vector3f ray = Ray(x + 0.5f, y + 0.5f);
      Hypothesis best = hyp_[i];
      float best_cost = cost_[i];
      // Candidates already costed this sweep (the current plane first). Propagation copies planes
      // exactly, so converged regions and the 2x2 blocks of an upsampled map offer the same plane
      // from several neighbours: costing it again would only repeat the same sums.
      std::array<Hypothesis, 12> tried;
      size_t n_tried = 0;
      tried[n_tried++] = best;
      auto consider = [&](const Hypothesis& h) {
        if (!(h.depth >= ref_.min_depth && h.depth <= ref_.max_depth)) return;
        for (size_t t = 0; t < n_tried; ++t)
          if (std::abs(tried[t].depth - h.depth) <= 1e-6f * h.depth && tried[t].normal.dot(h.normal) >= 1.0f - 1e-7f) return;
        if (n_tried < tried.size()) tried[n_tried++] = h;
        const float c = Cost(w, x, y, h, geometric);
        if (c < best_cost) {
          best_cost = c;
          best = h;
        }
      };
      // Propagation: the neighbours' planes (of the other colour), intersected with this ray.
      for (const auto& d : kNeighbours) {
        const int nx = x + d[0], ny = y + d[1];
        if (!Inside(nx, ny)) continue;
        const Hypothesis& nb = hyp_[Index(nx, ny)];
        if (nb.depth <= 0) continue;
        const float rho = nb.normal.dot(nb.depth * Ray(nx + 0.5f, ny + 0.5f));
        const float denom = nb.normal.dot(ray);
        if (denom >= -1e-6f) continue;
        Hypothesis h;
        h.depth = rho / denom;
        h.normal = nb.normal;
        consider(h);
      }
      // Random refinement with shrinking perturbations.
      PixelRng rng(static_cast<uint64_t>(o_.seed), static_cast<uint64_t>(iteration * 2 + colour + 1 + (geometric ? 100 : 0)), i);
      const float scale = std::pow(0.5f, static_cast<float>(iteration));
      {
        Hypothesis h = best;
        h.depth = RandomDepth(rng);
        consider(h);
      }
      {
        Hypothesis h = best;
        h.normal = RandomNormal(rng, ray);
        consider(h);
      }
      {
        Hypothesis h = best;
        h.depth = best.depth * (1.0f + 0.02f * scale * rng.Symmetric());
        Eigen::Vector3f n = best.normal + 0.3f * scale * Eigen::Vector3f(rng.Symmetric(), rng.Symmetric(), rng.Symmetric());
        if (n.norm() > 1e-3f) {
          n.normalize();
          if (n.dot(ray) < 0) h.normal = n;
        }
        consider(h);
      }
      hyp_[i] = best;
      cost_[i] = best_cost;
    }
  }

  DepthNormalMap Result(bool geometric) {
    DepthNormalMap out = EmptyMap(width_, height_);
    ParallelFor(height_, [&](int y) {
      Window w;
      for (int x = 0; x < width_; ++x) {
        if (!Inside(x, y)) continue;
        const size_t i = Index(x, y);
        ReferenceWindow(x, y, &w);
        if (!w.textured) continue;
        float geo = 0;
        const float c = Cost(w, x, y, hyp_[i], geometric, &geo);
        const float photometric = geometric ? c - static_cast<float>(o_.geometric_weight) * geo : c;
        out.cost[i] = photometric;
        if (filter_ && photometric > o_.max_cost) continue;
        if (filter_ && geometric && geo > o_.max_geometric_px) continue;
        out.depth.At(y, x) = hyp_[i].depth;
        for (int c3 = 0; c3 < 3; ++c3) out.normal.At(y, x, c3) = hyp_[i].normal[c3];
      }
    });
    return out;
  }

  const PatchMatchOptions& o_;
  const MvsView& ref_;
  const std::vector<DepthNormalMap>* previous_;
  int width_ = 0, height_ = 0, top_k_ = 1;
  Eigen::Matrix3f k_inv_ref_;
  std::vector<SourceGeometry> sources_;
  std::vector<std::array<int, 2>> offsets_;
  std::vector<float> spatial_;
  std::vector<Hypothesis> hyp_;
  std::vector<float> cost_, geo_;
  float inv_min_ = 1, inv_max_ = 1;
};

}  // namespace

DepthNormalMap PatchMatch(const std::vector<MvsView>& views, int reference, const std::vector<int>& sources,
                          const PatchMatchOptions& options, const std::vector<DepthNormalMap>* previous) {
  if (static_cast<size_t>(options.window_radius * 2 / options.window_step + 1) * (options.window_radius * 2 / options.window_step + 1) > 256)
    throw UsageError("reconstruct.pod.mvs.window_radius / window_step give more than 256 window samples");
  Solver solver(views, reference, sources, options, previous);
  if (previous) solver.start_ = &previous->at(static_cast<size_t>(reference));
  return solver.Run();
}

namespace {

DepthNormalMap RawPatchMatch(const std::vector<MvsView>& views, int reference, const std::vector<int>& sources,
                             const PatchMatchOptions& options, const std::vector<DepthNormalMap>& previous) {
  Solver solver(views, reference, sources, options, &previous);
  solver.start_ = &previous.at(static_cast<size_t>(reference));
  solver.filter_ = false;
  return solver.Run();
}

// The sources of `reference` that have a map in `maps`.
std::vector<int> WithMaps(const std::vector<int>& sources, const std::vector<DepthNormalMap>& maps) {
  std::vector<int> out;
  for (int s : sources)
    if (maps[static_cast<size_t>(s)].depth.width > 0) out.push_back(s);
  return out;
}

double Seconds(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

MvsView HalveView(const MvsView& view) {
  MvsView out = view;
  if (view.grey.empty()) return out;
  const int w = std::max(1, view.grey.cols / 2), h = std::max(1, view.grey.rows / 2);
  cv::resize(view.grey, out.grey, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  // COLMAP pixel centres at +0.5: continuous coordinates scale by the size ratio.
  const double sx = static_cast<double>(w) / view.grey.cols, sy = static_cast<double>(h) / view.grey.rows;
  out.fx = view.fx * sx;
  out.cx = view.cx * sx;
  out.fy = view.fy * sy;
  out.cy = view.cy * sy;
  return out;
}

DepthNormalMap UpsampleMap(const DepthNormalMap& map, const MvsView& coarse, const MvsView& fine) {
  const int w = fine.grey.cols, h = fine.grey.rows;
  DepthNormalMap out = EmptyMap(w, h);
  if (map.depth.width <= 0) return out;
  const double sx = static_cast<double>(map.depth.width) / w, sy = static_cast<double>(map.depth.height) / h;
  ParallelFor(h, [&](int y) {
    for (int x = 0; x < w; ++x) {
      const int cx = std::min(map.depth.width - 1, static_cast<int>((x + 0.5) * sx));
      const int cy = std::min(map.depth.height - 1, static_cast<int>((y + 0.5) * sy));
      const float d0 = map.depth.At(cy, cx);
      if (!(d0 > 0)) continue;
      const Eigen::Vector3d n(map.normal.At(cy, cx, 0), map.normal.At(cy, cx, 1), map.normal.At(cy, cx, 2));
      const Eigen::Vector3d x0 = d0 * Eigen::Vector3d((cx + 0.5 - coarse.cx) / coarse.fx, (cy + 0.5 - coarse.cy) / coarse.fy, 1.0);
      const Eigen::Vector3d ray((x + 0.5 - fine.cx) / fine.fx, (y + 0.5 - fine.cy) / fine.fy, 1.0);
      const double denom = n.dot(ray);
      double d = d0;
      if (denom < -1e-6) d = std::clamp(n.dot(x0) / denom, 0.5 * d0, 2.0 * d0);
      out.depth.At(y, x) = static_cast<float>(d);
      for (int c = 0; c < 3; ++c) out.normal.At(y, x, c) = static_cast<float>(n[c]);
      out.cost[static_cast<size_t>(y) * w + x] = map.cost.empty() ? 2.0f : map.cost[static_cast<size_t>(cy) * map.depth.width + cx];
    }
  });
  return out;
}

MvsMaps MultiViewStereo(const std::vector<MvsView>& views, const std::vector<int>& references,
                        const std::vector<std::vector<int>>& sources, const PatchMatchOptions& o) {
  MvsMaps out;
  const size_t n = views.size();
  out.photometric.resize(n);
  out.geometric.resize(n);
  // The image pyramid: level 0 is the full scale.
  std::vector<std::vector<MvsView>> pyramid{views};
  for (int l = 1; l < o.scales; ++l) {
    std::vector<MvsView> level(n);
    for (size_t k = 0; k < n; ++k) level[k] = HalveView(pyramid.back()[k]);
    pyramid.push_back(std::move(level));
  }
  const auto t_photo = std::chrono::steady_clock::now();
  const std::vector<MvsView>& coarsest = pyramid.back();
  std::vector<DepthNormalMap> photometric(n);
  {
    Progress progress("PatchMatch photometric", references.size());
    for (int r : references) {
      photometric[static_cast<size_t>(r)] = PatchMatch(coarsest, r, sources[static_cast<size_t>(r)], o);
      progress.Tick();
    }
    progress.Finish();
  }
  out.photometric_seconds = Seconds(t_photo);
  const auto t_geo = std::chrono::steady_clock::now();
  if (o.scales == 1) {
    out.photometric = photometric;
    if (o.geometric_iterations == 0) {
      out.geometric = photometric;
    } else {
      Progress progress("PatchMatch geometric", references.size());
      for (int r : references) {
        const std::vector<int> with_maps = WithMaps(sources[static_cast<size_t>(r)], photometric);
        out.geometric[static_cast<size_t>(r)] =
            with_maps.empty() ? photometric[static_cast<size_t>(r)] : PatchMatch(views, r, with_maps, o, &photometric);
        progress.Tick();
      }
      progress.Finish();
    }
    out.geometric_seconds = Seconds(t_geo);
    return out;
  }
  // Coarse to fine. At the coarsest scale the geometric pass runs against the thresholded
  // photometric maps (as at a single scale) but keeps every hypothesis.
  std::vector<DepthNormalMap> current(n);
  {
    PatchMatchOptions coarse = o;
    coarse.geometric_iterations = std::max(1, o.geometric_iterations);
    Progress progress("PatchMatch coarse-to-fine", references.size() * static_cast<size_t>(o.scales));
    for (int r : references) {
      const std::vector<int> with_maps = WithMaps(sources[static_cast<size_t>(r)], photometric);
      current[static_cast<size_t>(r)] = with_maps.empty() ? photometric[static_cast<size_t>(r)]
                                                          : RawPatchMatch(coarsest, r, with_maps, coarse, photometric);
      progress.Tick();
    }
    PatchMatchOptions upsampled = o;
    upsampled.geometric_iterations = o.upsampled_iterations;
    for (int l = o.scales - 2; l >= 0; --l) {
      const std::vector<MvsView>& finer = pyramid[static_cast<size_t>(l)];
      const std::vector<MvsView>& coarser = pyramid[static_cast<size_t>(l + 1)];
      std::vector<DepthNormalMap> start(n);
      for (int r : references)
        start[static_cast<size_t>(r)] = UpsampleMap(current[static_cast<size_t>(r)], coarser[static_cast<size_t>(r)], finer[static_cast<size_t>(r)]);
      std::vector<DepthNormalMap> next(n);
      for (int r : references) {
        const std::vector<int> with_maps = WithMaps(sources[static_cast<size_t>(r)], start);
        next[static_cast<size_t>(r)] = with_maps.empty() ? start[static_cast<size_t>(r)] : RawPatchMatch(finer, r, with_maps, upsampled, start);
        progress.Tick();
      }
      current = std::move(next);
    }
    progress.Finish();
  }
  // What the full-scale maps say photometrically (COLMAP's *.photometric.bin), for diagnosis.
  for (int r : references) {
    DepthNormalMap m = current[static_cast<size_t>(r)];
    for (size_t i = 0; i < m.depth.values.size(); ++i)
      if (m.cost.empty() || m.cost[i] > o.max_cost) {
        m.depth.values[i] = 0;
        m.normal.values[i] = m.normal.values[i + m.depth.values.size()] = m.normal.values[i + 2 * m.depth.values.size()] = 0;
      }
    out.photometric[static_cast<size_t>(r)] = std::move(m);
  }
  // The final geometric pass, thresholded as at a single scale.
  if (o.geometric_iterations > 0) {
    Progress progress("PatchMatch geometric", references.size());
    for (int r : references) {
      const std::vector<int> with_maps = WithMaps(sources[static_cast<size_t>(r)], current);
      out.geometric[static_cast<size_t>(r)] = with_maps.empty() ? out.photometric[static_cast<size_t>(r)] : PatchMatch(views, r, with_maps, o, &current);
      progress.Tick();
    }
    progress.Finish();
  } else {
    out.geometric = out.photometric;
  }
  out.geometric_seconds = Seconds(t_geo);
  return out;
}

}  // namespace phenopod
