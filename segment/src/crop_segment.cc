// The paper's crop-specific segmentation steps (section 5.1) and the per-frame pipeline.
#include <Eigen/Geometry>
#include <emmintrin.h>
#include <chrono>
#include <ctime>
#include <cmath>
#include <algorithm>
#include <limits>
#include <opencv2/imgproc.hpp>

#include <spdlog/spdlog.h>

#include "phenopod/segment/crop.h"
#include "phenopod/segment/crop_stage.h"
#include "crop_regions.h"
#include "crop_simd.h"

namespace phenopod::crop {
namespace {

using Mask = std::vector<uint8_t>;

size_t Count(const Mask& m) { return static_cast<size_t>(std::count(m.begin(), m.end(), 1)); }

// A rule set's bounds as floats that decide every float feature exactly as the double bound
// does: x <= d exactly when x <= the largest float not above d (x >= d: the smallest float not
// below d); NaN fails both. So the passes below compare in float, and vectorize.
struct FloatRules {
  float max_gz, max_gi, max_curvature, min_api;
  int32_t min_nc;
  bool curvature_rule;  // a curvature rule needs a defined delta (NaN fails); 1.0 means no rule
};

FloatRules Rules(const Thresholds& t) {
  return {FloatAtMost(t.max_gz), FloatAtMost(t.max_gi), FloatAtMost(t.max_curvature), FloatAtLeast(t.min_api), t.min_nc, t.max_curvature < 1.0};
}

// out[i] = the pixel is valid and passes the rules, the curvature rule only `with_curvature`.
// Branchless (& instead of &&: the rules mispredicted) over restrict pointers (a byte store
// may alias anything, so through the vectors every pointer was reloaded per pixel; perf).
void PassRules(const Frame& fr, const Features& f, const FloatRules& r, bool with_curvature, uint8_t* __restrict out) {
  const size_t n = fr.size();
  const uint8_t* __restrict valid = fr.valid.data();
  const float* __restrict gz = f.gz.data();
  const float* __restrict gi = f.gi.data();
  const float* __restrict api = f.api.data();
  const float* __restrict curvature = f.curvature.data();
  const uint16_t* __restrict nc = f.nc.data();
  const float max_gz = r.max_gz, max_gi = r.max_gi, min_api = r.min_api, max_curvature = r.max_curvature;
  const int32_t min_nc = r.min_nc;
  const bool no_curvature = !(with_curvature && r.curvature_rule);
  // Sixteen pixels at a time with SSE2 (the x86-64 baseline; GCC's -O2 left the loop scalar):
  // the same float comparisons, packed to bytes.
  const __m128 vgz = _mm_set1_ps(max_gz), vgi = _mm_set1_ps(max_gi), vapi = _mm_set1_ps(min_api), vcu = _mm_set1_ps(max_curvature);
  const __m128 all_curvature = no_curvature ? _mm_castsi128_ps(_mm_set1_epi32(-1)) : _mm_setzero_ps();
  const __m128i nc_floor = _mm_set1_epi32(min_nc - 1), zero = _mm_setzero_si128(), one = _mm_set1_epi8(1);
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    __m128i pass[4];
    const __m128i nc16[2] = {_mm_loadu_si128(reinterpret_cast<const __m128i*>(nc + i)),
                             _mm_loadu_si128(reinterpret_cast<const __m128i*>(nc + i + 8))};
    for (int g = 0; g < 4; ++g) {
      const size_t j = i + 4 * static_cast<size_t>(g);
      __m128 ok = _mm_and_ps(_mm_cmple_ps(_mm_loadu_ps(gz + j), vgz), _mm_cmple_ps(_mm_loadu_ps(gi + j), vgi));
      ok = _mm_and_ps(ok, _mm_cmpge_ps(_mm_loadu_ps(api + j), vapi));
      ok = _mm_and_ps(ok, _mm_or_ps(all_curvature, _mm_cmple_ps(_mm_loadu_ps(curvature + j), vcu)));
      const __m128i counts = g % 2 ? _mm_unpackhi_epi16(nc16[g / 2], zero) : _mm_unpacklo_epi16(nc16[g / 2], zero);
      pass[g] = _mm_and_si128(_mm_castps_si128(ok), _mm_cmpgt_epi32(counts, nc_floor));
    }
    const __m128i packed = _mm_packs_epi16(_mm_packs_epi32(pass[0], pass[1]), _mm_packs_epi32(pass[2], pass[3]));
    const __m128i is_valid = _mm_xor_si128(_mm_cmpeq_epi8(_mm_loadu_si128(reinterpret_cast<const __m128i*>(valid + i)), zero), _mm_set1_epi8(-1));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + i), _mm_and_si128(_mm_and_si128(packed, is_valid), one));
  }
  for (; i < n; ++i)
    out[i] = static_cast<uint8_t>((valid[i] != 0) & (gz[i] <= max_gz) & (gi[i] <= max_gi) & (static_cast<int32_t>(nc[i]) >= min_nc) &
                                  (api[i] >= min_api) & (no_curvature | (curvature[i] <= max_curvature)));
}

Mask Threshold(const Frame& fr, const Features& f, const Thresholds& t) {
  Mask m(fr.size());
  PassRules(fr, f, Rules(t), true, m.data());
  return m;
}

cv::Mat AsMat(const Frame& fr, Mask& m) { return cv::Mat(fr.height, fr.width, CV_8U, m.data()); }

// Removes 8-connected 2-D regions under `min_px` (and, when max_mean_gi is given, those whose
// mean G_I is higher). By runs (LabelRuns8): the sums per region in pixel order, as before.
void FilterRegions2d(const Frame& fr, const Features& f, int min_px, double max_mean_gi, Mask* m) {
  thread_local Runs runs;
  thread_local std::vector<int32_t> area;
  thread_local std::vector<double> gi_sum;
  thread_local std::vector<uint8_t> keep;
  LabelRuns8(m->data(), fr.width, fr.height, &runs);
  const size_t count = static_cast<size_t>(runs.count);
  area.assign(count, 0);
  gi_sum.assign(count, 0.0);
  const float* __restrict gi = f.gi.data();
  const bool mean_rule = max_mean_gi < 1e9;
  for (size_t k = 0; k < runs.size(); ++k) {
    const size_t c = static_cast<size_t>(runs.label[k]);
    area[c] += runs.end[k] - runs.begin[k];
    if (mean_rule) {
      double sum = gi_sum[c];
      for (int32_t i = runs.begin[k]; i < runs.end[k]; ++i) sum += gi[i];
      gi_sum[c] = sum;
    }
  }
  keep.assign(count, 1);
  for (size_t c = 1; c < count; ++c) keep[c] = area[c] >= min_px && (!mean_rule || gi_sum[c] / area[c] <= max_mean_gi);
  uint8_t* mask = m->data();
  for (size_t k = 0; k < runs.size(); ++k)
    if (!keep[static_cast<size_t>(runs.label[k])]) std::fill(mask + runs.begin[k], mask + runs.end[k], 0);
}

// Removes 8-connected 2-D regions whose median G_I or G_z is above the bound (0: no bound).
// The median of a region's n values (the element at n / 2 in sorted order) is above a bound
// exactly when at most n / 2 of them are at or below it, so counts decide, without gathering
// and selecting (nth_element was ~2.5 % of a green-bean frame, perf).
void FilterRegionsMedian(const Frame& fr, const Features& f, double max_gi, double max_gz, Mask* m) {
  thread_local Runs runs;
  thread_local std::vector<int32_t> size, gi_low, gz_low;
  LabelRuns8(m->data(), fr.width, fr.height, &runs);
  const size_t count = static_cast<size_t>(runs.count);
  if (count <= 1) return;
  size.assign(count, 0);
  gi_low.assign(count, 0);
  gz_low.assign(count, 0);
  const float* __restrict gi = f.gi.data();
  const float* __restrict gz = f.gz.data();
  for (size_t k = 0; k < runs.size(); ++k) {
    const size_t c = static_cast<size_t>(runs.label[k]);
    int32_t low_i = 0, low_z = 0;
    for (int32_t i = runs.begin[k]; i < runs.end[k]; ++i) {
      low_i += gi[i] <= max_gi;
      low_z += gz[i] <= max_gz;
    }
    size[c] += runs.end[k] - runs.begin[k];
    gi_low[c] += low_i;
    gz_low[c] += low_z;
  }
  uint8_t* mask = m->data();
  for (size_t k = 0; k < runs.size(); ++k) {
    const size_t c = static_cast<size_t>(runs.label[k]);
    const int32_t mid = size[c] / 2;
    const bool drop = (max_gi > 0 && gi_low[c] <= mid) || (max_gz > 0 && gz_low[c] <= mid);
    if (drop) std::fill(mask + runs.begin[k], mask + runs.end[k], 0);
  }
}

// Adds to `m` every 3-D neighbour that `allowed` accepts, repeatedly: until nothing changes
// (rounds < 0) or for `rounds` rounds. The first round starts from every point of m, or, with
// `from`, from the points of *from that are in m: *from must then hold every point of m with a
// neighbour outside m (a point whose neighbours are all in m adds nothing, so the result is the
// same). With `border`, it receives such a superset for the grown m: the points that met a
// neighbour `allowed` refused, and the last front when the rounds ran out (`from` may be it). The crop steps chain
// their growing steps through it, so a later step does not walk the interior again.
// Raw restrict pointers and a preallocated front: through the vectors, every mask store (a char
// may alias anything) made the compiler reload the graph's and the fronts' pointers (perf).
template <class Allowed>
void Grow3d(const Features& f, int rounds, Mask* m, Allowed allowed, const std::vector<int32_t>* from, std::vector<int32_t>* border) {
  thread_local std::vector<int32_t> front_buf, next_buf, border_buf;
  const size_t n = m->size();
  // Every point enters a front at most once (it is added to m when it does), so n each suffices.
  front_buf.resize(n);
  next_buf.resize(n);
  border_buf.resize(n);
  uint8_t* __restrict mask = m->data();
  const int32_t* __restrict start = f.start.data();
  const int32_t* __restrict adj = f.adj.data();
  int32_t* __restrict front = front_buf.data();
  int32_t* __restrict next = next_buf.data();
  int32_t* __restrict out = border_buf.data();
  size_t front_size = 0, out_size = 0;
  if (from) {
    for (int32_t p : *from) {
      front[front_size] = p;
      front_size += mask[static_cast<size_t>(p)] != 0;
    }
  } else {
    for (size_t i = 0; i < n; ++i) {
      front[front_size] = static_cast<int32_t>(i);
      front_size += mask[i] != 0;
    }
  }
  for (int round = 0; (rounds < 0 || round < rounds) && front_size > 0; ++round) {
    size_t next_size = 0;
    for (size_t e = 0; e < front_size; ++e) {
      const int32_t p = front[e];
      bool refused = false;
      // Without branches: whether a neighbour is already in the mask mispredicted (perf).
      // A neighbour added here is in the mask for the next one at once, as before.
      for (int32_t k = start[static_cast<size_t>(p)]; k < start[static_cast<size_t>(p) + 1]; ++k) {
        const int32_t q = adj[static_cast<size_t>(k)];
        const bool free = !mask[static_cast<size_t>(q)];
        const bool ok = allowed(p, q);
        const bool add = free & ok;
        refused |= free & !ok;
        mask[static_cast<size_t>(q)] |= static_cast<uint8_t>(add);
        next[next_size] = q;
        next_size += add;
      }
      out[out_size] = p;
      out_size += refused;
    }
    std::swap(front, next);
    front_size = next_size;
  }
  if (!border) return;
  // The front left when the rounds ran out: added, not yet grown from.
  for (size_t e = 0; e < front_size; ++e) out[out_size++] = front[e];
  border->assign(out, out + out_size);
}

// Removes 3-D regions (10 mm connectivity) of `m` with fewer than `min_points` points.
void FilterRegions3d(const Features& f, int min_points, Mask* m) {
  uint8_t* mask = m->data();
  RemoveSmallRegions(
      f, m->size(), min_points, [mask](size_t i) { return mask[i] != 0; }, [](size_t) { return false; },
      [mask](size_t i) { mask[i] = 0; });
}

}  // namespace

Mask SegmentGreenBean(const Frame& fr, const Features& f, const GreenBeanOptions& o) {
  // Step 1: S1 and S2 (Eqs. 2-3).
  Mask s1 = Threshold(fr, f, o.s1), s2 = Threshold(fr, f, o.s2);
  // Step 2: 2-D regions that are small or not smooth in amplitude are removed: S11, S21.
  FilterRegions2d(fr, f, o.min_region_px, o.max_region_mean_gi, &s1);
  FilterRegions2d(fr, f, o.min_region_px, o.max_region_mean_gi, &s2);
  // Step 3: grow S11 in 3-D into S21 until no point is added, then drop small 3-D regions: S12.
  // The growing steps hand on the border of the mask (Grow3d); the region filter between them
  // removes whole 3-D regions, so a kept point's neighbours stay in the mask, and the removed
  // points are skipped by the next step (they are not in the mask).
  thread_local std::vector<int32_t> border;
  const uint8_t* __restrict valid = fr.valid.data();
  const uint8_t* __restrict in_s2 = s2.data();
  Grow3d(f, -1, &s1, [in_s2](int32_t, int32_t q) { return in_s2[static_cast<size_t>(q)] != 0; }, nullptr, &border);
  FilterRegions3d(f, o.min_leaf_points, &s1);
  // Step 4: add every 3-D neighbour (a removed point within 10 mm), five times: S13.
  Grow3d(f, o.expand_iterations, &s1, [valid](int32_t, int32_t q) { return valid[static_cast<size_t>(q)] != 0; }, &border, &border);
  // Step 5: boundary recovery under Eqs. 4-6, five times.
  const float dz = static_cast<float>(o.boundary_max_dz_mm / 1000.0);
  const float* __restrict z = fr.z.data();
  const float* __restrict gz = f.gz.data();
  const float* __restrict gi = f.gi.data();
  const double max_gz = o.boundary_max_gz, max_gi = o.boundary_max_gi;
  Grow3d(f, o.boundary_iterations, &s1, [=](int32_t p, int32_t q) {
    const size_t pi = static_cast<size_t>(p), qi = static_cast<size_t>(q);
    return (valid[qi] != 0) & (std::abs(z[qi] - z[pi]) <= dz) & (gz[qi] <= max_gz) & (gi[qi] <= max_gi);
  }, &border, nullptr);
  // Ours, after the paper's step 5: its step-2 smoothness rule applied to the recovered leaves.
  // A final 2-D region whose median G_I or G_z is above these is rough background (a weed grown
  // from a few seeds), not a smooth bean leaf. The median, not the paper's mean: recovered
  // regions include their boundary, whose gradients against the soil would dominate a mean.
  if (o.final_max_median_gi > 0 || o.final_max_median_gz > 0) FilterRegionsMedian(fr, f, o.final_max_median_gi, o.final_max_median_gz, &s1);
  return s1;
}

Mask SegmentBroccoli(const Frame& fr, const Features& f, const std::vector<float>& height_mm, const BroccoliOptions& o) {
  const int w = fr.width, h = fr.height;
  // Step 1: S1 and S2 (Eqs. 7-8).
  Mask s1 = Threshold(fr, f, o.s1), s2 = Threshold(fr, f, o.s2);
  if (spdlog::should_log(spdlog::level::debug)) spdlog::debug("broccoli S1 {} S2 {}", Count(s1), Count(s2));
  // Step 2: opening with a square element, then 2-D regions under min_region_px removed: S12.
  {
    cv::Mat m = AsMat(fr, s1);
    cv::morphologyEx(m, m, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(o.opening_px, o.opening_px)));
  }
  FilterRegions2d(fr, f, o.min_region_px, 1e9, &s1);
  // Step 3: grow in 3-D into S2 until nothing is added; 3-D regions under 30 points removed: S13.
  // The border of the mask handed from step 3 to step 4, as in SegmentGreenBean.
  thread_local std::vector<int32_t> border;
  const uint8_t* __restrict valid = fr.valid.data();
  const uint8_t* __restrict in_s2 = s2.data();
  Grow3d(f, -1, &s1, [in_s2](int32_t, int32_t q) { return in_s2[static_cast<size_t>(q)] != 0; }, nullptr, &border);
  FilterRegions3d(f, o.min_region_points, &s1);
  if (spdlog::should_log(spdlog::level::debug)) spdlog::debug("broccoli S13 {}", Count(s1));
  // Step 4: any valid point within 10 mm of the foreground, twice: S14.
  Grow3d(f, o.expand_iterations, &s1, [valid](int32_t, int32_t q) { return valid[static_cast<size_t>(q)] != 0; }, &border, &border);
  const Mask s14 = s1;
  // Step 5: 3x3 dilation restricted to API > dilation_min_api, five times: S15.
  Mask s15 = s1;
  {
    Mask grown(s15.size()), allowed(s15.size());
    for (size_t i = 0; i < s15.size(); ++i) allowed[i] = fr.valid[i] && f.api[i] > o.dilation_min_api;
    const cv::Mat element = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3));
    for (int it = 0; it < o.dilation_iterations; ++it) {
      cv::Mat src = AsMat(fr, s15), dst(h, w, CV_8U, grown.data());
      cv::dilate(src, dst, element);
      for (size_t i = 0; i < s15.size(); ++i) s15[i] = static_cast<uint8_t>(s15[i] | (grown[i] & allowed[i]));
    }
  }
  // Step 6: flood from the border background of S14; water moves to a 4-neighbour whose height
  // is at most dam_mm above the pixel it is on. Invalid pixels pass water on at its level.
  std::vector<float> level(s15.size(), std::numeric_limits<float>::quiet_NaN());
  std::vector<uint8_t> wet(s15.size(), 0);
  // A FIFO over one array: every pixel enters at most once.
  std::vector<int32_t> queue(s15.size());
  size_t head = 0, tail = 0;
  // An invalid seed holds water at ground level: the frame's 5th-percentile height.
  float ground = 0;
  {
    std::vector<float> hs;
    for (size_t i = 0; i < s15.size(); i += 3)
      if (fr.valid[i]) hs.push_back(height_mm[i]);
    if (!hs.empty()) {
      std::nth_element(hs.begin(), hs.begin() + static_cast<long>(hs.size() / 20), hs.end());
      ground = hs[hs.size() / 20];
    }
  }
  auto seed = [&](int u, int v) {
    const size_t i = static_cast<size_t>(v) * w + u;
    if (s14[i] || wet[i]) return;
    wet[i] = 1;
    level[i] = fr.valid[i] ? height_mm[i] : ground;
    queue[tail++] = static_cast<int32_t>(i);
  };
  for (int u = 0; u < w; ++u) seed(u, 0), seed(u, h - 1);
  for (int v = 0; v < h; ++v) seed(0, v), seed(w - 1, v);
  const float dam = static_cast<float>(o.dam_mm);
  // Dry land the water never enters: S14 unless the paper's flood_into_core.
  Mask blocked(s15.size(), 0);
  if (!o.flood_into_core) blocked = s14;
  while (head < tail) {
    const int32_t p = queue[head++];
    const int v = p / w, u = p - v * w;
    const float lp = level[static_cast<size_t>(p)];
    // The 4-neighbours inside the frame, in the order left, right, up, down.
    int32_t nq[4];
    int count = 0;
    if (u > 0) nq[count++] = p - 1;
    if (u + 1 < w) nq[count++] = p + 1;
    if (v > 0) nq[count++] = p - w;
    if (v + 1 < h) nq[count++] = p + w;
    for (int k = 0; k < count; ++k) {
      const size_t q = static_cast<size_t>(nq[k]);
      if (wet[q] | blocked[q]) continue;
      if (fr.valid[q]) {
        if (!(height_mm[q] <= lp + dam)) continue;
        level[q] = height_mm[q];
      } else {
        level[q] = lp;
      }
      wet[q] = 1;
      queue[tail++] = static_cast<int32_t>(q);
    }
  }
  Mask out(s15.size(), 0);
  for (size_t i = 0; i < out.size(); ++i) out[i] = s15[i] && !wet[i] && fr.valid[i];
  if (spdlog::should_log(spdlog::level::debug)) spdlog::debug("broccoli S14 {} S15 {} dry {}", Count(s14), Count(s15), Count(out));
  FilterRegions3d(f, o.min_plant_points, &out);
  if (spdlog::should_log(spdlog::level::debug)) spdlog::debug("broccoli final {}", Count(out));
  return out;
}

FrameResult ProcessFrame(Frame fr, Crop crop, const Eigen::Matrix4d& world_from_camera, const CropOptions& o,
                         bool pcl_baseline) {
  // Per-step times in thread CPU time: the figure a loaded, shared machine does not inflate by
  // time slicing (the bench runs one thread).
  struct Clock {
    static double now() {
      timespec t;
      clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
      return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
    }
  };
  auto ms = [](double a, double b) { return b - a; };
  FrameResult r;
  // Per thread and reused: every field is fully rewritten for each frame, and reusing the
  // buffers avoids the page faults of fresh multi-megabyte allocations per frame.
  thread_local Features f;
  const auto t0 = Clock::now();
  // Ours: delta is computed after the other features, only where a curvature rule is reached
  // (ComputeCurvature); the PCL baseline computes it everywhere, as the paper's step 2.
  if (pcl_baseline) ComputeNeighboursPcl(fr, o, &f);
  else ComputeNeighbours(fr, o, &f, false);
  const auto t1 = Clock::now();
  RemoveSparseRegions(o, f, &fr);
  const auto t2 = Clock::now();
  ComputeGradients(fr, &f);
  const auto t3 = Clock::now();
  ComputeApi(fr, &f);
  const auto t4 = Clock::now();
  const size_t n = fr.size();
  r.height_m.resize(n);
  thread_local std::vector<float> height_mm;
  height_mm.resize(n);
  const Eigen::Matrix4f m = world_from_camera.cast<float>();
  // Computed everywhere and selected (no branch on the valid mask, which mispredicts; the
  // invalid pixels' values are discarded). Measurably faster, see PassRules.
  const float m20 = m(2, 0), m21 = m(2, 1), m22 = m(2, 2), m23 = m(2, 3);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  {
    // Through restrict pointers, so that it vectorizes (see PassRules).
    const float* __restrict X = fr.x.data();
    const float* __restrict Y = fr.y.data();
    const float* __restrict Z = fr.z.data();
    const uint8_t* __restrict valid = fr.valid.data();
    float* __restrict height = r.height_m.data();
    float* __restrict hmm = height_mm.data();
    for (size_t i = 0; i < n; ++i) {
      const float z = m20 * X[i] + m21 * Y[i] + m22 * Z[i] + m23;
      height[i] = valid[i] ? z : nan;
      hmm[i] = valid[i] ? z * 1000.0f : 0.0f;
    }
  }
  // Ours, not the paper's: a crop pixel stands above the soil. Points lower than
  // min_crop_height_m take no part in S1/S2 or any growing step (0 = the paper). The frame's
  // own mask is narrowed for the crop steps and restored for the labels (no frame copy).
  const std::vector<uint8_t> all_valid = fr.valid;
  if (o.min_crop_height_m > 0) {
    // h < d exactly when h < the smallest float not below d (FloatAtLeast); NaN fails both.
    const float min_height = FloatAtLeast(o.min_crop_height_m);
    uint8_t* __restrict valid = fr.valid.data();
    const float* __restrict height = r.height_m.data();
    for (size_t i = 0; i < n; ++i) valid[i] = static_cast<uint8_t>(valid[i] & !(height[i] < min_height));
  }
  const Thresholds* sets[2] = {crop == Crop::kBroccoli ? &o.broccoli.s1 : &o.greenbean.s1,
                               crop == Crop::kBroccoli ? &o.broccoli.s2 : &o.greenbean.s2};
  if (!pcl_baseline && (sets[0]->max_curvature < 1.0 || sets[1]->max_curvature < 1.0)) {
    thread_local std::vector<uint8_t> wanted, other;
    wanted.resize(n);
    other.resize(n);
    const FloatRules rules[2] = {Rules(*sets[0]), Rules(*sets[1])};
    // A set without a curvature rule asks for no delta.
    if (rules[0].curvature_rule) PassRules(fr, f, rules[0], false, wanted.data());
    else std::fill(wanted.begin(), wanted.end(), 0);
    if (rules[1].curvature_rule) {
      PassRules(fr, f, rules[1], false, other.data());
      for (size_t i = 0; i < n; ++i) wanted[i] |= other[i];
    }
    ComputeCurvature(fr, o, wanted, &f);
  }
  const auto t4c = Clock::now();
  const std::vector<uint8_t> mask = crop == Crop::kBroccoli ? SegmentBroccoli(fr, f, height_mm, o.broccoli)
                                                            : SegmentGreenBean(fr, f, o.greenbean);
  fr.valid = all_valid;
  std::vector<uint8_t> crop_mask = mask;
  if (crop == Crop::kBroccoli && o.broccoli.min_plant_area_cm2 > 0) {
    // Ours, not the paper's: a broccoli plant is big; a crop component whose top-view area is
    // under min_plant_area_cm2 and that the left/right image edge does not cut is a weed.
    // By runs (LabelRuns8), the areas summed in pixel order as before.
    thread_local Runs runs;
    thread_local std::vector<double> area;
    thread_local std::vector<uint8_t> cut;
    LabelRuns8(crop_mask.data(), fr.width, fr.height, &runs);
    const size_t count = static_cast<size_t>(runs.count);
    area.assign(count, 0.0);
    cut.assign(count, 0);
    const double f_px = f.focal_px > 0 ? f.focal_px : 223.0;
    const Eigen::Vector3f up(m(2, 0), m(2, 1), m(2, 2));
    const int w = fr.width;
    for (size_t k = 0; k < runs.size(); ++k) {
      const size_t c = static_cast<size_t>(runs.label[k]);
      const int32_t b = runs.begin[k], e = runs.end[k];
      cut[c] |= static_cast<uint8_t>(b % w == 0 || (e - 1) % w == w - 1);
      double sum = area[c];
      for (int32_t i = b; i < e; ++i) sum += TopViewArea(fr, static_cast<size_t>(i), up, f_px);
      area[c] = sum;
    }
    for (size_t k = 0; k < runs.size(); ++k) {
      const size_t c = static_cast<size_t>(runs.label[k]);
      if (!cut[c] && area[c] * 1e4 < o.broccoli.min_plant_area_cm2) std::fill(crop_mask.data() + runs.begin[k], crop_mask.data() + runs.end[k], 0);
    }
  }
  r.labels.resize(n);
  {
    // In float (h > d exactly when h > FloatAtMost(d)) over restrict pointers, so it vectorizes.
    const float weed_floor = FloatAtMost(o.weed_min_height_m);
    const uint8_t* __restrict cm = crop_mask.data();
    const uint8_t* __restrict valid = fr.valid.data();
    const float* __restrict height = r.height_m.data();
    uint8_t* __restrict labels = r.labels.data();
    for (size_t i = 0; i < n; ++i) {
      const uint8_t label = cm[i] ? 6 : (height[i] > weed_floor ? 5 : 3);
      labels[i] = valid[i] ? label : 0;
    }
  }
  const auto t5 = Clock::now();
  r.focal_px = f.focal_px;
  r.times.neighbours = ms(t0, t1);
  r.times.noise = ms(t1, t2);
  r.times.gradients = ms(t2, t3);
  r.times.api = ms(t3, t4);
  r.times.curvature = ms(t4, t4c);
  r.times.segment = ms(t4c, t5);
  r.times.total = ms(t0, t5);
  return r;
}

}  // namespace phenopod::crop
