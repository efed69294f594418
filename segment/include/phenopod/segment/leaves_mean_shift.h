#pragma once
// Mean shift filtering of a one-channel 8-bit image (the depth mapped to grey, issue #9 step 1).
//
// Written here because no library has a fast one-channel version: OpenCV's
// cv::pyrMeanShiftFiltering takes CV_8UC3 only and tests every window pixel in scalar code
// (about 1.1 s for a 640x480 frame at s_p = 12). This is the same procedure - the square window
// of half-width s_p around the current position, the pixels within s_r grey levels of the current
// value, the mean position and value rounded as OpenCV rounds them, at most 5 iterations and
// OpenCV's default stop rule (eps 1) - so its output equals pyrMeanShiftFiltering at maxLevel 0
// on the grey replicated into 3 channels with range radius s_r*sqrt(3), pixel for pixel
// (tests/unit/leaves_mean_shift_test.cc). It is faster because one channel fits 16 or 32
// window pixels in one SIMD register (SSE2, or AVX2 where the CPU has it) and rows run in
// parallel; scripts/bench-leaves times both in the same run.

#include <opencv2/core.hpp>

namespace phenopod {

enum class MeanShiftKernel { kAuto, kScalar, kSse2, kAvx2 };

// grey: CV_8UC1. Returns the filtered CV_8UC1 image. skip_zero: pixels of value 0 (no depth
// reading) are left 0 without running their mean shift; they still count as neighbours of the
// others, so every other pixel's value is unchanged.
cv::Mat MeanShiftGrey(const cv::Mat& grey, int spatial_radius, int range_radius, bool skip_zero = false,
                      MeanShiftKernel kernel = MeanShiftKernel::kAuto);

}  // namespace phenopod
