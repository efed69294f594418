#pragma once
// Helpers shared by the ToF method's hand-vectorised loops (crop_features.cc's window search,
// crop_segment.cc's rules, crop_tracks.cc's vote), kept in one place so that every path packs
// lanes and compares bounds alike.

#include <cmath>
#include <cstdint>
#include <limits>

namespace phenopod::crop {

// For an 8-bit mask, the indices of its set bits, packed first (the rest 0): with one aligned
// 256-bit load it gives _mm256_permutevar8x32_{ps,epi32} the lanes that compact a masked group.
struct LaneTable8 {
  alignas(32) int32_t lanes[256][8];
  LaneTable8() {
    for (int m = 0; m < 256; ++m) {
      int k = 0;
      for (int b = 0; b < 8; ++b)
        if (m & (1 << b)) lanes[m][k++] = b;
      for (int b = k; b < 8; ++b) lanes[m][b] = 0;
    }
  }
};
inline const LaneTable8 kLanes8;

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
