// One-channel mean shift filter (leaves_mean_shift.h): OpenCV's pyrMeanShiftFiltering procedure
// at maxLevel 0, with the window sums taken 16 (SSE2) or 32 (AVX2) grey pixels at a time.
#include "phenopod/segment/leaves_mean_shift.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
#include <immintrin.h>
#define PHENOPOD_MS_X86 1
#endif

#include "phenopod/core/error.h"
#include "phenopod/core/parallel.h"

namespace phenopod {
namespace {

// Sums over the window pixels within the range radius of c: their number, x, y and grey.
struct WindowSums {
  int count = 0, sx = 0, sy = 0, sv = 0;
};

// The padded copy the kernels read: rows of `stride` bytes, at least 64 bytes past the image so
// a vector load that starts inside a row never leaves the buffer.
struct Padded {
  std::vector<uint8_t> data;
  size_t stride = 0;
  int width = 0, height = 0;
  const uint8_t* row(int y) const { return data.data() + static_cast<size_t>(y) * stride; }
};

WindowSums WindowScalar(const Padded& img, int minx, int miny, int maxx, int maxy, int c, int r) {
  WindowSums s;
  const int r2 = r * r;
  for (int y = miny; y <= maxy; ++y) {
    const uint8_t* p = img.row(y);
    int row_count = 0;
    for (int x = minx; x <= maxx; ++x) {
      const int t = p[x], d = t - c;
      if (d * d <= r2) s.sv += t, s.sx += x, ++row_count;
    }
    s.count += row_count;
    s.sy += y * row_count;
  }
  return s;
}

#ifdef PHENOPOD_MS_X86
// The range test in 3 byte operations: with lo = max(c - r, 0) and hi = min(c + r, 255),
// lo <= a <= hi exactly when the wrapped difference a - lo is at most hi - lo.
// Per lane (window column) the number of matching pixels accumulates in a byte (at most 129 rows
// for s_p <= 64); the grey and the row index of the matching pixels are summed by SAD against
// zero. Sum x comes from the per-column counts at the end.
WindowSums FinishLanes(const uint8_t* lane_counts, int width, int minx, int miny, long long sv, long long sy_rel) {
  WindowSums s;
  int sx_rel = 0;
  for (int k = 0; k < width; ++k) s.count += lane_counts[k], sx_rel += k * lane_counts[k];
  s.sv = static_cast<int>(sv);
  s.sx = sx_rel + minx * s.count;
  s.sy = static_cast<int>(sy_rel) + miny * s.count;
  return s;
}

WindowSums WindowSse2(const Padded& img, int minx, int miny, int maxx, int maxy, int c, int r) {
  const int width = maxx - minx + 1, chunks = (width + 15) / 16;
  alignas(16) uint8_t lanes[16 * 9];
  __m128i cnt[9];
  for (int k = 0; k < chunks; ++k) cnt[k] = _mm_setzero_si128();
  const int lo = std::max(c - r, 0), hi = std::min(c + r, 255);
  const __m128i zero = _mm_setzero_si128(), vlo = _mm_set1_epi8(static_cast<char>(lo)), vspan = _mm_set1_epi8(static_cast<char>(hi - lo));
  alignas(16) uint8_t tail_bytes[16];
  for (int k = 0; k < 16; ++k) tail_bytes[k] = k < width - 16 * (chunks - 1) ? 0xFF : 0;
  const __m128i tail = _mm_load_si128(reinterpret_cast<const __m128i*>(tail_bytes));
  __m128i vsum = zero, ysum = zero;
  for (int y = miny; y <= maxy; ++y) {
    const uint8_t* p = img.row(y) + minx;
    const __m128i yv = _mm_set1_epi8(static_cast<char>(y - miny));
    for (int k = 0; k < chunks; ++k) {
      const __m128i a = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + 16 * k));
      const __m128i d = _mm_sub_epi8(a, vlo);
      __m128i m = _mm_cmpeq_epi8(_mm_min_epu8(d, vspan), d);
      if (k == chunks - 1) m = _mm_and_si128(m, tail);
      cnt[k] = _mm_sub_epi8(cnt[k], m);
      vsum = _mm_add_epi64(vsum, _mm_sad_epu8(_mm_and_si128(m, a), zero));
      ysum = _mm_add_epi64(ysum, _mm_sad_epu8(_mm_and_si128(m, yv), zero));
    }
  }
  for (int k = 0; k < chunks; ++k) _mm_store_si128(reinterpret_cast<__m128i*>(lanes + 16 * k), cnt[k]);
  alignas(16) long long v2[2], y2[2];
  _mm_store_si128(reinterpret_cast<__m128i*>(v2), vsum);
  _mm_store_si128(reinterpret_cast<__m128i*>(y2), ysum);
  return FinishLanes(lanes, width, minx, miny, v2[0] + v2[1], y2[0] + y2[1]);
}

// Windows up to 32 columns wide (s_p <= 15, the paper's 12 included): one register per row,
// everything kept in registers, and the column counts reduced with maddubs.
__attribute__((target("avx2"))) WindowSums WindowAvx2Narrow(const Padded& img, int minx, int miny, int maxx, int maxy, int c, int r) {
  const int width = maxx - minx + 1;
  const int lo = std::max(c - r, 0), hi = std::min(c + r, 255);
  const __m256i zero = _mm256_setzero_si256(), vlo = _mm256_set1_epi8(static_cast<char>(lo)), vspan = _mm256_set1_epi8(static_cast<char>(hi - lo));
  const __m256i index = _mm256_setr_epi8(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27,
                                         28, 29, 30, 31);
  const __m256i tail = _mm256_cmpgt_epi8(_mm256_set1_epi8(static_cast<char>(width)), index);
  const __m256i one = _mm256_set1_epi8(1);
  __m256i cnt = zero, vsum = zero, ysum = zero, yv = zero;
  const uint8_t* p = img.row(miny) + minx;
  for (int y = miny; y <= maxy; ++y, p += img.stride) {
    const __m256i a = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p));
    const __m256i d = _mm256_sub_epi8(a, vlo);
    const __m256i m = _mm256_and_si256(_mm256_cmpeq_epi8(_mm256_min_epu8(d, vspan), d), tail);
    cnt = _mm256_sub_epi8(cnt, m);
    vsum = _mm256_add_epi64(vsum, _mm256_sad_epu8(_mm256_and_si256(m, a), zero));
    ysum = _mm256_add_epi64(ysum, _mm256_sad_epu8(_mm256_and_si256(m, yv), zero));
    yv = _mm256_add_epi8(yv, one);
  }
  const __m256i csum = _mm256_sad_epu8(cnt, zero);
  const __m256i xsum = _mm256_madd_epi16(_mm256_maddubs_epi16(cnt, index), _mm256_set1_epi16(1));  // 8 x int32
  alignas(32) long long v4[4], y4[4], c4[4];
  alignas(32) int x8[8];
  _mm256_store_si256(reinterpret_cast<__m256i*>(v4), vsum);
  _mm256_store_si256(reinterpret_cast<__m256i*>(y4), ysum);
  _mm256_store_si256(reinterpret_cast<__m256i*>(c4), csum);
  _mm256_store_si256(reinterpret_cast<__m256i*>(x8), xsum);
  WindowSums s;
  s.count = static_cast<int>(c4[0] + c4[1] + c4[2] + c4[3]);
  s.sv = static_cast<int>(v4[0] + v4[1] + v4[2] + v4[3]);
  s.sx = x8[0] + x8[1] + x8[2] + x8[3] + x8[4] + x8[5] + x8[6] + x8[7] + minx * s.count;
  s.sy = static_cast<int>(y4[0] + y4[1] + y4[2] + y4[3]) + miny * s.count;
  return s;
}

#endif

template <class Window>
void FilterRows(const Padded& img, int y_begin, int y_end, int sp, int r, bool skip_zero, Window window, cv::Mat* dst) {
  const int w = img.width, h = img.height;
  for (int i = y_begin; i < y_end; ++i) {
    uint8_t* out = dst->ptr<uint8_t>(i);
    const uint8_t* src = img.row(i);
    for (int j = 0; j < w; ++j) {
      int x0 = j, y0 = i, c = src[j];
      if (skip_zero && c == 0) {
        out[j] = 0;
        continue;
      }
      // cv::pyrMeanShiftFiltering's loop for one pixel, 3 equal channels folded into one: its
      // colour distance is 3 d^2 against round(3 s_r^2), and its stop test adds 3 d^2 too.
      for (int iter = 0; iter < 5; ++iter) {
        const WindowSums s = window(img, std::max(x0 - sp, 0), std::max(y0 - sp, 0), std::min(x0 + sp, w - 1), std::min(y0 + sp, h - 1), c, r);
        if (s.count == 0) break;
        const double icount = 1.0 / s.count;  // OpenCV's expression, so the rounding agrees
        const int x1 = static_cast<int>(std::lrint(s.sx * icount));
        const int y1 = static_cast<int>(std::lrint(s.sy * icount));
        const int c1 = static_cast<int>(std::lrint(s.sv * icount));
        const bool stop = (x0 == x1 && y0 == y1) || std::abs(x1 - x0) + std::abs(y1 - y0) + 3 * (c1 - c) * (c1 - c) <= 1;
        x0 = x1, y0 = y1, c = c1;
        if (stop) break;
      }
      out[j] = static_cast<uint8_t>(c);
    }
  }
}

}  // namespace

cv::Mat MeanShiftGrey(const cv::Mat& grey, int spatial_radius, int range_radius, bool skip_zero, MeanShiftKernel kernel) {
  if (grey.type() != CV_8UC1) throw InternalError("MeanShiftGrey takes CV_8UC1");
  if (spatial_radius < 1 || spatial_radius > 64 || range_radius < 0 || range_radius > 255)
    throw InternalError("MeanShiftGrey: spatial radius must be in [1, 64] and range radius in [0, 255]");
  Padded img;
  img.width = grey.cols, img.height = grey.rows;
  img.stride = (static_cast<size_t>(grey.cols) + 64 + 63) / 64 * 64;
  img.data.assign(img.stride * grey.rows + 64, 0);
  for (int y = 0; y < grey.rows; ++y) std::memcpy(img.data.data() + y * img.stride, grey.ptr<uint8_t>(y), grey.cols);
  cv::Mat dst(grey.size(), CV_8UC1);
#ifdef PHENOPOD_MS_X86
  if (kernel == MeanShiftKernel::kAuto) kernel = __builtin_cpu_supports("avx2") ? MeanShiftKernel::kAvx2 : MeanShiftKernel::kSse2;
  if (kernel == MeanShiftKernel::kAvx2 && !__builtin_cpu_supports("avx2")) kernel = MeanShiftKernel::kSse2;
#else
  kernel = MeanShiftKernel::kScalar;
#endif
  constexpr int kBlockRows = 8;
  const int blocks = (grey.rows + kBlockRows - 1) / kBlockRows;
  ParallelFor(blocks, [&](int b) {
    const int y0 = b * kBlockRows, y1 = std::min(grey.rows, y0 + kBlockRows);
    switch (kernel) {
#ifdef PHENOPOD_MS_X86
      case MeanShiftKernel::kAvx2:
        // Wider windows (s_p > 15, not the paper's 12) take the SSE2 kernel: same output, and
        // not worth an AVX2 copy of it.
        if (2 * spatial_radius + 1 <= 32) {
          FilterRows(img, y0, y1, spatial_radius, range_radius, skip_zero, WindowAvx2Narrow, &dst);
          break;
        }
        [[fallthrough]];
      case MeanShiftKernel::kSse2: FilterRows(img, y0, y1, spatial_radius, range_radius, skip_zero, WindowSse2, &dst); break;
#endif
      default: FilterRows(img, y0, y1, spatial_radius, range_radius, skip_zero, WindowScalar, &dst); break;
    }
  });
  return dst;
}

}  // namespace phenopod
