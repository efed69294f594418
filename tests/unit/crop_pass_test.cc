// A small simulated row pass of each crop through segment crop's per-frame pipeline, scored
// against the simulator's ground truth with bounded figures (measured values in comments).
#include <gtest/gtest.h>

#include <map>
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
  for (size_t c = 0; c < scan.captures.size(); ++c) {
    const Frame frame = FrameFromCloud(ReadPcd(scan.captures[c].cloud), scan.captures[c].cloud, o);
    const Eigen::Matrix4d pose = CapturePose(scan, c);
    const FrameResult r = ProcessFrame(frame, crop, pose, o);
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
    Frame valid = frame;
    for (size_t i = 0; i < valid.size(); ++i) valid.valid[i] = r.labels[i] != 0;
    for (auto d : FindDetections(valid, r, pose, o)) {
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
  f.rows = MergeDetections(detections, crop == Crop::kBroccoli ? o.broccoli_merge_m : o.greenbean_merge_m);
  return f;
}

TEST(CropPass, Broccoli) {
  const PassFigures f = RunPass(sim::TofCrop::kBroccoli, Crop::kBroccoli, 11, 0.92);
  std::printf("broccoli: precision %.1f recall %.1f plants %d detected %.1f%% rows %zu\n", f.precision, f.recall, f.instances,
              f.instance_rate, f.rows.size());
  // Measured (seed 11): precision 95.6, recall 82.1, 3 of 3 plants, 4 rows.
  EXPECT_EQ(f.instances, 3);
  EXPECT_GE(f.precision, 90.0);
  EXPECT_GE(f.recall, 70.0);
  EXPECT_GE(f.instance_rate, 99.0);
  EXPECT_GE(f.rows.size(), 3u);
  EXPECT_LE(f.rows.size(), 5u);
}

TEST(CropPass, GreenBean) {
  const PassFigures f = RunPass(sim::TofCrop::kGreenBean, Crop::kGreenBean, 12, 0.4);
  std::printf("greenbean: precision %.1f recall %.1f leaves %d detected %.1f%%\n", f.precision, f.recall, f.instances, f.instance_rate);
  // Measured (seed 12): precision 96.7, recall 77.8, 69 leaves, 75.4 % detected.
  EXPECT_GT(f.instances, 30);
  EXPECT_GE(f.precision, 90.0);
  EXPECT_GE(f.recall, 65.0);
  EXPECT_GE(f.instance_rate, 65.0);
}

}  // namespace
}  // namespace phenopod::crop
