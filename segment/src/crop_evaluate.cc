// `segment crop-evaluate`: the paper's measures against a simulated scan's gt/, for our labels
// and for the Otsu-on-amplitude baseline the paper reports as failing (section "Percentile
// Index of Amplitude Image").
#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include <spdlog/spdlog.h>

#include "phenopod/core/error.h"
#include "phenopod/core/json_io.h"

#include "phenopod/segment/crop_stage.h"

namespace phenopod::crop {
namespace fs = std::filesystem;

namespace {

cv::Mat ReadPng(const fs::path& p, int type) {
  cv::Mat m = cv::imread(p.string(), cv::IMREAD_UNCHANGED);
  if (m.empty()) throw InputError(p, "missing or not a PNG");
  if (m.type() != type) throw InputError(p, "unexpected image type " + std::to_string(m.type()));
  return m;
}

struct Tally {
  // pixels
  double tp = 0, fp = 0, fn = 0, weed_tp = 0, weed_fp = 0, weed_fn = 0;
  // plant-frame (broccoli) or leaf-frame (green bean) pairs
  int counted = 0, recognised = 0;
  std::map<int, std::vector<std::pair<int, bool>>> plant_views;  // plant -> (pixels, recognised)
  int frames = 0, frames_with_false = 0, components = 0, false_components = 0;
};

double Pct(double a, double b) { return b > 0 ? 100.0 * a / b : 0.0; }

void Score(const cv::Mat& pred, const cv::Mat& gt_labels, const cv::Mat& gt_inst, bool leaves,
           const std::map<int, int>& best_view, const EvaluateRequest& q, double min_detection_px, Tally* t,
           const char* method) {
  const int n = pred.rows * pred.cols;
  const uint8_t* p = pred.ptr<uint8_t>(0);
  const uint8_t* g = gt_labels.ptr<uint8_t>(0);
  const uint16_t* id = gt_inst.ptr<uint16_t>(0);
  std::map<int, std::pair<int, int>> inst;  // id -> (pixels, crop-labelled)
  for (int i = 0; i < n; ++i) {
    const bool pc = p[i] == 6, gc = g[i] == 6;
    t->tp += pc && gc;
    t->fp += pc && !gc;
    t->fn += !pc && gc;
    const bool pw = p[i] == 5, gw = g[i] == 5;
    t->weed_tp += pw && gw;
    t->weed_fp += pw && !gw;
    t->weed_fn += !pw && gw;
    if (id[i]) {
      auto& e = inst[id[i]];
      ++e.first;
      e.second += pc;
    }
  }
  for (const auto& kv : inst) {
    const int pixels = kv.second.first;
    const bool ok = kv.second.second >= q.covered_fraction * pixels;
    if (leaves) {
      if (pixels < q.min_leaf_px) continue;
      ++t->counted;
      t->recognised += ok;
    } else {
      const auto b = best_view.find(kv.first);
      if (b == best_view.end() || pixels < q.visible_fraction * b->second) continue;
      ++t->counted;
      t->recognised += ok;
      t->plant_views[kv.first].emplace_back(pixels, ok);
    }
  }
  // False detections: predicted crop components that are mostly not crop.
  cv::Mat mask = pred == 6, labels, stats, centroids;
  const int count = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  std::vector<int> on_crop(static_cast<size_t>(count), 0);
  const int32_t* lab = labels.ptr<int32_t>(0);
  for (int i = 0; i < n; ++i)
    if (lab[i] > 0 && g[i] == 6) ++on_crop[static_cast<size_t>(lab[i])];
  bool any_false = false;
  for (int c = 1; c < count; ++c) {
    const int area = stats.at<int>(c, cv::CC_STAT_AREA);
    if (area < min_detection_px) continue;
    ++t->components;
    if (on_crop[static_cast<size_t>(c)] < 0.5 * area) {
      spdlog::debug("{} false detection: frame {} component at ({:.0f}, {:.0f}), {} px, {:.0f} % on crop", method, t->frames,
                    centroids.at<double>(c, 0), centroids.at<double>(c, 1), area, 100.0 * on_crop[static_cast<size_t>(c)] / area);
      ++t->false_components;
      any_false = true;
    }
  }
  ++t->frames;
  t->frames_with_false += any_false;
}

Json Figures(const Tally& t, bool leaves) {
  Json j;
  const double prec = Pct(t.tp, t.tp + t.fp), rec = Pct(t.tp, t.tp + t.fn);
  j["pixel_precision_pct"] = prec;
  j["pixel_recall_pct"] = rec;
  j["pixel_f1_pct"] = prec + rec > 0 ? 2 * prec * rec / (prec + rec) : 0.0;
  j["pixel_iou_pct"] = Pct(t.tp, t.tp + t.fp + t.fn);
  const double wp = Pct(t.weed_tp, t.weed_tp + t.weed_fp), wr = Pct(t.weed_tp, t.weed_tp + t.weed_fn);
  j["weed_pixel_precision_pct"] = wp;
  j["weed_pixel_recall_pct"] = wr;
  j["false_detection_frames_pct"] = Pct(t.frames_with_false, t.frames);
  j["false_component_pct"] = Pct(t.false_components, t.components);
  j["frames"] = t.frames;
  if (leaves) {
    j["leaf_detection_pct"] = Pct(t.recognised, t.counted);
    j["leaves_counted"] = t.counted;
  } else {
    j["per_frame_recognition_pct"] = Pct(t.recognised, t.counted);
    j["plant_frames_counted"] = t.counted;
    int plants = 0, detected = 0;
    for (auto views : t.plant_views) {
      // The three best views of the plant (most visible pixels), as the paper's three images.
      std::sort(views.second.begin(), views.second.end(), [](auto& a, auto& b) { return a.first > b.first; });
      bool any = false;
      for (size_t k = 0; k < std::min<size_t>(3, views.second.size()); ++k) any |= views.second[k].second;
      ++plants;
      detected += any;
    }
    j["three_frame_detection_pct"] = Pct(detected, plants);
    j["plants"] = plants;
  }
  return j;
}

}  // namespace

Json EvaluateCrop(const EvaluateRequest& q, const CropOptions& o) {
  const fs::path cdir = q.work / "segment" / "crop";
  if (!fs::exists(cdir / "crop.json")) throw InputError(cdir / "crop.json", "missing: segment crop has not completed");
  const Json truth = ReadJsonArtefact(q.gt / "crops.json", "phenopod.gt_crops", 1);
  const std::string crop_name = truth.value("crop", std::string());
  const bool leaves = truth.value("instances", std::string()) == "leaves";
  // Frames the stage processed.
  std::vector<std::string> frames;
  {
    std::ifstream in(cdir / "frames.csv");
    if (!in) throw InputError(cdir / "frames.csv", "missing");
    std::string line;
    std::getline(in, line);
    while (std::getline(in, line)) {
      const auto c1 = line.find(','), c2 = line.find(',', c1 + 1);
      if (line.substr(c1 + 1, c2 - c1 - 1) == "ok") frames.push_back(line.substr(0, c1));
    }
  }
  if (frames.empty()) throw InputError(cdir / "frames.csv", "no processed frame to evaluate");
  // Each plant's best view (most visible pixels in any frame), for "visible in this frame".
  std::map<int, int> best;
  std::vector<cv::Mat> gl, gi;
  for (const auto& id : frames) {
    gl.push_back(ReadPng(q.gt / (id + ".labels.png"), CV_8U));
    gi.push_back(ReadPng(q.gt / (id + ".instances.png"), CV_16U));
    std::map<int, int> count;
    const uint16_t* p = gi.back().ptr<uint16_t>(0);
    for (int i = 0; i < gi.back().rows * gi.back().cols; ++i)
      if (p[i]) ++count[p[i]];
    for (const auto& kv : count) best[kv.first] = std::max(best[kv.first], kv.second);
  }
  Tally ours, otsu;
  for (size_t k = 0; k < frames.size(); ++k) {
    const cv::Mat pred = ReadPng(cdir / (frames[k] + ".labels.png"), CV_8U);
    Score(pred, gl[k], gi[k], leaves, best, q, o.min_detection_px, &ours, "ours");
    // Otsu on the 8-bit amplitude of the valid pixels (after the initial noise filter).
    const Frame fr = ReadFrame(q.work / "reconstruct" / "frames" / (frames[k] + ".pcd"), o);
    std::vector<uint8_t> values;
    for (size_t i = 0; i < fr.size(); ++i)
      if (fr.valid[i]) values.push_back(static_cast<uint8_t>(std::lround(fr.amplitude[i])));
    cv::Mat row(1, static_cast<int>(values.size()), CV_8U, values.data()), dummy;
    const double t = cv::threshold(row, dummy, 0, 255, cv::THRESH_BINARY | cv::THRESH_OTSU);
    cv::Mat base(fr.height, fr.width, CV_8U, cv::Scalar(0));
    for (size_t i = 0; i < fr.size(); ++i)
      if (fr.valid[i]) base.data[i] = fr.amplitude[i] > t ? 6 : 3;
    Score(base, gl[k], gi[k], leaves, best, q, o.min_detection_px, &otsu, "otsu");
  }
  Json out = {{"crop", crop_name}, {"ours", Figures(ours, leaves)}, {"otsu", Figures(otsu, leaves)}};

  // crops.csv against the planted truth (broccoli: one row per plant expected).
  if (!leaves) {
    std::ifstream in(cdir / "crops.csv");
    std::string line;
    std::getline(in, line);
    std::vector<std::array<double, 4>> rows;  // x, y, area_cm2, height_cm
    while (std::getline(in, line)) {
      std::vector<std::string> c;
      std::stringstream ss(line);
      std::string cell;
      while (std::getline(ss, cell, ',')) c.push_back(cell);
      if (c.size() == 8) rows.push_back({std::stod(c[3]), std::stod(c[4]), std::stod(c[6]), std::stod(c[7])});
    }
    std::vector<bool> used(rows.size(), false);
    int matched = 0, plants = 0;
    double dx = 0, area_ratio = 0, dh = 0;
    for (const auto& p : truth["plants"]) {
      ++plants;
      const double x = p["x_m"], y = p["y_m"];
      int best_k = -1;
      double best_d = 0.15;
      for (size_t k = 0; k < rows.size(); ++k) {
        const double d = std::hypot(rows[k][0] - x, rows[k][1] - y);
        if (!used[k] && d < best_d) best_d = d, best_k = static_cast<int>(k);
      }
      if (best_k < 0) continue;
      used[static_cast<size_t>(best_k)] = true;
      ++matched;
      dx += best_d;
      area_ratio += rows[static_cast<size_t>(best_k)][2] / (p["canopy_area_m2"].get<double>() * 1e4);
      dh += std::abs(rows[static_cast<size_t>(best_k)][3] - p["height_m"].get<double>() * 100);
    }
    out["table"] = {{"plants", plants}, {"rows", rows.size()}, {"matched", matched},
                    {"false_rows", static_cast<int>(rows.size()) - matched},
                    {"mean_position_error_cm", matched ? 100 * dx / matched : 0.0},
                    {"mean_area_ratio", matched ? area_ratio / matched : 0.0},
                    {"mean_height_error_cm", matched ? dh / matched : 0.0}};
  }

  const Json& a = out["ours"];
  const Json& b = out["otsu"];
  auto line = [&](const char* name, const char* key, const char* paper) {
    std::printf("  %-40s %8.1f %8.1f   %s\n", name, a[key].get<double>(), b[key].get<double>(), paper);
  };
  std::printf("crop-evaluate %s: %zu frames\n  %-40s %8s %8s   %s\n", crop_name.c_str(), frames.size(), "measure", "ours", "otsu", "paper");
  if (leaves) {
    line("leaf detection rate (%)", "leaf_detection_pct", "91.2");
  } else {
    line("recognition rate per frame (%)", "per_frame_recognition_pct", "84.3-88.0");
    line("detected in >=1 of its 3 best frames (%)", "three_frame_detection_pct", "88.3-92.7");
  }
  line("frames with a false detection (%)", "false_detection_frames_pct", leaves ? "0" : "0.65-1.45");
  line("false crop components (%)", "false_component_pct", "-");
  line("crop pixel precision (%)", "pixel_precision_pct", "-");
  line("crop pixel recall (%)", "pixel_recall_pct", "-");
  line("crop pixel F1 (%)", "pixel_f1_pct", "-");
  line("crop pixel IoU (%)", "pixel_iou_pct", "-");
  line("weed pixel precision (%)", "weed_pixel_precision_pct", "-");
  line("weed pixel recall (%)", "weed_pixel_recall_pct", "-");
  if (out.contains("table")) {
    const Json& t = out["table"];
    std::printf("  crops.csv: %d of %d plants matched within 15 cm, %d extra rows; position error %.1f cm, area ratio %.2f, height error %.1f cm\n",
                t["matched"].get<int>(), t["plants"].get<int>(), t["false_rows"].get<int>(), t["mean_position_error_cm"].get<double>(),
                t["mean_area_ratio"].get<double>(), t["mean_height_error_cm"].get<double>());
  }
  if (!q.json_out.empty()) WriteJsonAtomic(q.json_out, out);
  return out;
}

}  // namespace phenopod::crop
