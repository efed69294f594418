// A small simulated row pass of each crop through segment crop's per-frame pipeline, scored
// against the simulator's ground truth with bounded figures (measured values in comments).
#include <gtest/gtest.h>

#include <map>
#include <opencv2/imgproc.hpp>
#include <opencv2/imgcodecs.hpp>

#include "phenopod/core/pcd.h"
#include "phenopod/core/scan.h"
#include "phenopod/segment/crop_stage.h"
#include "phenopod/simulate/tof.h"
#include "unit/test_support.h"

namespace phenopod::crop {
namespace {

struct PassFigures {
  double precision = 0, recall = 0;   // crop pixels, %
  double instance_rate = 0;           // plants (broccoli) or leaves (green bean) >= 50 % crop, %
  int instances = 0;
  double false_frame_pct = 0;         // frames with a false detection, %
  std::vector<PlantRow> rows;
};

PassFigures RunPass(sim::TofCrop sim_crop, Crop crop, uint64_t seed, double row_length_m) {
  test::TempDir dir;
  sim::TofSimOptions so;
  so.row_length_m = row_length_m;
  so.frame_interval_s = 1.0;  // 0.2 m between frames keeps the test short
  sim::ScanIdentity id;
  id.scan_id = "test-tof";
  sim::WriteTofScan(so, sim_crop, seed, id, dir.path() / "scan", false);
  const Scan scan = LoadScan(dir.path() / "scan");
  CropOptions o;
  double tp = 0, fp = 0, fn = 0;
  std::map<int, std::pair<int, int>> best;  // instance -> (pixels, crop pixels) in its best view
  std::vector<Detection> detections;
  std::vector<Frame> frames(scan.captures.size());
  std::vector<FrameResult> results(scan.captures.size());
  std::vector<PassFrame> pass;
  for (size_t c = 0; c < scan.captures.size(); ++c) {
    frames[c] = FrameFromCloud(ReadPcd(scan.captures[c].cloud), scan.captures[c].cloud, o);
    results[c] = ProcessFrame(frames[c], crop, CapturePose(scan, c), o);
    for (size_t i = 0; i < frames[c].size(); ++i) frames[c].valid[i] = results[c].labels[i] != 0;
    pass.push_back({&frames[c], &results[c], CapturePose(scan, c)});
  }
  // Across frames, with the rig's pinhole (the stage's default path).
  const auto& params = *scan.rig->cameras.at(0).params;
  ConfirmAcrossFrames(pass, crop, {params[0], params[1], params[2], params[3]}, o);
  int false_frames = 0;
  for (size_t c = 0; c < scan.captures.size(); ++c) {
    const Frame& frame = frames[c];
    const FrameResult& r = results[c];
    const cv::Mat gl = cv::imread((dir.path() / "scan/gt" / (scan.captures[c].id + ".labels.png")).string(), cv::IMREAD_UNCHANGED);
    const cv::Mat gi = cv::imread((dir.path() / "scan/gt" / (scan.captures[c].id + ".instances.png")).string(), cv::IMREAD_UNCHANGED);
    std::map<int, std::pair<int, int>> view;
    for (size_t i = 0; i < r.labels.size(); ++i) {
      const bool pc = r.labels[i] == 6, gc = gl.data[i] == 6;
      tp += pc && gc;
      fp += pc && !gc;
      fn += !pc && gc;
      const int inst = reinterpret_cast<const uint16_t*>(gi.data)[i];
      if (inst) {
        ++view[inst].first;
        view[inst].second += pc;
      }
    }
    for (const auto& kv : view)
      if (kv.second.first > best[kv.first].first) best[kv.first] = kv.second;
    // A frame with a false detection: a crop component of min_detection_px or more that is
    // mostly not crop in the ground truth (crop-evaluate's rule).
    cv::Mat pred(frame.height, frame.width, CV_8U, const_cast<uint8_t*>(r.labels.data())), lab;
    const int count = cv::connectedComponents(pred == 6, lab, 8, CV_32S);
    std::vector<int> size(static_cast<size_t>(count), 0), on(static_cast<size_t>(count), 0);
    for (size_t i = 0; i < r.labels.size(); ++i) {
      const int l = lab.ptr<int32_t>(0)[i];
      ++size[static_cast<size_t>(l)];
      on[static_cast<size_t>(l)] += gl.data[i] == 6;
    }
    bool any = false;
    for (int l = 1; l < count; ++l)
      any |= size[static_cast<size_t>(l)] >= o.min_detection_px && on[static_cast<size_t>(l)] < 0.5 * size[static_cast<size_t>(l)];
    false_frames += any;
    for (auto d : FindDetections(frame, r, pass[c].pose, o)) {
      d.frame = static_cast<int>(c);
      detections.push_back(d);
    }
  }
  PassFigures f;
  f.precision = 100 * tp / std::max(1.0, tp + fp);
  f.recall = 100 * tp / std::max(1.0, tp + fn);
  int ok = 0;
  for (const auto& kv : best) {
    if (kv.second.first < 10) continue;
    ++f.instances;
    ok += kv.second.second >= 0.5 * kv.second.first;
  }
  f.instance_rate = 100.0 * ok / std::max(1, f.instances);
  f.false_frame_pct = 100.0 * false_frames / std::max<size_t>(1, scan.captures.size());
  f.rows = MergeDetections(detections, crop == Crop::kBroccoli ? o.broccoli_merge_m : o.greenbean_merge_m);
  return f;
}

TEST(CropPass, Broccoli) {
  const PassFigures f = RunPass(sim::TofCrop::kBroccoli, Crop::kBroccoli, 11, 0.92);
  std::printf("broccoli: precision %.1f recall %.1f plants %d detected %.1f%% rows %zu false frames %.1f%%\n", f.precision, f.recall, f.instances,
              f.instance_rate, f.rows.size(), f.false_frame_pct);
  // Measured (seed 11): precision 96.2, recall 82.1, 3 of 3 plants, 3 rows, 0 of 7 frames with a
  // false detection.
  EXPECT_EQ(f.instances, 3);
  EXPECT_LE(f.false_frame_pct, 15.0);  // at most one frame of seven
  EXPECT_GE(f.precision, 90.0);
  EXPECT_GE(f.recall, 70.0);
  EXPECT_GE(f.instance_rate, 99.0);
  EXPECT_GE(f.rows.size(), 3u);
  EXPECT_LE(f.rows.size(), 5u);
}

TEST(CropPass, GreenBean) {
  const PassFigures f = RunPass(sim::TofCrop::kGreenBean, Crop::kGreenBean, 12, 0.4);
  std::printf("greenbean: precision %.1f recall %.1f leaves %d detected %.1f%% false frames %.1f%%\n", f.precision, f.recall, f.instances, f.instance_rate, f.false_frame_pct);
  // Measured (seed 12): precision 96.9, recall 91.0, 69 leaves, 89.9 % detected, 0 of 4 frames
  // with a false detection (per-frame only, before the across-frame steps: 96.7, 77.8, 75.4 %,
  // 3 of 4).
  EXPECT_GT(f.instances, 30);
  EXPECT_GE(f.precision, 93.0);
  EXPECT_GE(f.recall, 85.0);
  EXPECT_GE(f.instance_rate, 85.0);
  EXPECT_LE(f.false_frame_pct, 25.0);  // at most one frame of four
}

}  // namespace
}  // namespace phenopod::crop
