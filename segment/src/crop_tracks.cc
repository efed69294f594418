// Temporal consistency across the overlapping frames of a row pass (ours, beyond the paper):
// crop components are linked through frames by projecting their points with the known cart
// motion, and each linked set (a track: one object seen in several frames) is judged on its
// best view. A weed cut by the image edge, or one just above the per-frame area bound, is
// judged by the view that shows it whole; a plant cut by the edge keeps its label because the
// next frames show it large at the predicted position.
#include <Eigen/LU>
#include <immintrin.h>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <opencv2/imgproc.hpp>

#include <spdlog/spdlog.h>

#include "phenopod/segment/crop_stage.h"
#include "crop_regions.h"
#include "crop_simd.h"

namespace phenopod::crop {
namespace {

struct Component {
  std::vector<int32_t> pixels;
  std::vector<float> x, y, z;           // camera-frame points of the pixels (SoA for LinkAvx2)
  double area_m2 = 0;
};

struct FrameComponents {
  cv::Mat labels;                   // CV_32S, 0 = none; components below min px are 0 here too
  std::vector<Component> comps;     // index = label - 1
};

int Find(std::vector<int>& parent, int a) {
  while (parent[static_cast<size_t>(a)] != a) a = parent[static_cast<size_t>(a)] = parent[static_cast<size_t>(parent[static_cast<size_t>(a)])];
  return a;
}


// A component's points moved into frame g of the span and projected (the links below): counts
// in hits[label of g] the points that land at g's measured depth; returns how many project
// inside g.
struct LinkInto {
  const float* x;            // the component's camera-frame points (SoA), count of them
  const float* y;
  const float* z;
  size_t count;
  float m[3][4];             // g_from_f, rows x, y, z
  double fx, fy, cx, cy;
  int width, height;         // frame g
  float tol;
  const uint8_t* valid;      // frame g
  const float* zg;
  const int32_t* labels;     // frame g's component labels
  int* hits;
};

// The scalar kernel, the reference: Eigen's 4x4 product in float, the pinhole in double.
int LinkScalar(const LinkInto& t) {
  Eigen::Matrix4f m = Eigen::Matrix4f::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = t.m[r][c];
  int inside = 0;
  for (size_t e = 0; e < t.count; ++e) {
    const Eigen::Vector4f q = m * Eigen::Vector4f(t.x[e], t.y[e], t.z[e], 1.0f);
    if (!(q.z() > 0)) continue;
    const double u = t.fx * q.x() / q.z() + t.cx, v = t.fy * q.y() / q.z() + t.cy;
    if (!(u >= 0 && v >= 0 && u < t.width && v < t.height)) continue;
    ++inside;
    const size_t j = static_cast<size_t>(static_cast<int>(v)) * t.width + static_cast<size_t>(static_cast<int>(u));
    if (!t.valid[j] || !(std::abs(t.zg[j] - q.z()) <= t.tol)) continue;
    ++t.hits[static_cast<size_t>(t.labels[j])];
  }
  return inside;
}

// The 3x4 product of eight points, in the order of Eigen's (((m0 x + m1 y) + m2 z) + m3, no
// FMA), so the AVX2 kernels project exactly as the scalar ones. Shared by LinkAvx2 and VoteAvx2.
struct Avx2Transform {
  __m256 m[3][4];
};

__attribute__((target("avx2"), always_inline)) inline Avx2Transform BroadcastTransform(const float (&rows)[3][4]) {
  Avx2Transform a;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) a.m[r][c] = _mm256_set1_ps(rows[r][c]);
  return a;
}

__attribute__((target("avx2"), always_inline)) inline void TransformEight(const Avx2Transform& a, const float* x, const float* y,
                                                                          const float* z, __m256 (&q)[3]) {
  const __m256 px = _mm256_loadu_ps(x), py = _mm256_loadu_ps(y), pz = _mm256_loadu_ps(z);
  for (int r = 0; r < 3; ++r)
    q[r] = _mm256_add_ps(_mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(a.m[r][0], px), _mm256_mul_ps(a.m[r][1], py)), _mm256_mul_ps(a.m[r][2], pz)),
                         a.m[r][3]);
}

// Eight points at a time (AVX2, chosen at run time): the product as VoteAvx2, the pinhole in
// double four lanes at a time (the same operations as LinkScalar); the lookups in frame g stay
// scalar for the points that fall inside. The scalar loop's double divisions were most of the
// across-frame time (perf). Measured with VoteAvx2 (bench-tof, thread CPU time, best of 3 runs
// each, same machine minutes apart): the across-frame steps per frame broccoli 0.75 -> 0.56 ms,
// green bean 1.92 -> 1.46 ms.
__attribute__((target("avx2"))) int LinkAvx2(const LinkInto& t) {
  const Avx2Transform m = BroadcastTransform(t.m);
  const __m256d fx = _mm256_set1_pd(t.fx), fy = _mm256_set1_pd(t.fy), cx = _mm256_set1_pd(t.cx), cy = _mm256_set1_pd(t.cy);
  const __m256d zero = _mm256_setzero_pd(), wg = _mm256_set1_pd(t.width), hg = _mm256_set1_pd(t.height);
  alignas(32) int32_t js[8];
  alignas(32) float qz[8];
  int inside = 0;
  size_t e = 0;
  for (; e + 8 <= t.count; e += 8) {
    __m256 q[3];
    TransformEight(m, t.x + e, t.y + e, t.z + e, q);
    int mask = 0;
    for (int h = 0; h < 2; ++h) {
      const __m256d qx = _mm256_cvtps_pd(h ? _mm256_extractf128_ps(q[0], 1) : _mm256_castps256_ps128(q[0]));
      const __m256d qy = _mm256_cvtps_pd(h ? _mm256_extractf128_ps(q[1], 1) : _mm256_castps256_ps128(q[1]));
      const __m256d qzd = _mm256_cvtps_pd(h ? _mm256_extractf128_ps(q[2], 1) : _mm256_castps256_ps128(q[2]));
      const __m256d u = _mm256_add_pd(_mm256_div_pd(_mm256_mul_pd(fx, qx), qzd), cx);
      const __m256d v = _mm256_add_pd(_mm256_div_pd(_mm256_mul_pd(fy, qy), qzd), cy);
      __m256d in = _mm256_cmp_pd(qzd, zero, _CMP_GT_OQ);
      in = _mm256_and_pd(in, _mm256_and_pd(_mm256_cmp_pd(u, zero, _CMP_GE_OQ), _mm256_cmp_pd(v, zero, _CMP_GE_OQ)));
      in = _mm256_and_pd(in, _mm256_and_pd(_mm256_cmp_pd(u, wg, _CMP_LT_OQ), _mm256_cmp_pd(v, hg, _CMP_LT_OQ)));
      mask |= _mm256_movemask_pd(in) << (4 * h);
      // Truncation of lanes outside the frame may give anything: they are not read.
      const __m128i j = _mm_add_epi32(_mm_mullo_epi32(_mm256_cvttpd_epi32(v), _mm_set1_epi32(t.width)), _mm256_cvttpd_epi32(u));
      _mm_store_si128(reinterpret_cast<__m128i*>(js + 4 * h), j);
    }
    if (!mask) continue;
    _mm256_store_ps(qz, q[2]);
    inside += __builtin_popcount(static_cast<unsigned>(mask));
    for (int b = 0; b < 8; ++b) {
      if (!((mask >> b) & 1)) continue;
      const size_t j = static_cast<size_t>(js[b]);
      if (!t.valid[j] || !(std::abs(t.zg[j] - qz[b]) <= t.tol)) continue;
      ++t.hits[static_cast<size_t>(t.labels[j])];
    }
  }
  LinkInto rest = t;
  rest.x += e, rest.y += e, rest.z += e, rest.count -= e;
  return inside + LinkScalar(rest);
}

// One frame's voters projected into another frame g of the span (the pixel vote below).
struct VoteInto {
  const float* x;            // the voters' camera-frame points (SoA), count of them
  const float* y;
  const float* z;
  size_t count;
  float m[3][4];             // g_from_f, rows x, y, z
  float fx, fy, cx, cy, tol, width, height;
  int stride;                // frame g's width, pixels
  const uint8_t* labels;     // frame g's labels, 0 where invalid
  const float* zg;           // frame g's depths
  uint8_t* views;            // per voter: views that see it (added to)
  uint8_t* crop_views;       // ... that call it crop
};

// The scalar kernel, the reference: Eigen's 4x4 product, then the pinhole.
void VoteScalar(const VoteInto& t) {
  Eigen::Matrix4f m = Eigen::Matrix4f::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = t.m[r][c];
  for (size_t e = 0; e < t.count; ++e) {
    const Eigen::Vector4f q = m * Eigen::Vector4f(t.x[e], t.y[e], t.z[e], 1.0f);
    if (!(q.z() > 0)) continue;
    const float u = t.fx * q.x() / q.z() + t.cx;
    const float v = t.fy * q.y() / q.z() + t.cy;
    if (!(u >= 0 && v >= 0 && u < t.width && v < t.height)) continue;
    const size_t j = static_cast<size_t>(static_cast<int>(v)) * t.stride + static_cast<size_t>(static_cast<int>(u));
    if (t.labels[j] == 0 || !(std::abs(t.zg[j] - q.z()) <= t.tol)) continue;
    ++t.views[e];
    t.crop_views[e] += t.labels[j] == 6;
  }
}

// For an 8-bit mask, its bits as eight bytes 0/1 (VoteAvx2's counters).
struct BitBytes {
  alignas(8) uint8_t bytes[256][8];
  BitBytes() {
    for (int m = 0; m < 256; ++m)
      for (int b = 0; b < 8; ++b) bytes[m][b] = static_cast<uint8_t>((m >> b) & 1);
  }
};
const BitBytes kBitBytes;

// Eight voters at a time (AVX2, chosen at run time): the same float operations in the same
// order as Eigen's product (((m0 x + m1 y) + m2 z) + m3, no FMA) and the pinhole above, so the
// same votes; the frame-g lookups are masked gathers. Measured faster than VoteScalar, with
// LinkAvx2 below (bench-tof, thread CPU time, same run; the two together).
__attribute__((target("avx2"))) void VoteAvx2(const VoteInto& t) {
  const Avx2Transform m = BroadcastTransform(t.m);
  const __m256 fx = _mm256_set1_ps(t.fx), fy = _mm256_set1_ps(t.fy), cx = _mm256_set1_ps(t.cx), cy = _mm256_set1_ps(t.cy);
  const __m256 zero = _mm256_setzero_ps(), wg = _mm256_set1_ps(t.width), hg = _mm256_set1_ps(t.height);
  const __m256 tol = _mm256_set1_ps(t.tol), abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  const __m256i stride = _mm256_set1_epi32(t.stride), byte = _mm256_set1_epi32(0xff), six = _mm256_set1_epi32(6);
  const int* lab32 = reinterpret_cast<const int*>(t.labels);  // 4-byte reads: the label array is padded
  size_t e = 0;
  for (; e + 8 <= t.count; e += 8) {
    __m256 q[3];
    TransformEight(m, t.x + e, t.y + e, t.z + e, q);
    const __m256 u = _mm256_add_ps(_mm256_div_ps(_mm256_mul_ps(fx, q[0]), q[2]), cx);
    const __m256 v = _mm256_add_ps(_mm256_div_ps(_mm256_mul_ps(fy, q[1]), q[2]), cy);
    __m256 in = _mm256_cmp_ps(q[2], zero, _CMP_GT_OQ);
    in = _mm256_and_ps(in, _mm256_and_ps(_mm256_cmp_ps(u, zero, _CMP_GE_OQ), _mm256_cmp_ps(v, zero, _CMP_GE_OQ)));
    in = _mm256_and_ps(in, _mm256_and_ps(_mm256_cmp_ps(u, wg, _CMP_LT_OQ), _mm256_cmp_ps(v, hg, _CMP_LT_OQ)));
    if (_mm256_testz_ps(in, in)) continue;
    const __m256i j = _mm256_add_epi32(_mm256_mullo_epi32(_mm256_cvttps_epi32(v), stride), _mm256_cvttps_epi32(u));
    const __m256i lab = _mm256_and_si256(_mm256_mask_i32gather_epi32(_mm256_setzero_si256(), lab32, j, _mm256_castps_si256(in), 1), byte);
    const __m256 zj = _mm256_mask_i32gather_ps(zero, t.zg, j, in, 4);
    __m256i hit = _mm256_and_si256(_mm256_castps_si256(in), _mm256_xor_si256(_mm256_cmpeq_epi32(lab, _mm256_setzero_si256()), _mm256_set1_epi32(-1)));
    hit = _mm256_and_si256(hit, _mm256_castps_si256(_mm256_cmp_ps(_mm256_and_ps(_mm256_sub_ps(zj, q[2]), abs_mask), tol, _CMP_LE_OQ)));
    const int hits = _mm256_movemask_ps(_mm256_castsi256_ps(hit));
    if (!hits) continue;
    const int crops = hits & _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(lab, six)));
    // The eight counters at once: each mask bit as a byte (table), added in one 8-byte step.
    const __m128i add_views = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(kBitBytes.bytes[hits]));
    const __m128i add_crop = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(kBitBytes.bytes[crops]));
    __m128i* views = reinterpret_cast<__m128i*>(t.views + e);
    __m128i* crop_views = reinterpret_cast<__m128i*>(t.crop_views + e);
    _mm_storel_epi64(views, _mm_add_epi8(_mm_loadl_epi64(views), add_views));
    _mm_storel_epi64(crop_views, _mm_add_epi8(_mm_loadl_epi64(crop_views), add_crop));
  }
  VoteInto rest = t;
  rest.x += e, rest.y += e, rest.z += e, rest.count -= e, rest.views += e, rest.crop_views += e;
  VoteScalar(rest);
}

// TopViewArea of count points (camera frame, SoA), four at a time with AVX2: the same float
// and double operations in the same order (Eigen's dot and norm of a 3-vector sum as
// a + (b + c)), so the same terms. The scalar calls were ~3.5 % of a green-bean frame (perf).
__attribute__((target("avx2"))) void TopViewAreasAvx2(const float* x, const float* y, const float* z, size_t count, const Eigen::Vector3f& up,
                                                      double focal_px, double* out) {
  const __m128 ux = _mm_set1_ps(up.x()), uy = _mm_set1_ps(up.y()), uz = _mm_set1_ps(up.z());
  const __m256d abs_mask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffffLL)), fifth = _mm256_set1_pd(0.2),
                focal = _mm256_set1_pd(focal_px);
  size_t e = 0;
  for (; e + 4 <= count; e += 4) {
    const __m128 px = _mm_loadu_ps(x + e), py = _mm_loadu_ps(y + e), pz = _mm_loadu_ps(z + e);
    const __m128 dot = _mm_add_ps(_mm_mul_ps(px, ux), _mm_add_ps(_mm_mul_ps(py, uy), _mm_mul_ps(pz, uz)));
    const __m128 norm = _mm_sqrt_ps(_mm_add_ps(_mm_mul_ps(px, px), _mm_add_ps(_mm_mul_ps(py, py), _mm_mul_ps(pz, pz))));
    const __m256d a = _mm256_and_pd(_mm256_cvtps_pd(dot), abs_mask), b = _mm256_mul_pd(fifth, _mm256_cvtps_pd(norm));
    const __m256d denom = _mm256_blendv_pd(a, b, _mm256_cmp_pd(a, b, _CMP_LT_OQ));  // std::max(a, b)
    const __m256d zd = _mm256_cvtps_pd(pz), sd = _mm256_div_pd(zd, focal);
    _mm256_storeu_pd(out + e, _mm256_div_pd(_mm256_mul_pd(_mm256_mul_pd(sd, sd), zd), denom));
  }
  for (; e < count; ++e) {
    const Eigen::Vector3f p(x[e], y[e], z[e]);
    const double denom = std::max(std::abs(static_cast<double>(p.dot(up))), 0.2 * p.norm());
    const double sc = p.z() / focal_px;
    out[e] = sc * sc * p.z() / denom;
  }
}

// The vote's per-pixel set-up eight pixels at a time (AVX2): every pixel's own view, and the
// voters (labelled, at least min_height high: height >= the double bound, via FloatAtLeast)
// packed with their points by a lane table, in pixel order. The scalar loop's data-dependent
// stores were ~2.5 % of a green-bean frame (perf). Returns how many pixels it did (a multiple
// of 8); the caller finishes the rest.
__attribute__((target("avx2"))) size_t CompactVotersAvx2(const uint8_t* snap, const float* height, const float* x, const float* y,
                                                         const float* z, size_t n, float min_height, uint8_t* views, uint8_t* crop_views,
                                                         int32_t* voters, float* px, float* py, float* pz, size_t* count) {
  const __m256 floor = _mm256_set1_ps(min_height);
  const __m128i zero = _mm_setzero_si128(), six = _mm_set1_epi8(6), one = _mm_set1_epi8(1);
  size_t k = *count, i = 0;
  for (; i + 8 <= n; i += 8) {
    const __m128i label = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(snap + i));
    const __m128i labelled = _mm_xor_si128(_mm_cmpeq_epi8(label, zero), _mm_set1_epi8(-1));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(views + i), _mm_and_si128(labelled, one));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(crop_views + i), _mm_and_si128(_mm_cmpeq_epi8(label, six), one));
    const int high = _mm256_movemask_ps(_mm256_cmp_ps(_mm256_loadu_ps(height + i), floor, _CMP_GE_OQ));
    const int mask = high & (_mm_movemask_epi8(labelled) & 0xff);
    const __m256i lanes = _mm256_load_si256(reinterpret_cast<const __m256i*>(kLanes8.lanes[mask]));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(voters + k), _mm256_add_epi32(_mm256_set1_epi32(static_cast<int32_t>(i)), lanes));
    _mm256_storeu_ps(px + k, _mm256_permutevar8x32_ps(_mm256_loadu_ps(x + i), lanes));
    _mm256_storeu_ps(py + k, _mm256_permutevar8x32_ps(_mm256_loadu_ps(y + i), lanes));
    _mm256_storeu_ps(pz + k, _mm256_permutevar8x32_ps(_mm256_loadu_ps(z + i), lanes));
    k += static_cast<size_t>(__builtin_popcount(static_cast<unsigned>(mask)));
  }
  *count = k;
  return i;
}

}  // namespace

TrackSummary ConfirmAcrossFrames(std::vector<PassFrame>& pass, Crop crop, const PinholeIntrinsics& k, const CropOptions& o) {
  TrackSummary summary;
  const double min_area_cm2 = crop == Crop::kBroccoli ? o.broccoli.min_track_area_cm2 : 0.0;
  const double min_reappear = crop == Crop::kBroccoli ? o.broccoli.track_min_reappear : o.greenbean.track_min_reappear;
  const double vote = crop == Crop::kBroccoli ? o.broccoli.track_vote : o.greenbean.track_vote;
  if (o.track_frames <= 0 || (min_area_cm2 <= 0 && min_reappear <= 0 && vote <= 0)) return summary;
  const size_t nf = pass.size();
  std::vector<FrameComponents> fc(nf);
  std::vector<int> base(nf + 1, 0);  // global node id = base[frame] + comp
  const bool avx2 = CropUsesAvx2();
  // The per-pixel loops below read and write through local restrict pointers, without branches
  // on the labels: through the vectors, every uint8_t store made the compiler reload the frame's
  // size and data pointers (a char may alias them), and the label tests mispredicted (perf).
  // Components by runs (LabelRuns8: OpenCV's components, numbered the same way, by their first
  // pixel), their pixels in pixel order straight from the runs.
  std::vector<uint8_t> crop_px;
  Runs runs;
  std::vector<int32_t> size, renumber;
  std::vector<double> terms;
  for (size_t f = 0; f < nf; ++f) {
    const Frame& fr = *pass[f].frame;
    const size_t n = fr.size();
    crop_px.resize(n);
    {
      const uint8_t* __restrict labels = pass[f].result->labels.data();
      uint8_t* __restrict cp = crop_px.data();
      for (size_t i = 0; i < n; ++i) cp[i] = labels[i] == 6;
    }
    LabelRuns8(crop_px.data(), fr.width, fr.height, &runs);
    const size_t count = static_cast<size_t>(runs.count);
    size.assign(count, 0);
    for (size_t q = 0; q < runs.size(); ++q) size[static_cast<size_t>(runs.label[q])] += runs.end[q] - runs.begin[q];
    renumber.assign(count, 0);
    std::vector<Component>& comps = fc[f].comps;
    for (size_t c = 1; c < count; ++c) {
      if (static_cast<double>(size[c]) < o.min_detection_px) continue;
      comps.emplace_back();
      comps.back().pixels.reserve(static_cast<size_t>(size[c]));
      renumber[c] = static_cast<int32_t>(comps.size());
    }
    cv::Mat lab(fr.height, fr.width, CV_32S, cv::Scalar(0));
    int32_t* __restrict l = lab.ptr<int32_t>(0);
    for (size_t q = 0; q < runs.size(); ++q) {
      const int32_t id = renumber[static_cast<size_t>(runs.label[q])];
      if (!id) continue;
      std::vector<int32_t>& px = comps[static_cast<size_t>(id) - 1].pixels;
      for (int32_t i = runs.begin[q]; i < runs.end[q]; ++i) {
        l[i] = id;
        px.push_back(i);
      }
    }
    const Eigen::Vector3f up = pass[f].pose.topLeftCorner<3, 3>().row(2).transpose().cast<float>();
    for (Component& comp : comps) {
      const size_t m = comp.pixels.size();
      comp.x.resize(m), comp.y.resize(m), comp.z.resize(m);
      for (size_t e = 0; e < m; ++e) {
        const size_t i = static_cast<size_t>(comp.pixels[e]);
        comp.x[e] = fr.x[i];
        comp.y[e] = fr.y[i];
        comp.z[e] = fr.z[i];
      }
      // The areas summed in pixel order, as before.
      if (avx2) {
        terms.resize(m);
        TopViewAreasAvx2(comp.x.data(), comp.y.data(), comp.z.data(), m, up, k.fx, terms.data());
        for (size_t e = 0; e < m; ++e) comp.area_m2 += terms[e];
      } else {
        for (int32_t i : comp.pixels) comp.area_m2 += TopViewArea(fr, static_cast<size_t>(i), up, k.fx);
      }
    }
    fc[f].labels = lab;
    base[f + 1] = base[f] + static_cast<int>(comps.size());
  }
  const int nodes = base[nf];
  std::vector<int> parent(static_cast<size_t>(nodes));
  std::iota(parent.begin(), parent.end(), 0);
  // Links: the points of a component, moved into frame j by the two capture poses and
  // projected, land on a component of frame j at the depth frame j measured there.
  const float tol = static_cast<float>(o.track_max_depth_m);
  std::vector<int> hits;
  // Per component: frames that should show it again (most of its points project inside them)
  // and those that do (a link).
  std::vector<int> seen(static_cast<size_t>(nodes), 0), confirmed(static_cast<size_t>(nodes), 0);
  const size_t span = static_cast<size_t>(o.track_frames);
  for (size_t f = 0; f < nf; ++f) {
    for (size_t g = f > span ? f - span : 0; g < nf && g <= f + span; ++g) {
      if (g == f) continue;
      const Frame& fg = *pass[g].frame;
      const Eigen::Matrix4f m = (pass[g].pose.inverse() * pass[f].pose).cast<float>();
      const int32_t* lg = fg.size() ? fc[g].labels.ptr<int32_t>(0) : nullptr;
      for (size_t c = 0; c < fc[f].comps.size(); ++c) {
        hits.assign(fc[g].comps.size() + 1, 0);
        const Component& comp = fc[f].comps[c];
        LinkInto t{comp.x.data(), comp.y.data(), comp.z.data(), comp.x.size(), {}, k.fx, k.fy, k.cx, k.cy, fg.width, fg.height, tol,
                   fg.valid.data(), fg.z.data(), lg, hits.data()};
        for (int r = 0; r < 3; ++r)
          for (int cc = 0; cc < 4; ++cc) t.m[r][cc] = m(r, cc);
        const int inside = avx2 ? LinkAvx2(t) : LinkScalar(t);
        if (inside == 0) continue;
        const size_t node = static_cast<size_t>(base[f]) + c;
        const bool expected = inside >= 0.5 * fc[f].comps[c].pixels.size();
        seen[node] += expected;
        bool linked = false;
        for (size_t d = 1; d < hits.size(); ++d)
          // Relative to the smaller side: a plant that the next frame shows in pieces links to
          // each piece, and a piece to the whole plant.
          if (hits[d] > 0 && hits[d] >= o.track_min_overlap * std::min<double>(inside, fc[g].comps[d - 1].pixels.size())) {
            linked = true;
            const int a = Find(parent, base[f] + static_cast<int>(c)), b = Find(parent, base[g] + static_cast<int>(d) - 1);
            if (a != b) parent[static_cast<size_t>(std::max(a, b))] = std::min(a, b);
          }
        confirmed[node] += expected && linked;
      }
    }
  }
  std::vector<double> best(static_cast<size_t>(nodes), 0.0);
  for (size_t f = 0; f < nf; ++f)
    for (size_t c = 0; c < fc[f].comps.size(); ++c) {
      const int r = Find(parent, base[f] + static_cast<int>(c));
      best[static_cast<size_t>(r)] = std::max(best[static_cast<size_t>(r)], fc[f].comps[c].area_m2);
    }
  for (size_t f = 0; f < nf; ++f)
    for (size_t c = 0; c < fc[f].comps.size(); ++c) {
      const int r = Find(parent, base[f] + static_cast<int>(c));
      if (r == base[f] + static_cast<int>(c)) ++summary.tracks;
      const size_t node = static_cast<size_t>(base[f]) + c;
      const bool small = best[static_cast<size_t>(r)] * 1e4 < min_area_cm2;
      const bool flicker = min_reappear > 0 && seen[node] > 0 && confirmed[node] < min_reappear * seen[node];
      if (!small && !flicker) {
        if (spdlog::should_log(spdlog::level::trace)) {
          double su = 0, sv = 0;
          for (int32_t i : fc[f].comps[c].pixels) su += i % pass[f].frame->width, sv += i / pass[f].frame->width;
          const double n = static_cast<double>(fc[f].comps[c].pixels.size());
          spdlog::trace("track keep: frame {} component at ({:.0f}, {:.0f}) {} px {:.1f} cm2, track {} best {:.1f} cm2, seen again in {} of {} frames", f, su / n, sv / n,
                        fc[f].comps[c].pixels.size(), fc[f].comps[c].area_m2 * 1e4, r, best[static_cast<size_t>(r)] * 1e4, confirmed[node], seen[node]);
        }
        continue;
      }
      summary.flicker_components += flicker;
      ++summary.rejected_components;
      if (spdlog::should_log(spdlog::level::debug)) {
        double su = 0, sv = 0;
        for (int32_t i : fc[f].comps[c].pixels) su += i % pass[f].frame->width, sv += i / pass[f].frame->width;
        const double n = static_cast<double>(fc[f].comps[c].pixels.size());
        spdlog::debug("track reject: frame {} component at ({:.0f}, {:.0f}) {} px {:.1f} cm2, track best {:.1f} cm2, seen again in {} of {} frames", f, su / n, sv / n,
                      fc[f].comps[c].pixels.size(), fc[f].comps[c].area_m2 * 1e4, best[static_cast<size_t>(r)] * 1e4, confirmed[node], seen[node]);
      }
      FrameResult& res = *pass[f].result;
      for (int32_t i : fc[f].comps[c].pixels)
        res.labels[static_cast<size_t>(i)] = res.height_m[static_cast<size_t>(i)] > o.weed_min_height_m ? 5 : 3;
    }
  spdlog::debug("tracks: {} components, {} tracks, {} components relabelled weed", nodes, summary.tracks, summary.rejected_components);

  // Pixel vote across views: each point of a frame is looked up in the other frames of the
  // span that see it (it projects inside them onto a measured depth within tolerance); it is
  // crop when at least `vote` of those views, its own included, label it crop. A leaf that
  // passes the seed rules in only some of the ~8 frames that show it is recovered in the rest,
  // and a pixel that only one view calls crop is dropped.
  if (vote <= 0) return summary;
  // Padded by 3 bytes: the AVX2 kernel reads labels 4 bytes at a time. Invalid pixels read as
  // unlabelled (0), so one test covers both (no per-pass copy of the depths: fresh
  // multi-megabyte arrays cost page faults).
  std::vector<std::vector<uint8_t>> snapshot(nf);
  for (size_t f = 0; f < nf; ++f) {
    const size_t n = pass[f].frame->size();
    snapshot[f].resize(n + 3, 0);
    const uint8_t* __restrict labels = pass[f].result->labels.data();
    const uint8_t* __restrict valid = pass[f].frame->valid.data();
    uint8_t* __restrict snap = snapshot[f].data();
    size_t i = 0;
    for (; i + 16 <= n; i += 16) {  // SSE2: GCC's -O2 left the byte select scalar
      const __m128i invalid = _mm_cmpeq_epi8(_mm_loadu_si128(reinterpret_cast<const __m128i*>(valid + i)), _mm_setzero_si128());
      _mm_storeu_si128(reinterpret_cast<__m128i*>(snap + i), _mm_andnot_si128(invalid, _mm_loadu_si128(reinterpret_cast<const __m128i*>(labels + i))));
    }
    for (; i < n; ++i) snap[i] = valid[i] ? labels[i] : 0;
  }
  uint16_t need[256];
  for (int v = 0; v < 256; ++v) {
    int c = 0;
    while (!(c >= vote * v)) ++c;
    need[v] = static_cast<uint16_t>(c);
  }
  std::vector<uint8_t> views, crop_views;
  std::vector<int32_t> voters;           // the pixels that take part, in pixel order
  std::vector<float> vx, vy, vz;         // ... their camera-frame points
  std::vector<uint8_t> voter_views, voter_crop_views;
  const double min_crop_height = o.min_crop_height_m;
  for (size_t f = 0; f < nf; ++f) {
    const Frame& fr = *pass[f].frame;
    FrameResult& res = *pass[f].result;
    const size_t n = fr.size();
    views.resize(n);
    crop_views.resize(n);
    voters.resize(n);
    vx.resize(n), vy.resize(n), vz.resize(n);
    size_t count = 0;
    {
      const uint8_t* __restrict snap = snapshot[f].data();
      const float* __restrict height = res.height_m.data();
      const float *__restrict x = fr.x.data(), *__restrict y = fr.y.data(), *__restrict z = fr.z.data();
      uint8_t *__restrict vw = views.data(), *__restrict crop_vw = crop_views.data();
      int32_t* __restrict vt = voters.data();
      float *__restrict px = vx.data(), *__restrict py = vy.data(), *__restrict pz = vz.data();
      size_t i = 0;
      if (avx2) i = CompactVotersAvx2(snap, height, x, y, z, n, FloatAtLeast(min_crop_height), vw, crop_vw, vt, px, py, pz, &count);
      for (; i < n; ++i) {
        const uint8_t label = snap[i];  // 0 where invalid
        vw[i] = label != 0;
        crop_vw[i] = label == 6;
        vt[count] = static_cast<int32_t>(i);
        px[count] = x[i], py[count] = y[i], pz[count] = z[i];
        count += (label != 0) & (static_cast<double>(height[i]) >= min_crop_height);
      }
    }
    voters.resize(count);
    vx.resize(count), vy.resize(count), vz.resize(count);
    voter_views.assign(voters.size(), 0);
    voter_crop_views.assign(voters.size(), 0);
    for (size_t g = f > span ? f - span : 0; g < nf && g <= f + span; ++g) {
      if (g == f) continue;
      const Frame& fg = *pass[g].frame;
      const Eigen::Matrix4f m = (pass[g].pose.inverse() * pass[f].pose).cast<float>();
      VoteInto t{vx.data(), vy.data(), vz.data(), voters.size(), {}, static_cast<float>(k.fx), static_cast<float>(k.fy),
                 static_cast<float>(k.cx), static_cast<float>(k.cy), tol, static_cast<float>(fg.width), static_cast<float>(fg.height),
                 fg.width, snapshot[g].data(), fg.z.data(), voter_views.data(), voter_crop_views.data()};
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) t.m[r][c] = m(r, c);
      if (avx2) VoteAvx2(t);
      else VoteScalar(t);
    }
    for (size_t e = 0; e < voters.size(); ++e) {
      views[static_cast<size_t>(voters[e])] += voter_views[e];
      crop_views[static_cast<size_t>(voters[e])] += voter_crop_views[e];
    }
    {
      const uint8_t *__restrict vw = views.data(), *__restrict crop_vw = crop_views.data();
      const float* __restrict height = res.height_m.data();
      uint8_t* __restrict labels = res.labels.data();
      // In float and integers, the same decisions: h >= d as h >= FloatAtLeast(d), h > d as
      // h > FloatAtMost(d), and crop views >= vote x views as crop views >= need[views], the
      // smallest integer not below vote x views (the double conversions per pixel, perf).
      const float crop_floor = FloatAtLeast(min_crop_height), weed_floor = FloatAtMost(o.weed_min_height_m);
      long became_crop = 0, became_background = 0;
      for (size_t i = 0; i < n; ++i) {
        const float hi = height[i];
        const bool is_crop = (hi >= crop_floor) & (crop_vw[i] >= need[vw[i]]);
        const uint8_t label = is_crop ? 6 : (hi > weed_floor ? 5 : 3);
        const bool seen = vw[i] != 0;
        became_crop += seen & (label == 6) & (labels[i] != 6);
        became_background += seen & (label != 6) & (labels[i] == 6);
        labels[i] = seen ? label : labels[i];
      }
      summary.voted_crop += became_crop;
      summary.voted_background += became_background;
    }
  }
  spdlog::debug("vote: {} pixels became crop, {} background", summary.voted_crop, summary.voted_background);
  return summary;
}

}  // namespace phenopod::crop
