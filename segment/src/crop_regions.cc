// 8-connected run labelling of the crop steps' masks (crop.h).
#include "crop_regions.h"

#include <algorithm>
#include <emmintrin.h>

namespace phenopod::crop {

namespace {

int32_t Root(int32_t* parent, int32_t a) {
  while (parent[a] != a) a = parent[a] = parent[parent[a]];
  return a;
}

constexpr int kMaxWords = 8;  // rows up to 512 pixels through the bit scan

// The first position >= from whose bit is set (zero: clear), else words * 64.
int NextBit(const uint64_t* bits, int words, int from, bool zero) {
  int word = from >> 6;
  if (word >= words) return words * 64;
  uint64_t x = (zero ? ~bits[word] : bits[word]) & (~0ULL << (from & 63));
  while (!x) {
    if (++word >= words) return words * 64;
    x = zero ? ~bits[word] : bits[word];
  }
  return word * 64 + __builtin_ctzll(x);
}

}  // namespace

void LabelRuns8(const uint8_t* __restrict mask, int w, int h, Runs* runs) {
  runs->begin.clear();
  runs->end.clear();
  thread_local std::vector<int32_t> parent_buf;
  const int words = (w + 63) / 64;
  const bool by_bits = words <= kMaxWords;
  // Runs of each row, then the union with the previous row's runs that touch it (8-connected:
  // a run [b, e) touches the runs of the row above that overlap [b - 1, e + 1)).
  size_t prev_first = 0, prev_last = 0;
  for (int v = 0; v < h; ++v) {
    const size_t row = static_cast<size_t>(v) * w;
    const size_t first = runs->begin.size();
    // The row as bits (SSE2 byte compares), then the runs from bit scans: the byte-by-byte
    // scan was most of the labelling (perf).
    if (!by_bits) {  // wider rows: byte by byte
      for (int u = 0; u < w;) {
        while (u < w && !mask[row + u]) ++u;
        if (u == w) break;
        const int b = u;
        while (u < w && mask[row + u]) ++u;
        runs->begin.push_back(static_cast<int32_t>(row + b));
        runs->end.push_back(static_cast<int32_t>(row + u));
      }
    }
    uint64_t bits[kMaxWords] = {};
    int u = by_bits ? 0 : w;
    for (; u + 16 <= w; u += 16) {
      const __m128i bytes = _mm_loadu_si128(reinterpret_cast<const __m128i*>(mask + row + u));
      const uint64_t set = static_cast<uint16_t>(~_mm_movemask_epi8(_mm_cmpeq_epi8(bytes, _mm_setzero_si128())));
      bits[u >> 6] |= set << (u & 63);
    }
    for (; u < w; ++u) bits[u >> 6] |= static_cast<uint64_t>(mask[row + u] != 0) << (u & 63);
    for (int b = by_bits ? NextBit(bits, words, 0, false) : w; b < w;) {
      const int e = std::min(NextBit(bits, words, b, true), w);
      runs->begin.push_back(static_cast<int32_t>(row + b));
      runs->end.push_back(static_cast<int32_t>(row + e));
      b = e < w ? NextBit(bits, words, e, false) : w;
    }
    const size_t last = runs->begin.size();
    parent_buf.resize(last);
    int32_t* parent = parent_buf.data();
    const int32_t* begin = runs->begin.data();
    const int32_t* end = runs->end.data();
    // Offsets of the previous row's runs, brought to this row.
    size_t j = prev_first;
    for (size_t k = first; k < last; ++k) {
      const int32_t b = begin[k] - w, e = end[k] - w;  // this run, moved up a row
      parent[k] = static_cast<int32_t>(k);
      while (j < prev_last && end[j] < b) ++j;  // ends left of b - 1
      for (size_t jj = j; jj < prev_last && begin[jj] <= e; ++jj) {
        const int32_t a = Root(parent, static_cast<int32_t>(jj)), c = Root(parent, static_cast<int32_t>(k));
        if (a < c) parent[c] = a;
        else parent[a] = c;
      }
    }
    prev_first = first;
    prev_last = last;
  }
  // Components numbered by their first run (the smallest run index of a set is its root).
  const size_t n = runs->begin.size();
  runs->label.resize(n);
  int32_t* parent = parent_buf.data();
  int32_t* label = runs->label.data();
  int count = 1;
  for (size_t k = 0; k < n; ++k) {
    const int32_t r = Root(parent, static_cast<int32_t>(k));
    label[k] = r == static_cast<int32_t>(k) ? count++ : label[r];
  }
  runs->count = count;
}

}  // namespace phenopod::crop
