// segment crop's SIMD fallbacks: on an AVX2 machine the SSE2 window search and the scalar
// across-frame projections never run unless forced, so this forces them (SetCropSimd) and checks
// that they give the same neighbour graph and the same labels, byte for byte, as the AVX2 path.
#include <gtest/gtest.h>

#include <algorithm>

#include "phenopod/core/pcd.h"
#include "phenopod/core/scan.h"
#include "phenopod/segment/crop_stage.h"
#include "phenopod/simulate/tof.h"
#include "unit/test_support.h"

namespace phenopod::crop {
namespace {

struct PassOutput {
  std::vector<std::vector<uint8_t>> frame_labels, pass_labels;  // per frame; after the across-frame steps
  std::vector<Features> features;
};

PassOutput RunPass(const Scan& scan, Crop crop, CropSimd simd) {
  SetCropSimd(simd);
  if (simd == CropSimd::kBaseline) {
    EXPECT_FALSE(CropUsesAvx2());
  }
  CropOptions o;
  PassOutput out;
  std::vector<Frame> frames(scan.captures.size());
  std::vector<FrameResult> results(scan.captures.size());
  std::vector<PassFrame> pass;
  for (size_t c = 0; c < scan.captures.size(); ++c) {
    frames[c] = FrameFromCloud(ReadPcd(scan.captures[c].cloud), scan.captures[c].cloud, o);
    Features f;
    ComputeNeighbours(frames[c], o, &f);
    out.features.push_back(f);
    results[c] = ProcessFrame(frames[c], crop, CapturePose(scan, c), o);
    out.frame_labels.push_back(results[c].labels);
    for (size_t i = 0; i < frames[c].size(); ++i) frames[c].valid[i] = results[c].labels[i] != 0;
    pass.push_back({&frames[c], &results[c], CapturePose(scan, c)});
  }
  const auto& params = *scan.rig->cameras.at(0).params;
  ConfirmAcrossFrames(pass, crop, {params[0], params[1], params[2], params[3]}, o);
  for (const auto& r : results) out.pass_labels.push_back(r.labels);
  SetCropSimd(CropSimd::kAuto);
  return out;
}

void ExpectSameOutput(sim::TofCrop sim_crop, Crop crop, uint64_t seed) {
  test::TempDir dir;
  sim::TofSimOptions so;
  so.row_length_m = 0.6;
  so.frame_interval_s = 0.5;  // 0.1 m between frames: each object is in several frames
  sim::ScanIdentity id;
  id.scan_id = "test-tof-simd";
  sim::WriteTofScan(so, sim_crop, seed, id, dir.path() / "scan", false);
  const Scan scan = LoadScan(dir.path() / "scan");
  const PassOutput a = RunPass(scan, crop, CropSimd::kAuto), b = RunPass(scan, crop, CropSimd::kBaseline);
  if (!CropUsesAvx2()) std::printf("this CPU has no AVX2: both runs took the fallbacks\n");
  ASSERT_EQ(a.frame_labels.size(), b.frame_labels.size());
  ASSERT_GE(a.frame_labels.size(), 3u);
  size_t crop_px = 0, changed_by_pass = 0;
  for (size_t c = 0; c < a.frame_labels.size(); ++c) {
    EXPECT_EQ(a.features[c].nc, b.features[c].nc) << "frame " << c;
    EXPECT_EQ(a.features[c].start, b.features[c].start) << "frame " << c;
    const auto& fa = a.features[c];
    const auto& fb = b.features[c];
    EXPECT_TRUE(std::equal(fa.adj.begin(), fa.adj.begin() + fa.start.back(), fb.adj.begin(), fb.adj.begin() + fb.start.back())) << "frame " << c;
    EXPECT_EQ(a.frame_labels[c], b.frame_labels[c]) << "frame " << c << ", per frame";
    EXPECT_EQ(a.pass_labels[c], b.pass_labels[c]) << "frame " << c << ", after the across-frame steps";
    for (size_t i = 0; i < a.pass_labels[c].size(); ++i) {
      crop_px += a.pass_labels[c][i] == 6;
      changed_by_pass += a.pass_labels[c][i] != a.frame_labels[c][i];
    }
  }
  // The comparison means something only if there is crop and the across-frame steps acted.
  EXPECT_GT(crop_px, 1000u);
  EXPECT_GT(changed_by_pass, 0u);
}

TEST(CropSimd, FallbacksGiveTheAvx2LabelsBroccoli) { ExpectSameOutput(sim::TofCrop::kBroccoli, Crop::kBroccoli, 21); }
TEST(CropSimd, FallbacksGiveTheAvx2LabelsGreenBean) { ExpectSameOutput(sim::TofCrop::kGreenBean, Crop::kGreenBean, 22); }

}  // namespace
}  // namespace phenopod::crop
