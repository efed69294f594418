// The one-channel mean shift against OpenCV's pyrMeanShiftFiltering on the grey replicated into
// three channels (maxLevel 0, range radius s_r*sqrt(3)): the same output pixel for pixel, for
// every kernel, on the depth of a simulated greenhouse frame and on noise.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "phenopod/segment/leaves_mean_shift.h"
#include "phenopod/simulate/rgbd.h"

namespace phenopod {
namespace {

cv::Mat OpenCvGrey(const cv::Mat& grey, int sp, int sr) {
  cv::Mat bgr, filtered, out;
  cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
  cv::pyrMeanShiftFiltering(bgr, filtered, sp, sr * std::sqrt(3.0), 0);
  cv::extractChannel(filtered, out, 0);
  return out;
}

// The simulated depth mapped to 8 bits as `segment leaves` maps it (0.5..2.5 m -> 1..255).
cv::Mat SimulatedGrey() {
  const sim::RgbdFrameSim s = sim::SimulateRgbdFrame(sim::RgbdOptions{}, 4343);
  cv::Mat grey(s.depth.size(), CV_8UC1, cv::Scalar(0));
  for (int r = 0; r < grey.rows; ++r)
    for (int c = 0; c < grey.cols; ++c) {
      const double z = s.depth.at<uint16_t>(r, c) * 0.001;
      if (z >= 0.5 && z <= 2.5) grey.at<uint8_t>(r, c) = static_cast<uint8_t>(1 + std::lround((z - 0.5) * 127.0));
    }
  return grey;
}

void ExpectSame(const cv::Mat& a, const cv::Mat& b, const char* what) {
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(cv::countNonZero(a != b), 0) << what;
}

TEST(LeavesMeanShift, EqualsOpenCvOnSimulatedDepth) {
  const cv::Mat grey = SimulatedGrey()(cv::Rect(160, 120, 320, 240)).clone();  // the plants; a quarter frame keeps OpenCV's run short
  const auto t0 = std::chrono::steady_clock::now();
  const cv::Mat ref = OpenCvGrey(grey, 12, 6);
  const auto t1 = std::chrono::steady_clock::now();
  const cv::Mat ours = MeanShiftGrey(grey, 12, 6);
  const auto t2 = std::chrono::steady_clock::now();
  ExpectSame(ours, ref, "auto kernel");
  ExpectSame(MeanShiftGrey(grey, 12, 6, false, MeanShiftKernel::kScalar), ref, "scalar kernel");
  ExpectSame(MeanShiftGrey(grey, 12, 6, false, MeanShiftKernel::kSse2), ref, "SSE2 kernel");
  ExpectSame(MeanShiftGrey(grey, 12, 6, false, MeanShiftKernel::kAvx2), ref, "AVX2 kernel");
  // skip_zero leaves 0 where there is no reading and changes nothing else.
  cv::Mat skipped = MeanShiftGrey(grey, 12, 6, true), expect = ref.clone();
  expect.setTo(0, grey == 0);
  ExpectSame(skipped, expect, "skip_zero");
  using ms = std::chrono::duration<double, std::milli>;
  std::printf("320x240: OpenCV %.1f ms, ours %.1f ms (informative; scripts/bench-leaves measures speed)\n", ms(t1 - t0).count(),
              ms(t2 - t1).count());
}

TEST(LeavesMeanShift, EqualsOpenCvOnNoiseAndOtherRadii) {
  cv::Mat grey(61, 83, CV_8UC1);
  cv::RNG rng(7);
  rng.fill(grey, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(grey, grey, {0, 0}, 1.5);  // some structure, and window edges at the borders
  for (int sp : {1, 5, 20})
    for (int sr : {3, 12})
      for (auto k : {MeanShiftKernel::kScalar, MeanShiftKernel::kSse2, MeanShiftKernel::kAvx2})
        ExpectSame(MeanShiftGrey(grey, sp, sr, false, k), OpenCvGrey(grey, sp, sr), "noise");
}

}  // namespace
}  // namespace phenopod
