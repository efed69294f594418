#pragma once
// Helpers shared by the ToF method's hand-vectorised loops (crop_features.cc's window search,
// crop_segment.cc's rules, crop_tracks.cc's vote), kept in one place so that every path packs
// lanes and compares bounds alike.

#include <cmath>
#include <cstdint>
#include <limits>

namespace phenopod::crop {

// For a kWidth-bit mask, the indices of its set bits, packed first (the rest 0), and their
// number: with one aligned load it gives a shuffle (_mm_add_epi32 onto a base index for the SSE2
// search, _mm256_permutevar8x32_{ps,epi32} for the AVX2 ones) the lanes that compact a masked group.
template <int kWidth>
struct LaneTable {
  alignas(4 * kWidth) int32_t lanes[1 << kWidth][kWidth];
  uint8_t count[1 << kWidth];
  LaneTable() {
    for (int m = 0; m < (1 << kWidth); ++m) {
      int k = 0;
      for (int b = 0; b < kWidth; ++b)
        if (m & (1 << b)) lanes[m][k++] = b;
      for (int b = k; b < kWidth; ++b) lanes[m][b] = 0;
      count[m] = static_cast<uint8_t>(k);
    }
  }
};
inline const LaneTable<4> kLanes4;
inline const LaneTable<8> kLanes8;

// For a float x and a double bound d: x <= d exactly when x <= FloatAtMost(d), the largest
// float not above d, and x >= d exactly when x >= FloatAtLeast(d); NaN fails both. Float
// comparisons vectorize; mixed ones convert every element to double.
inline float FloatAtMost(double d) {
  float f = static_cast<float>(d);
  if (static_cast<double>(f) > d) f = std::nextafter(f, -std::numeric_limits<float>::infinity());
  return f;
}
inline float FloatAtLeast(double d) {
  float f = static_cast<float>(d);
  if (static_cast<double>(f) < d) f = std::nextafter(f, std::numeric_limits<float>::infinity());
  return f;
}

}  // namespace phenopod::crop
