// Frame reading, options and the per-pixel features of the paper (crop.h).
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <Eigen/Eigenvalues>
#include <immintrin.h>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <numeric>
#include <opencv2/imgproc.hpp>

#include "phenopod/core/config_subtree.h"
#include "phenopod/core/error.h"
#include "phenopod/segment/crop.h"
#include "crop_regions.h"
#include "crop_simd.h"

namespace phenopod::crop {

const char* CropName(Crop crop) { return crop == Crop::kBroccoli ? "broccoli" : "greenbean"; }

bool ParseCrop(const std::string& name, Crop* crop) {
  if (name == "broccoli") *crop = Crop::kBroccoli;
  else if (name == "greenbean") *crop = Crop::kGreenBean;
  else return false;
  return true;
}

void Thresholds::Declare(OptionSet& s, const std::string& p, bool with_gi, bool with_curvature) {
  s.Add(p + ".max_gz", &max_gz, "depth Sobel magnitude G_z <= this, mm", AtLeast(0.0));
  if (with_gi) s.Add(p + ".max_gi", &max_gi, "amplitude Sobel magnitude G_I <= this, 8-bit", AtLeast(0.0));
  s.Add(p + ".min_nc", &min_nc, "3-D neighbour count N_C >= this", AtLeast(0));
  if (with_curvature) s.Add(p + ".max_curvature", &max_curvature, "PCA curvature delta <= this", InRange(0.0, 1.0));
  s.Add(p + ".min_api", &min_api, "amplitude percentile index API >= this", InRange(0.0, 1.0));
}

void GreenBeanOptions::Declare(OptionSet& s) {
  const std::string p = "crop.greenbean.";
  s1.Declare(s, p + "s1", true, true);
  s2.Declare(s, p + "s2", true, true);
  s.Add(p + "min_region_px", &min_region_px, "step 2: 2-D regions of S1/S2 below this are removed", AtLeast(1));
  s.Add(p + "max_region_mean_gi", &max_region_mean_gi, "step 2: regions with a higher mean G_I are removed", AtLeast(0.0));
  s.Add(p + "min_leaf_points", &min_leaf_points, "step 3: 3-D regions below this are removed", AtLeast(1));
  s.Add(p + "expand_iterations", &expand_iterations, "step 4: 3-D expansion rounds", InRange(0, 100));
  s.Add(p + "boundary_max_dz_mm", &boundary_max_dz_mm, "step 5 (Eq. 4): |Zq - Zp| <= this, mm", AtLeast(0.0));
  s.Add(p + "boundary_max_gz", &boundary_max_gz, "step 5 (Eq. 5): G_zq <= this", AtLeast(0.0));
  s.Add(p + "boundary_max_gi", &boundary_max_gi, "step 5 (Eq. 6): G_Iq <= this", AtLeast(0.0));
  s.Add(p + "boundary_iterations", &boundary_iterations, "step 5 rounds", InRange(0, 100));
  s.Add(p + "track_min_reappear", &track_min_reappear, "a crop component must be linked in this share of the other frames that should show it (0: off)", InRange(0.0, 1.0));
  s.Add(p + "track_vote", &track_vote, "a point is crop when this share of the views that see it call it crop (0: off)", InRange(0.0, 1.0));
  s.Add(p + "final_max_median_gi", &final_max_median_gi, "final 2-D regions with a higher median G_I are removed (0: off)", AtLeast(0.0));
  s.Add(p + "final_max_median_gz", &final_max_median_gz, "final 2-D regions with a higher median G_z are removed, mm (0: off)", AtLeast(0.0));
}

void BroccoliOptions::Declare(OptionSet& s) {
  const std::string p = "crop.broccoli.";
  s1.Declare(s, p + "s1", false, false);
  s2.Declare(s, p + "s2", true, false);
  s.Add(p + "opening_px", &opening_px, "step 2: opening structuring element side, px", InRange(1, 15));
  s.Add(p + "min_region_px", &min_region_px, "step 2: 2-D regions below this are removed", AtLeast(1));
  s.Add(p + "min_region_points", &min_region_points, "step 3: 3-D regions below this are removed", AtLeast(1));
  s.Add(p + "expand_iterations", &expand_iterations, "step 4: 10 mm expansion rounds", InRange(0, 100));
  s.Add(p + "dilation_min_api", &dilation_min_api, "step 5: dilation adds only pixels with API above this", InRange(0.0, 1.0));
  s.Add(p + "dilation_iterations", &dilation_iterations, "step 5: 3x3 dilation rounds", InRange(0, 100));
  s.Add(p + "dam_mm", &dam_mm, "step 6: flood climbs at most this per pixel step, mm", AtLeast(0.0));
  s.Add(p + "min_plant_points", &min_plant_points, "step 6: 3-D regions below this are removed", AtLeast(1));
  s.Add(p + "min_plant_area_cm2", &min_plant_area_cm2, "crop components with a smaller top-view area (not cut by the image edge) are weeds, cm2 (0: the paper)", AtLeast(0.0));
  s.Add(p + "min_track_area_cm2", &min_track_area_cm2, "a track (a crop object linked through frames) whose largest top-view area is smaller is weed, cm2 (0: off)", AtLeast(0.0));
  s.Add(p + "track_min_reappear", &track_min_reappear, "a crop component must be linked in this share of the other frames that should show it (0: off)", InRange(0.0, 1.0));
  s.Add(p + "track_vote", &track_vote, "a point is crop when this share of the views that see it call it crop (0: off)", InRange(0.0, 1.0));
  s.Add(p + "flood_into_core", &flood_into_core, "step 6: the flood may cover S14 too (the paper; false: S14 stays dry)");
}

void CropOptions::Declare(OptionSet& s) {
  s.Add("crop.frame_width", &frame_width, "expected frame width, px", InRange(8, 4096));
  s.Add("crop.frame_height", &frame_height, "expected frame height, px", InRange(8, 4096));
  s.Add("crop.amplitude_full_scale", &amplitude_full_scale, "PCD intensity that maps to 8-bit 255", GreaterThan(0.0));
  s.Add("crop.saturation_amplitude", &saturation_amplitude, "8-bit amplitude at or above which a pixel is saturated noise", InRange(1.0, 256.0));
  s.Add("crop.max_depth_m", &max_depth_m, "points deeper than this are noise, m", GreaterThan(0.0));
  s.Add("crop.neighbour_radius_m", &neighbour_radius_m, "3-D neighbourhood radius, m", InRange(0.001, 0.1));
  s.Add("crop.max_window_px", &max_window_px, "largest half-window of the neighbour search, px", InRange(1, 20));
  s.Add("crop.curvature_min_neighbours", &curvature_min_neighbours, "delta needs this many neighbours", AtLeast(2));
  s.Add("crop.min_region_points", &min_region_points, "3-D regions below this are sparse noise", AtLeast(1));
  s.Add("crop.weed_min_height_m", &weed_min_height_m, "non-crop points higher than this above ground are weed, m", AtLeast(0.0));
  s.Add("crop.min_crop_height_m", &min_crop_height_m, "points lower than this above ground are never crop (0: the paper's rule set), m", AtLeast(0.0));
  s.Add("crop.min_detection_px", &min_detection_px, "crop components below this many pixels are not detections", AtLeast(1.0));
  s.Add("crop.broccoli_merge_m", &broccoli_merge_m, "broccoli detections closer than this are one plant, m", GreaterThan(0.0));
  s.Add("crop.greenbean_merge_m", &greenbean_merge_m, "green-bean detections closer than this are one canopy cluster, m", GreaterThan(0.0));
  s.Add("crop.track_frames", &track_frames, "link crop components through this many following frames (0: per-frame decisions only)", InRange(0, 50));
  s.Add("crop.track_min_overlap", &track_min_overlap, "share of a component's projected points that must land on one component of another frame to link them", InRange(0.01, 1.0));
  s.Add("crop.track_max_depth_m", &track_max_depth_m, "a projected point lands on a pixel whose measured depth is within this, m", GreaterThan(0.0));
  s.Add("crop.skip_bad_frames", &skip_bad_frames, "skip and list bad frames (false: the first bad frame is exit 3)");
  s.Add("crop.max_skipped_fraction", &max_skipped_fraction, "more skipped frames than this fraction is exit 3", InRange(0.0, 1.0));
  s.Add("crop.write_clouds", &write_clouds, "write <capture>.labels.pcd (labelled organized cloud)");
  greenbean.Declare(s);
  broccoli.Declare(s);
}

CropOptions LoadCropOptions(const std::string& config_file, const std::vector<std::string>& overrides) {
  return LoadOptionsSubtree<CropOptions>("crop", config_file, overrides);
}

Frame FrameFromCloud(const PcdCloud& in, const std::filesystem::path& file, const CropOptions& o) {
  if (static_cast<int>(in.width) != o.frame_width || static_cast<int>(in.height) != o.frame_height)
    throw InputError(file, "frame is " + std::to_string(in.width) + "x" + std::to_string(in.height) + ", expected " +
                               std::to_string(o.frame_width) + "x" + std::to_string(o.frame_height) +
                               " (segment.crop.frame_width/frame_height; the thresholds assume this sensor)");
  for (const char* field : {"x", "y", "z", "intensity"})
    if (!in.Has(field)) throw InputError(file, std::string("frame has no '") + field + "' field (amplitude is 'intensity')");
  Frame f;
  f.width = static_cast<int>(in.width);
  f.height = static_cast<int>(in.height);
  const size_t n = f.size();
  f.x.resize(n);
  f.y.resize(n);
  f.z.resize(n);
  f.amplitude.resize(n);
  f.valid.assign(n, 0);
  const auto &x = in.Field("x"), &y = in.Field("y"), &z = in.Field("z"), &a = in.Field("intensity");
  const std::vector<double>* valid = in.Has("valid") ? &in.Field("valid") : nullptr;
  const double scale = 255.0 / o.amplitude_full_scale;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  size_t finite = 0, kept = 0;
  for (size_t i = 0; i < n; ++i) {
    const bool ok = std::isfinite(x[i]) && std::isfinite(y[i]) && std::isfinite(z[i]) && z[i] > 0 &&
                    (valid == nullptr || (*valid)[i] != 0);
    finite += ok;
    const double amp = std::isfinite(a[i]) ? std::min(255.0, std::max(0.0, a[i] * scale)) : 255.0;
    f.amplitude[i] = static_cast<float>(amp);
    // Initial noise filter: saturated amplitude, or deeper than max_depth_m.
    const bool keep = ok && amp < o.saturation_amplitude && z[i] <= o.max_depth_m;
    f.valid[i] = keep;
    kept += keep;
    f.x[i] = keep ? static_cast<float>(x[i]) : nan;
    f.y[i] = keep ? static_cast<float>(y[i]) : nan;
    f.z[i] = keep ? static_cast<float>(z[i]) : nan;
  }
  if (finite == 0) throw InputError(file, "no valid pixel in the frame (depth NaN or zero everywhere)");
  if (kept == 0) throw InputError(file, "every pixel is saturated or deeper than segment.crop.max_depth_m");
  return f;
}

Frame ReadFrame(const std::filesystem::path& pcd, const CropOptions& options) {
  PcdReadOptions read;
  read.require_organized = true;
  return FrameFromCloud(ReadPcd(pcd, read), pcd, options);
}

namespace {
std::atomic<bool> baseline_simd{false};
}  // namespace

void SetCropSimd(CropSimd simd) { baseline_simd.store(simd == CropSimd::kBaseline, std::memory_order_relaxed); }

bool CropUsesAvx2() {
  static const bool has_avx2 = __builtin_cpu_supports("avx2");
  return has_avx2 && !baseline_simd.load(std::memory_order_relaxed);
}

namespace {

// Focal length from the cloud itself: a pinhole ToF frame puts pixel (u, v) on the ray through
// (x/z, y/z), so u + 0.5 - cx = f x/z; f is the median over pixels well off the centre column.
double EstimateFocal(const Frame& fr) {
  // A reused buffer, filled without branches (the valid and off-centre tests mispredicted).
  thread_local std::vector<double> fs;
  fs.resize(static_cast<size_t>((fr.width + 1) / 2) * ((fr.height + 1) / 2) + 1);
  double* __restrict out = fs.data();
  const float* __restrict X = fr.x.data();
  const float* __restrict Z = fr.z.data();
  const uint8_t* __restrict valid = fr.valid.data();
  size_t count = 0;
  const double cx = fr.width / 2.0, off = fr.width / 8.0;
  for (int v = 0; v < fr.height; v += 2)
    for (int u = 0; u < fr.width; u += 2) {
      const size_t i = static_cast<size_t>(v) * fr.width + u;
      const double du = u + 0.5 - cx, t = X[i] / Z[i];  // NaN where invalid
      out[count] = du / t;
      count += (valid[i] != 0) & (std::abs(du) > off) & (std::abs(t) > 1e-6);
    }
  if (count == 0) return 0.0;
  std::nth_element(out, out + count / 2, out + count);
  return out[count / 2];
}

struct Moments {
  float sx = 0, sy = 0, sz = 0, sxx = 0, sxy = 0, sxz = 0, syy = 0, syz = 0, szz = 0;
  void Add(float dx, float dy, float dz) {
    sx += dx; sy += dy; sz += dz;
    sxx += dx * dx; sxy += dx * dy; sxz += dx * dz; syy += dy * dy; syz += dy * dz; szz += dz * dz;
  }
};

// The characteristic polynomial q(l) = l^3 - p2 l^2 + p1 l - p0 of the covariance of n
// neighbours' offsets (the point itself is the origin), and its trace; false when the trace is
// not positive (delta is then 0).
struct CharPoly {
  double p2, p1, p0;
  float trace;
};
bool Polynomial(const Moments& m, int n, CharPoly* out) {
  const float k = static_cast<float>(n + 1);
  const float mx = m.sx / k, my = m.sy / k, mz = m.sz / k;
  Eigen::Matrix3f c;
  c(0, 0) = m.sxx / k - mx * mx;
  c(0, 1) = c(1, 0) = m.sxy / k - mx * my;
  c(0, 2) = c(2, 0) = m.sxz / k - mx * mz;
  c(1, 1) = m.syy / k - my * my;
  c(1, 2) = c(2, 1) = m.syz / k - my * mz;
  c(2, 2) = m.szz / k - mz * mz;
  out->trace = c.trace();
  if (!(out->trace > 0)) return false;
  const double a = c(0, 0), b = c(1, 1), e = c(2, 2), d = c(0, 1), g = c(0, 2), h = c(1, 2);
  out->p2 = a + b + e;
  out->p1 = a * b + a * e + b * e - d * d - g * g - h * h;
  out->p0 = a * b * e + 2 * d * g * h - a * h * h - b * g * g - e * d * d;
  return true;
}

// The smallest eigenvalue is the smallest root of q(l) = det(l I - C). On [0, l_min] q is
// increasing and concave (q'' = 6 l - 2 trace < 0 there), so Newton's method from 0 climbs to
// l_min without overshooting. Ours instead of Eigen's closed form (computeDirect: acos, cos, sin
// per point), which was the largest cost of the feature step; in double, it agrees with Eigen's
// float result to ~1e-7 (tests compare against PCL's).
constexpr int kNewtonIterations = 60;
double SmallestRoot(const CharPoly& c) {
  double l = 0;
  for (int it = 0; it < kNewtonIterations; ++it) {
    const double q = ((l - c.p2) * l + c.p1) * l - c.p0, dq = (3 * l - 2 * c.p2) * l + c.p1;
    if (!(dq > 0)) break;
    const double step = -q / dq;
    if (!(step > 1e-10 * c.p2)) break;
    l += step;
  }
  return l;
}

float DeltaOf(double l, float trace) { return static_cast<float>(std::max(0.0, l) / trace); }

// delta from the moments of the offsets of n neighbours.
float Curvature(const Moments& m, int n) {
  CharPoly c;
  if (!Polynomial(m, n, &c)) return 0.0f;
  return DeltaOf(SmallestRoot(c), c.trace);
}

// SmallestRoot of eight polynomials at once (AVX2, two vectors of four in flight to hide the
// division's latency): each lane does the same double operations as SmallestRoot and stops
// where it would, so the roots are the same bits. The per-point Newton loop in double was the
// largest cost of delta (perf).
__attribute__((target("avx2"))) void SmallestRootsAvx2(const double* p2, const double* p1, const double* p0, size_t count, double* roots) {
  const __m256d three = _mm256_set1_pd(3.0), two = _mm256_set1_pd(2.0), tiny = _mm256_set1_pd(1e-10), zero = _mm256_setzero_pd();
  const __m256d sign = _mm256_set1_pd(-0.0);
  size_t e = 0;
  for (; e + 8 <= count; e += 8) {
    __m256d c2[2], c1[2], c0[2], l[2], active[2];
    for (int h = 0; h < 2; ++h) {
      c2[h] = _mm256_loadu_pd(p2 + e + 4 * h);
      c1[h] = _mm256_loadu_pd(p1 + e + 4 * h);
      c0[h] = _mm256_loadu_pd(p0 + e + 4 * h);
      l[h] = zero;
      active[h] = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
    }
    for (int it = 0; it < kNewtonIterations; ++it) {
      for (int h = 0; h < 2; ++h) {
        const __m256d q = _mm256_sub_pd(_mm256_mul_pd(_mm256_add_pd(_mm256_mul_pd(_mm256_sub_pd(l[h], c2[h]), l[h]), c1[h]), l[h]), c0[h]);
        const __m256d dq = _mm256_add_pd(_mm256_mul_pd(_mm256_sub_pd(_mm256_mul_pd(three, l[h]), _mm256_mul_pd(two, c2[h])), l[h]), c1[h]);
        const __m256d step = _mm256_div_pd(_mm256_xor_pd(q, sign), dq);
        const __m256d go = _mm256_and_pd(active[h], _mm256_and_pd(_mm256_cmp_pd(dq, zero, _CMP_GT_OQ),
                                                                   _mm256_cmp_pd(step, _mm256_mul_pd(tiny, c2[h]), _CMP_GT_OQ)));
        l[h] = _mm256_blendv_pd(l[h], _mm256_add_pd(l[h], step), go);
        active[h] = go;
      }
      if (_mm256_testz_pd(active[0], active[0]) && _mm256_testz_pd(active[1], active[1])) break;
    }
    _mm256_storeu_pd(roots + e, l[0]);
    _mm256_storeu_pd(roots + e + 4, l[1]);
  }
  for (; e < count; ++e) roots[e] = SmallestRoot(CharPoly{p2[e], p1[e], p0[e], 0.0f});
}

void FinishFeatures(const Frame& fr, const CropOptions& o, const std::vector<Moments>& moments,
                    std::vector<std::pair<int32_t, int32_t>>& pairs, Features* f) {
  const size_t n = fr.size();
  f->nc.assign(n, 0);
  f->curvature.assign(n, std::numeric_limits<float>::quiet_NaN());
  f->start.assign(n + 1, 0);
  for (const auto& p : pairs) {
    ++f->start[static_cast<size_t>(p.first) + 1];
    ++f->start[static_cast<size_t>(p.second) + 1];
  }
  for (size_t i = 0; i < n; ++i) f->start[i + 1] += f->start[i];
  f->adj.resize(static_cast<size_t>(f->start[n]));
  std::vector<int32_t> fill(f->start.begin(), f->start.end() - 1);
  for (const auto& p : pairs) {
    f->adj[static_cast<size_t>(fill[static_cast<size_t>(p.first)]++)] = p.second;
    f->adj[static_cast<size_t>(fill[static_cast<size_t>(p.second)]++)] = p.first;
  }
  for (size_t i = 0; i < n; ++i) {
    const int count = f->start[i + 1] - f->start[i];
    f->nc[i] = static_cast<uint16_t>(std::min(count, 65535));
    if (fr.valid[i] && count >= o.curvature_min_neighbours) f->curvature[i] = Curvature(moments[i], count);
  }
}

const auto& kLanes = kLanes4.lanes;
const auto& kLaneCount = kLanes4.count;

// delta of point i from its complete, sorted neighbour list (NaN when invalid or with too few
// neighbours); the offsets are summed in list order, as FinishFeatures' per-pair accumulation.
float PointCurvature(const Frame& fr, const CropOptions& o, const Features& f, size_t i) {
  const int cnt = f.start[i + 1] - f.start[i];
  if (!fr.valid[i] || cnt < o.curvature_min_neighbours) return std::numeric_limits<float>::quiet_NaN();
  Moments m;
  const float px = fr.x[i], py = fr.y[i], pz = fr.z[i];
  for (int32_t e = f.start[i]; e < f.start[i + 1]; ++e) {
    const size_t j = static_cast<size_t>(f.adj[static_cast<size_t>(e)]);
    m.Add(fr.x[j] - px, fr.y[j] - py, fr.z[j] - pz);
  }
  return Curvature(m, cnt);
}

// The window search's input (ComputeNeighbours), one frame.
struct SearchInput {
  const float* X;
  const float* Y;
  const float* Z;
  const uint8_t* valid;
  int w, h;
  size_t n;
  float r, r2, bound_f;       // radius, its square, the square window's bound (ComputeNeighbours)
  int max_window;
  float focal_r2;             // (f r)^2, the disk
};

// One group of a window row's candidates, G::kWidth at a time: the distance test and the kept
// indices packed at `out` by a lane table; returns how many were kept. The SSE2 group (the x86-64
// baseline) and the AVX2 one (chosen at run time) do the same float operations, so they keep the
// same neighbours; SearchSymmetric below is their one outer loop.
struct Sse2Group {
  static constexpr int kWidth = 4;
  struct Point {
    __m128 x, y, z, r2;
  };
  static Point Broadcast(float px, float py, float pz, float r2) {
    return {_mm_set1_ps(px), _mm_set1_ps(py), _mm_set1_ps(pz), _mm_set1_ps(r2)};
  }
  static size_t Test(const Point& p, const float* X, const float* Y, const float* Z, size_t j, int lanes, int32_t* out) {
    const __m128 dx = _mm_sub_ps(_mm_loadu_ps(X + j), p.x), dy = _mm_sub_ps(_mm_loadu_ps(Y + j), p.y),
                 dz = _mm_sub_ps(_mm_loadu_ps(Z + j), p.z);
    const __m128 d2 = _mm_add_ps(_mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy)), _mm_mul_ps(dz, dz));
    const int mask = _mm_movemask_ps(_mm_cmple_ps(d2, p.r2)) & ((1 << lanes) - 1);  // NaN (invalid) fails
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out),
                     _mm_add_epi32(_mm_set1_epi32(static_cast<int32_t>(j)), _mm_load_si128(reinterpret_cast<const __m128i*>(kLanes[mask]))));
    return kLaneCount[mask];
  }
  // The same with the lanes to keep given as a bit mask.
  static size_t TestMask(const Point& p, const float* X, const float* Y, const float* Z, size_t j, int keep, int32_t* out) {
    const __m128 dx = _mm_sub_ps(_mm_loadu_ps(X + j), p.x), dy = _mm_sub_ps(_mm_loadu_ps(Y + j), p.y),
                 dz = _mm_sub_ps(_mm_loadu_ps(Z + j), p.z);
    const __m128 d2 = _mm_add_ps(_mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy)), _mm_mul_ps(dz, dz));
    const int mask = _mm_movemask_ps(_mm_cmple_ps(d2, p.r2)) & keep;
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out),
                     _mm_add_epi32(_mm_set1_epi32(static_cast<int32_t>(j)), _mm_load_si128(reinterpret_cast<const __m128i*>(kLanes[mask]))));
    return kLaneCount[mask];
  }
};

// Eight candidates at a time: a row of the usual 7-pixel window in one step. Measured (bench-tof,
// thread CPU time, same run): the neighbour step broccoli 1.46 -> 1.23 ms per frame, green bean
// 1.55 -> 1.32 ms. Not always_inline: GCC refuses an AVX2 always_inline callee inside the generic
// template; SearchSymmetricAvx2 is `flatten`, which inlines it there (no call is left).
struct Avx2Group {
  static constexpr int kWidth = 8;
  struct Point {
    __m256 x, y, z, r2;
  };
  __attribute__((target("avx2"))) static Point Broadcast(float px, float py, float pz, float r2) {
    return {_mm256_set1_ps(px), _mm256_set1_ps(py), _mm256_set1_ps(pz), _mm256_set1_ps(r2)};
  }
  __attribute__((target("avx2"))) static size_t Test(const Point& p, const float* X, const float* Y, const float* Z, size_t j, int lanes,
                                                     int32_t* out) {
    const __m256 dx = _mm256_sub_ps(_mm256_loadu_ps(X + j), p.x), dy = _mm256_sub_ps(_mm256_loadu_ps(Y + j), p.y),
                 dz = _mm256_sub_ps(_mm256_loadu_ps(Z + j), p.z);
    const __m256 d2 = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)), _mm256_mul_ps(dz, dz));
    const int mask = _mm256_movemask_ps(_mm256_cmp_ps(d2, p.r2, _CMP_LE_OQ)) & ((1 << lanes) - 1);  // NaN (invalid) fails
    const __m256i packed = _mm256_load_si256(reinterpret_cast<const __m256i*>(kLanes8.lanes[mask]));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out), _mm256_add_epi32(_mm256_set1_epi32(static_cast<int32_t>(j)), packed));
    return static_cast<size_t>(__builtin_popcount(static_cast<unsigned>(mask)));
  }
  __attribute__((target("avx2"))) static size_t TestMask(const Point& p, const float* X, const float* Y, const float* Z, size_t j, int keep,
                                                         int32_t* out) {
    const __m256 dx = _mm256_sub_ps(_mm256_loadu_ps(X + j), p.x), dy = _mm256_sub_ps(_mm256_loadu_ps(Y + j), p.y),
                 dz = _mm256_sub_ps(_mm256_loadu_ps(Z + j), p.z);
    const __m256 d2 = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)), _mm256_mul_ps(dz, dz));
    const int mask = _mm256_movemask_ps(_mm256_cmp_ps(d2, p.r2, _CMP_LE_OQ)) & keep;
    const __m256i packed = _mm256_load_si256(reinterpret_cast<const __m256i*>(kLanes8.lanes[mask]));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out), _mm256_add_epi32(_mm256_set1_epi32(static_cast<int32_t>(j)), packed));
    return static_cast<size_t>(__builtin_popcount(static_cast<unsigned>(mask)));
  }
};

// Out of line, so that flattening the AVX2 search does not pull the vector's growth into it.
__attribute__((noinline)) void GrowList(std::vector<int32_t>* list, size_t needed) { list->resize(2 * needed); }

// For a squared disk radius class c (0..15) and a row offset d (0..3), the lanes (bit 3 = the
// point's column) of the columns du with du^2 + d^2 <= c.
struct ChordTable {
  int mask[16][4];
  ChordTable() {
    for (int c = 0; c < 16; ++c)
      for (int d = 0; d < 4; ++d) {
        mask[c][d] = 0;
        for (int du = -3; du <= 3; ++du)
          if (du * du + d * d <= c) mask[c][d] |= 1 << (3 + du);
      }
  }
};
const ChordTable kChords;

// The window's candidates [a, b] of one row, G::kWidth at a time, appended at out + k.
template <class G>
__attribute__((always_inline)) inline size_t ScanRow(const typename G::Point& p, const float* __restrict X, const float* __restrict Y,
                                                     const float* __restrict Z, size_t row, int a, int b, size_t n, float px, float py,
                                                     float pz, float r2, int32_t* __restrict out, size_t k) {
  int uu = a;
  for (; uu <= b && row + uu + G::kWidth <= n; uu += G::kWidth) k += G::Test(p, X, Y, Z, row + uu, std::min(G::kWidth, b - uu + 1), out + k);
  for (; uu <= b; ++uu) {
    const size_t j = row + uu;
    const float dx = X[j] - px, dy = Y[j] - py, dz = Z[j] - pz;
    out[k] = static_cast<int32_t>(j);
    k += dx * dx + dy * dy + dz * dz <= r2;  // NaN (invalid) fails too
  }
  return k;
}

// The CSR graph in one pass: every point tests its whole window, earlier rows included, and
// writes its sorted list straight into `adj` (each pair is tested from both ends). It replaces
// a forward search (each pair found once, from its earlier point) followed by a count scatter
// and a transpose into CSR, which cost more than the repeated distance tests. The same graph:
// an uncapped window holds every neighbour of its point (the bound in ComputeNeighbours), the
// test is the same float expression from either end (a - b = -(b - a) exactly), and capped
// windows are handled below. Lists in pixel order, as before.
template <class G>
__attribute__((always_inline)) inline size_t SearchSymmetric(const SearchInput& q, std::vector<int32_t>* adj, int32_t* __restrict start,
                                                             uint16_t* __restrict nc) {
  const float* __restrict X = q.X;
  const float* __restrict Y = q.Y;
  const float* __restrict Z = q.Z;
  const uint8_t* __restrict valid = q.valid;
  const int w = q.w, h = q.h, max_window = q.max_window;
  const size_t n = q.n;
  const float r = q.r, r2 = q.r2, bound_f = q.bound_f, focal_r2 = q.focal_r2;
  const size_t max_candidates = static_cast<size_t>(2 * max_window + 1) * (2 * max_window + 2);
  size_t k = 0;
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const size_t i = static_cast<size_t>(v) * w + u;
      start[i] = static_cast<int32_t>(k);
      nc[i] = 0;
      if (!valid[i]) continue;
      if (adj->size() < k + max_candidates + 8) GrowList(adj, k + max_candidates + 8);
      int32_t* __restrict out = adj->data();
      const float px = X[i], py = Y[i], pz = Z[i];
      const float zr = pz - r;
      const size_t first = k;
      // A window capped by max_window (a point closer than bound / max_window + r) may miss
      // neighbours: it is the full square of max_window, both ways, and the graph is then the
      // one the forward search defined (a pair from its earlier point's window): a pair of an
      // uncapped and a capped point lies within the uncapped one's window, so within
      // max_window, and is found from both ends; two capped points find each other exactly
      // when they are within max_window of each other.
      const bool capped = !(zr > 1e-3f && static_cast<int>(bound_f / zr) + 1 <= max_window);
      // The square window (the forward search's) ...
      const int win = capped ? max_window : static_cast<int>(bound_f / zr) + 1;
      // ... narrowed to a disk: a neighbour at offset d (|d| <= r) lands at the pixel offset
      // (du, dv) = f / z_q (dx - t dz, dy - s dz), t = x/z, s = y/z of this point, whose norm is
      // at most f r sqrt(1 + t^2 + s^2) / (z - r) (the largest singular value of
      // [1 0 -t; 0 1 -s]), so du^2 + dv^2 <= R^2. With a 1 % margin on R (rounding, focal); the rows
      // and columns stay within the square, which bounds each axis on its own.
      const float t = px / pz, s = py / pz;
      const float disk2 = capped ? 1e9f : focal_r2 * (1.0f + t * t + s * s) / (zr * zr) * 1.02f + 1e-3f;
      const typename G::Point p = G::Broadcast(px, py, pz, r2);
      if (disk2 < 16.0f && w >= 8) {
        // R < 4, the usual case: rows -R..R (2 or 3), each one 8-pixel group (u - 3 .. u + 4,
        // moved inside the frame) with the lanes of the disk's chord kept, from a table (on the
        // integer lattice du^2 + dv^2 <= disk2 is du^2 + dv^2 <= floor(disk2), exactly); rows
        // beyond the frame keep none. A fixed amount of work per point, without the row and
        // column loops, whose varying trip counts mispredicted (perf). Lanes in pixel order.
        const int cls = static_cast<int>(disk2);
        const int base = std::min(std::max(u - 3, 0), w - 8);
        const int shift = u - base - 3;  // -3..4: where u's lane is, against lane 3
        const int self = 1 << (u - base);
        const int rows = cls >= 9 ? 3 : 2;
        for (int d = -rows; d <= rows; ++d) {
          const int chord = kChords.mask[cls][d < 0 ? -d : d];
          int keep = shift >= 0 ? (chord << shift) & 0xff : chord >> -shift;
          keep &= d == 0 ? ~self : -1;
          const int vv = v + d;
          keep = vv >= 0 && vv < h ? keep : 0;
          const size_t j = static_cast<size_t>(std::min(std::max(vv, 0), h - 1)) * w + base;
          for (int g = 0; g < 8; g += G::kWidth) k += G::TestMask(p, X, Y, Z, j + g, (keep >> g) & ((1 << G::kWidth) - 1), out + k);
        }
        nc[i] = static_cast<uint16_t>(k - first);
        continue;
      }
      int half[32];
      int rows = win;
      while (rows > 0 && static_cast<float>(rows * rows) > disk2) --rows;
      for (int d = 0, a = win; d <= rows; ++d) {
        const float left = disk2 - static_cast<float>(d * d);
        while (a > 0 && static_cast<float>(a * a) > left) --a;
        half[d] = a;
      }
      for (int dv = -std::min(rows, v); dv <= rows && v + dv < h; ++dv) {
        const size_t row = static_cast<size_t>(v + dv) * w;
        const int hw = half[dv < 0 ? -dv : dv];
        const int u0 = std::max(0, u - hw), u1 = std::min(w - 1, u + hw);
        if (dv == 0) {
          k = ScanRow<G>(p, X, Y, Z, row, u0, u - 1, n, px, py, pz, r2, out, k);
          k = ScanRow<G>(p, X, Y, Z, row, u + 1, u1, n, px, py, pz, r2, out, k);
        } else {
          k = ScanRow<G>(p, X, Y, Z, row, u0, u1, n, px, py, pz, r2, out, k);
        }
      }
      nc[i] = static_cast<uint16_t>(std::min<size_t>(k - first, 65535));
    }
  }
  start[n] = static_cast<int32_t>(k);
  return k;
}

size_t SearchSymmetricSse2(const SearchInput& q, std::vector<int32_t>* adj, int32_t* start, uint16_t* nc) {
  return SearchSymmetric<Sse2Group>(q, adj, start, nc);
}
__attribute__((target("avx2"), flatten)) size_t SearchSymmetricAvx2(const SearchInput& q, std::vector<int32_t>* adj, int32_t* start,
                                                                     uint16_t* nc) {
  return SearchSymmetric<Avx2Group>(q, adj, start, nc);
}

}  // namespace

void ComputeNeighbours(const Frame& fr, const CropOptions& o, Features* f, bool with_curvature) {
  const int w = fr.width, h = fr.height;
  const size_t n = fr.size();
  f->focal_px = EstimateFocal(fr);
  const float r = static_cast<float>(o.neighbour_radius_m), r2 = r * r;
  // Pixel offset bound of a neighbour q of p: |u_q - u_p| <= f r sqrt(1 + t^2) / min(z_p, z_q),
  // t the largest |x/z| in the image, and z_q >= z_p - r.
  const double half_fov = std::max(w, h) / 2.0 / std::max(f->focal_px, 1.0);
  const double bound = std::max(f->focal_px, 1.0) * r * std::sqrt(1 + half_fov * half_fov);
  const float bound_f = static_cast<float>(bound);
  const float* __restrict X = fr.x.data();
  const float* __restrict Y = fr.y.data();
  const float* __restrict Z = fr.z.data();
  const uint8_t* __restrict valid = fr.valid.data();
  // One pass over the pixels builds the CSR graph (SearchSymmetric), straight into f->adj,
  // which keeps its slack (Features: the lists end at start[n]): shrinking it would zero-fill
  // the slack again on the next frame, and a copy out of a scratch cost as much.
  f->start.resize(n + 1);
  f->nc.resize(n);
  const double focal_r = std::max(f->focal_px, 1.0) * r;
  const SearchInput q{X, Y, Z, valid, w, h, n, r, r2, bound_f, o.max_window_px, static_cast<float>(focal_r * focal_r)};
  if (CropUsesAvx2()) SearchSymmetricAvx2(q, &f->adj, f->start.data(), f->nc.data());
  else SearchSymmetricSse2(q, &f->adj, f->start.data(), f->nc.data());
  f->curvature.assign(n, std::numeric_limits<float>::quiet_NaN());
  if (with_curvature)
    for (size_t i = 0; i < n; ++i) f->curvature[i] = PointCurvature(fr, o, *f, i);
}

void ComputeCurvature(const Frame& fr, const CropOptions& o, const std::vector<uint8_t>& wanted, Features* f) {
  if (!CropUsesAvx2()) {
    for (size_t i = 0; i < fr.size(); ++i)
      if (wanted[i]) f->curvature[i] = PointCurvature(fr, o, *f, i);
    return;
  }
  // The polynomials of the wanted points (moments in list order, as PointCurvature), then
  // their roots eight at a time (SmallestRootsAvx2): the same values. In chunks that stay in
  // L1: whole-frame arrays of them pushed the neighbour graph out of L2, and the crop steps'
  // growing, which reads it next, slowed down by more than the roots gained (bench-tof).
  constexpr size_t kChunk = 128;
  alignas(32) double p2[kChunk] = {}, p1[kChunk] = {}, p0[kChunk] = {}, roots[kChunk];
  float traces[kChunk];
  int32_t points[kChunk];
  size_t count = 0;
  const size_t n = fr.size();
  const float* __restrict X = fr.x.data();
  const float* __restrict Y = fr.y.data();
  const float* __restrict Z = fr.z.data();
  const int32_t* __restrict start = f->start.data();
  const int32_t* __restrict adj = f->adj.data();
  float* __restrict curvature = f->curvature.data();
  auto flush = [&] {
    SmallestRootsAvx2(p2, p1, p0, count, roots);
    for (size_t e = 0; e < count; ++e) curvature[static_cast<size_t>(points[e])] = DeltaOf(roots[e], traces[e]);
    count = 0;
  };
  // The wanted pixels first, in order and without branches (the test mispredicted).
  thread_local std::vector<int32_t> wanted_list;
  wanted_list.resize(n);
  size_t wanted_count = 0;
  {
    int32_t* __restrict list = wanted_list.data();
    const uint8_t* __restrict want = wanted.data();
    for (size_t i = 0; i < n; ++i) {
      list[wanted_count] = static_cast<int32_t>(i);
      wanted_count += want[i] != 0;
    }
  }
  for (size_t w = 0; w < wanted_count; ++w) {
    const size_t i = static_cast<size_t>(wanted_list[w]);
    const int cnt = start[i + 1] - start[i];
    if (!fr.valid[i] || cnt < o.curvature_min_neighbours) {
      curvature[i] = std::numeric_limits<float>::quiet_NaN();
      continue;
    }
    Moments m;
    const float px = X[i], py = Y[i], pz = Z[i];
    for (int32_t e = start[i]; e < start[i + 1]; ++e) {
      const size_t j = static_cast<size_t>(adj[e]);
      m.Add(X[j] - px, Y[j] - py, Z[j] - pz);
    }
    CharPoly c;
    if (!Polynomial(m, cnt, &c)) {
      curvature[i] = 0.0f;
      continue;
    }
    points[count] = static_cast<int32_t>(i);
    p2[count] = c.p2, p1[count] = c.p1, p0[count] = c.p0, traces[count] = c.trace;
    if (++count == kChunk) flush();
  }
  flush();
}

void ComputeNeighboursPcl(const Frame& fr, const CropOptions& o, Features* f) {
  const size_t n = fr.size();
  f->focal_px = EstimateFocal(fr);
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  std::vector<int32_t> pixel;
  for (size_t i = 0; i < n; ++i) {
    if (!fr.valid[i]) continue;
    cloud->push_back(pcl::PointXYZ(fr.x[i], fr.y[i], fr.z[i]));
    pixel.push_back(static_cast<int32_t>(i));
  }
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  std::vector<Moments> moments(n);
  std::vector<std::pair<int32_t, int32_t>> pairs;
  std::vector<int> idx;
  std::vector<float> d2;
  const float r = static_cast<float>(o.neighbour_radius_m);
  for (size_t k = 0; k < cloud->size(); ++k) {
    tree.radiusSearch(static_cast<int>(k), r, idx, d2);
    const size_t i = static_cast<size_t>(pixel[k]);
    for (int q : idx) {
      const size_t j = static_cast<size_t>(pixel[static_cast<size_t>(q)]);
      if (j == i) continue;
      const float dx = fr.x[j] - fr.x[i], dy = fr.y[j] - fr.y[i], dz = fr.z[j] - fr.z[i];
      if (!(dx * dx + dy * dy + dz * dz <= r * r)) continue;  // the same rule as ours, exactly
      moments[i].Add(dx, dy, dz);
      if (i < j) pairs.emplace_back(static_cast<int32_t>(i), static_cast<int32_t>(j));
    }
  }
  FinishFeatures(fr, o, moments, pairs, f);
}

void RemoveSparseRegions(const CropOptions& o, const Features& f, Frame* fr) {
  // A point with at least min_points - 1 neighbours is in a large enough region by itself, so
  // only the regions of points with fewer need a search.
  const int min_points = o.min_region_points;
  uint8_t* valid = fr->valid.data();
  const uint16_t* nc = f.nc.data();
  RemoveSmallRegions(
      f, fr->size(), min_points, [valid](size_t i) { return valid[i] != 0; },
      [nc, min_points](size_t i) { return nc[i] + 1 >= min_points; }, [valid](size_t i) { valid[i] = 0; });
}

void ComputeGradients(const Frame& fr, Features* f) {
  const int w = fr.width, h = fr.height;
  const size_t n = fr.size();
  // Invalid pixels take the mean of their valid 3x3 neighbours (else 0), so that a single
  // saturated pixel inside a leaf does not read as a depth or amplitude edge.
  thread_local cv::Mat depth, amp, gx, gy;
  depth.create(h, w, CV_32F);
  amp.create(h, w, CV_32F);
  float* __restrict dp = depth.ptr<float>(0);
  float* __restrict ap = amp.ptr<float>(0);
  const float* __restrict Z = fr.z.data();
  const float* __restrict A = fr.amplitude.data();
  const uint8_t* __restrict valid = fr.valid.data();
  // On a frame padded by one zero pixel (out of the frame counts as invalid), every pixel's
  // 3x3 sums in the same order as the clamped window's (vv, then uu), adding +0 where that
  // skipped a pixel: the same floats, without the per-pixel window bounds and branches, which
  // were most of this step (perf). Then selected: valid pixels keep their own value.
  const int pw = w + 2;
  thread_local std::vector<float> pad_d, pad_a, pad_k;
  pad_d.assign(static_cast<size_t>(pw) * (h + 2), 0.0f);
  pad_a.assign(pad_d.size(), 0.0f);
  pad_k.assign(pad_d.size(), 0.0f);
  for (int v = 0; v < h; ++v) {
    float* __restrict d = pad_d.data() + static_cast<size_t>(v + 1) * pw + 1;
    float* __restrict a = pad_a.data() + static_cast<size_t>(v + 1) * pw + 1;
    float* __restrict k = pad_k.data() + static_cast<size_t>(v + 1) * pw + 1;
    const size_t row = static_cast<size_t>(v) * w;
    for (int u = 0; u < w; ++u) {
      const bool ok = valid[row + u] != 0;
      d[u] = ok ? Z[row + u] * 1000.0f : 0.0f;
      a[u] = ok ? A[row + u] : 0.0f;
      k[u] = ok ? 1.0f : 0.0f;
    }
  }
  for (int v = 0; v < h; ++v) {
    const size_t row = static_cast<size_t>(v) * w;
    const float* __restrict d0 = pad_d.data() + static_cast<size_t>(v) * pw;
    const float* __restrict a0 = pad_a.data() + static_cast<size_t>(v) * pw;
    const float* __restrict k0 = pad_k.data() + static_cast<size_t>(v) * pw;
    const float *__restrict d1 = d0 + pw, *__restrict d2 = d1 + pw;
    const float *__restrict a1 = a0 + pw, *__restrict a2 = a1 + pw;
    const float *__restrict k1 = k0 + pw, *__restrict k2 = k1 + pw;
    int u = 0;
    // Four pixels at a time with SSE2 (GCC's -O2 left the loop scalar): the same sums.
    for (; u + 4 <= w; u += 4) {
      __m128 sd = _mm_setzero_ps(), sa = _mm_setzero_ps(), k = _mm_setzero_ps();
      const float* rows_d[3] = {d0, d1, d2};
      const float* rows_a[3] = {a0, a1, a2};
      const float* rows_k[3] = {k0, k1, k2};
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
          sd = _mm_add_ps(sd, _mm_loadu_ps(rows_d[r] + u + c));
          sa = _mm_add_ps(sa, _mm_loadu_ps(rows_a[r] + u + c));
          k = _mm_add_ps(k, _mm_loadu_ps(rows_k[r] + u + c));
        }
      const __m128 some = _mm_cmpgt_ps(k, _mm_setzero_ps());
      const __m128 fill_d = _mm_and_ps(some, _mm_div_ps(sd, k)), fill_a = _mm_and_ps(some, _mm_div_ps(sa, k));
      // valid: the pixel's own k is 1.
      const __m128 ok = _mm_cmpgt_ps(_mm_loadu_ps(k1 + u + 1), _mm_setzero_ps());
      _mm_storeu_ps(dp + row + u, _mm_or_ps(_mm_and_ps(ok, _mm_loadu_ps(d1 + u + 1)), _mm_andnot_ps(ok, fill_d)));
      _mm_storeu_ps(ap + row + u, _mm_or_ps(_mm_and_ps(ok, _mm_loadu_ps(a1 + u + 1)), _mm_andnot_ps(ok, fill_a)));
    }
    for (; u < w; ++u) {
      float sd = 0.0f, sa = 0.0f, k = 0.0f;
      sd += d0[u], sd += d0[u + 1], sd += d0[u + 2], sd += d1[u], sd += d1[u + 1], sd += d1[u + 2], sd += d2[u], sd += d2[u + 1], sd += d2[u + 2];
      sa += a0[u], sa += a0[u + 1], sa += a0[u + 2], sa += a1[u], sa += a1[u + 1], sa += a1[u + 2], sa += a2[u], sa += a2[u + 1], sa += a2[u + 2];
      k += k0[u], k += k0[u + 1], k += k0[u + 2], k += k1[u], k += k1[u + 1], k += k1[u + 2], k += k2[u], k += k2[u + 1], k += k2[u + 2];
      const bool ok = valid[row + u] != 0;
      // k counts to at most 9, exactly, as the integer count did.
      const float fill_d = k > 0 ? sd / k : 0.0f, fill_a = k > 0 ? sa / k : 0.0f;
      dp[row + u] = ok ? d1[u + 1] : fill_d;
      ap[row + u] = ok ? a1[u + 1] : fill_a;
    }
  }
  auto magnitude = [&](const cv::Mat& image, std::vector<float>* out) {
    cv::Sobel(image, gx, CV_32F, 1, 0, 3, 1, 0, cv::BORDER_REPLICATE);
    cv::Sobel(image, gy, CV_32F, 0, 1, 3, 1, 0, cv::BORDER_REPLICATE);
    out->resize(n);
    cv::Mat mag(h, w, CV_32F, out->data());
    cv::magnitude(gx, gy, mag);
  };
  magnitude(depth, &f->gz);
  magnitude(amp, &f->gi);
}

void ComputeApi(const Frame& fr, Features* f) {
  const int w = fr.width, h = fr.height;
  const size_t n = fr.size();
  f->api.assign(n, 0.0f);
  // The 8-bit bin of each pixel first, in one row-major pass (the column passes then read a
  // 25 kB array); lround for a non-negative value, without the library call.
  thread_local std::vector<uint8_t> bin;
  bin.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const float a = fr.amplitude[i];
    const int b = static_cast<int>(a);
    bin[i] = static_cast<uint8_t>(std::min(255, b + (a - static_cast<float>(b) >= 0.5f)));
  }
  // All columns at once, row by row: per column the count of each bin, then per bin the count
  // below it (the same integers as a histogram per column; the column walks were strided and
  // their loops short). hist[b * w + u]: pixels of column u below amplitude bin b.
  thread_local std::vector<int32_t> hist_buf, count_buf;
  hist_buf.assign(static_cast<size_t>(257) * w, 0);
  count_buf.assign(static_cast<size_t>(w), 0);
  int32_t* __restrict hist = hist_buf.data();
  int32_t* __restrict count = count_buf.data();
  const uint8_t* __restrict valid = fr.valid.data();
  const uint8_t* __restrict bins = bin.data();
  for (int v = 0; v < h; ++v) {
    const size_t row = static_cast<size_t>(v) * w;
    for (int u = 0; u < w; ++u) {
      const int ok = valid[row + u] != 0;
      hist[static_cast<size_t>(bins[row + u] + 1) * w + u] += ok;
      count[u] += ok;
    }
  }
  for (size_t b = 1; b < 257; ++b) {
    int32_t* __restrict cur = hist + b * w;
    const int32_t* __restrict prev = hist + (b - 1) * w;
    for (int u = 0; u < w; ++u) cur[u] += prev[u];
  }
  float* __restrict api = f->api.data();
  for (int v = 0; v < h; ++v) {
    const size_t row = static_cast<size_t>(v) * w;
    for (int u = 0; u < w; ++u)
      if (valid[row + u]) api[row + u] = static_cast<float>(hist[static_cast<size_t>(bins[row + u]) * w + u]) / count[u];
  }
}

}  // namespace phenopod::crop
