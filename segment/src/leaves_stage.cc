// `segment leaves` and `segment leaves-evaluate`: frames in, instance PNGs, overlays and
// leaves.csv out (FORMATS.md), and the paper's Table 1 against ground truth.
#include <cmath>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/cli.h"
#include "phenopod/core/error.h"
#include "phenopod/core/json_io.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/pcd.h"
#include "phenopod/core/stage.h"
#include "phenopod/core/config_subtree.h"
#include "phenopod/segment/leaves.h"

namespace phenopod {
namespace fs = std::filesystem;

namespace {

struct FrameSource {
  std::string id;
  std::vector<fs::path> files;
  // Loads the frame; InputError naming the file when it cannot be used.
  std::function<LeafFrame()> load;
};

LeafFrame FromPcd(const std::string& id, const fs::path& path) {
  PcdReadOptions read;
  read.require_organized = true;
  const PcdCloud c = ReadPcd(path, read);
  for (const char* field : {"x", "y", "z", "red", "green", "blue"})
    if (!c.Has(field)) throw InputError(path, std::string("ingested RGB-D frame has no '") + field + "' field");
  LeafFrame f;
  f.id = id;
  f.width = static_cast<int>(c.width);
  f.height = static_cast<int>(c.height);
  const size_t n = c.size();
  f.x.resize(n), f.y.resize(n), f.z.resize(n), f.red.resize(n), f.green.resize(n), f.blue.resize(n);
  const auto &x = c.Field("x"), &y = c.Field("y"), &z = c.Field("z"), &r = c.Field("red"), &g = c.Field("green"), &b = c.Field("blue");
  size_t valid = 0;
  for (size_t i = 0; i < n; ++i) {
    f.x[i] = static_cast<float>(x[i]), f.y[i] = static_cast<float>(y[i]), f.z[i] = static_cast<float>(z[i]);
    f.red[i] = static_cast<uint8_t>(std::clamp(r[i], 0.0, 255.0));
    f.green[i] = static_cast<uint8_t>(std::clamp(g[i], 0.0, 255.0));
    f.blue[i] = static_cast<uint8_t>(std::clamp(b[i], 0.0, 255.0));
    valid += std::isfinite(z[i]) && z[i] > 0;
  }
  if (valid == 0) throw InputError(path, "no valid depth pixel in the frame");
  return f;
}

// Straight from a scan's colour and depth PNGs, each capture checked on its own so one bad frame
// does not stop the others (reconstruct's ingest refuses the whole scan).
LeafFrame FromPngs(const std::string& id, const fs::path& colour_path, const fs::path& depth_path, const Json& scale,
                   const std::vector<double>& params, const fs::path& scan_file) {
  if (!scale.is_number())
    throw InputError(scan_file, "capture '" + id + "': depth_scale is missing or not a number (metres per depth unit, e.g. 0.001)");
  const double s = scale.get<double>();
  if (!(s >= 1e-5 && s <= 0.01))
    throw InputError(scan_file, "capture '" + id + "': depth_scale " + scale.dump() + " is absurd (expected metres per unit in [1e-05, 0.01], e.g. 0.001)");
  const cv::Mat colour = cv::imread(colour_path.string(), cv::IMREAD_COLOR);
  if (colour.empty()) throw InputError(colour_path, "cannot decode the colour image");
  const cv::Mat depth = cv::imread(depth_path.string(), cv::IMREAD_UNCHANGED);
  if (depth.empty()) throw InputError(depth_path, "cannot decode the depth image");
  if (depth.depth() == CV_8U) throw InputError(depth_path, "depth is 8-bit; expected a 16-bit single-channel PNG (depth_scale metres per unit)");
  if (depth.type() != CV_16UC1) throw InputError(depth_path, "expected a 16-bit single-channel depth PNG, found OpenCV type " + std::to_string(depth.type()));
  if (depth.size() != colour.size())
    throw InputError(depth_path, "depth is " + std::to_string(depth.cols) + "x" + std::to_string(depth.rows) + " but the colour image " +
                                     colour_path.filename().string() + " is " + std::to_string(colour.cols) + "x" + std::to_string(colour.rows));
  LeafFrame f;
  f.id = id;
  f.width = depth.cols, f.height = depth.rows;
  const size_t n = static_cast<size_t>(f.width) * f.height;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  f.x.assign(n, nan), f.y.assign(n, nan), f.z.assign(n, nan), f.red.resize(n), f.green.resize(n), f.blue.resize(n);
  size_t valid = 0;
  for (int r = 0; r < f.height; ++r)
    for (int c = 0; c < f.width; ++c) {
      const size_t i = static_cast<size_t>(r) * f.width + c;
      const cv::Vec3b bgr = colour.at<cv::Vec3b>(r, c);
      f.blue[i] = bgr[0], f.green[i] = bgr[1], f.red[i] = bgr[2];
      const uint16_t d = depth.at<uint16_t>(r, c);
      if (!d) continue;
      const double z = d * s;
      f.z[i] = float(z), f.x[i] = float((c + 0.5 - params[2]) / params[0] * z), f.y[i] = float((r + 0.5 - params[3]) / params[1] * z);
      ++valid;
    }
  if (valid == 0) throw InputError(depth_path, "every depth pixel is 0 (no reading)");
  return f;
}

std::vector<FrameSource> ScanFrames(const fs::path& scan_arg) {
  const fs::path file = fs::is_directory(scan_arg) ? scan_arg / "scan.json" : scan_arg;
  const Json scan = ReadJsonFile(file);
  const fs::path folder = file.parent_path();
  if (scan.value("kind", "") != "rgbd") throw InputError(file, "expected kind \"rgbd\", found " + scan.value("kind", Json("nothing")).dump());
  const Json rig = ReadJsonFile(folder / scan.value("rig", "rig.json"));
  std::vector<double> params;
  try {
    params = rig.at("cameras").at(0).at("params").get<std::vector<double>>();
  } catch (const std::exception&) {
  }
  if (params.size() < 4) throw InputError(folder / scan.value("rig", "rig.json"), "the first camera needs params fx fy cx cy to back-project depth");
  std::vector<FrameSource> out;
  for (const Json& c : scan.at("captures")) {
    const std::string id = c.value("id", "");
    const fs::path colour = folder / c.value("color", ""), depth = folder / c.value("depth", "");
    const Json scale = c.contains("depth_scale") ? c["depth_scale"] : Json();
    out.push_back({id, {colour, depth}, [=]() { return FromPngs(id, colour, depth, scale, params, file); }});
  }
  return out;
}

std::vector<FrameSource> WorkFrames(const fs::path& work) {
  const Json marker = RequireCompleteStage(work, "reconstruct");
  std::vector<FrameSource> out;
  const Json frames = marker.value("figures", Json::object()).value("frames", Json::array());
  if (frames.empty())
    throw InputError(StageMarkerPath(work / "reconstruct", "reconstruct"), "lists no ingested frames (is this a kind: rgbd scan?)");
  for (const Json& fr : frames) {
    const std::string id = fr.value("capture", "");
    const fs::path path = work / "reconstruct" / "frames" / (id + ".pcd");
    out.push_back({id, {path}, [=]() { return FromPcd(id, path); }});
  }
  return out;
}

std::string ScanIdOf(const fs::path& work, const fs::path& scan) {
  try {
    if (!scan.empty()) return ReadJsonFile(fs::is_directory(scan) ? scan / "scan.json" : scan).value("scan_id", "");
    const Json marker = RequireCompleteStage(work, "reconstruct");
    for (const auto& item : marker.at("fingerprint").at("inputs").items())
      if (fs::path(item.key()).filename() == "scan.json") return ReadJsonFile(work / "reconstruct" / item.key()).value("scan_id", "");
  } catch (const std::exception&) {
  }
  return fs::absolute(work).lexically_normal().filename().string();
}

void WritePng(const fs::path& path, const cv::Mat& image) {
  std::vector<uchar> bytes;
  if (!cv::imencode(".png", image, bytes)) throw InternalError(path.string() + ": PNG encoding failed");
  WriteFileAtomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

cv::Mat Overlay(const LeafFrame& f, const LeafResult& r) {
  cv::Mat img(f.height, f.width, CV_8UC3);
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      const size_t i = static_cast<size_t>(y) * f.width + x;
      img.at<cv::Vec3b>(y, x) = cv::Vec3b(f.blue[i], f.green[i], f.red[i]);
    }
  for (const auto& L : r.leaves) {
    const cv::Scalar colour((L.id * 67) % 200 + 55, (L.id * 131) % 200 + 55, (L.id * 29) % 200 + 55);
    if (!L.contour.empty()) cv::polylines(img, std::vector<std::vector<cv::Point>>{L.contour}, true, colour, 1);
  }
  for (const auto& s : r.seeds) cv::circle(img, s, 2, cv::Scalar(0, 255, 0), 1);
  return img;
}

std::string Fmt(double v, int digits) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(digits);
  s << v;
  return s.str();
}

}  // namespace

int LeavesMain(int argc, char** argv) {
  return RunTool("segment leaves", [&](CLI::App& app) {
    app.description("Individual leaves of RGB-D frames (paper 002): WORK/reconstruct/frames -> WORK/segment/leaves/ (docs/leaves.md).");
    CommonOptions common;
    std::string work, scan;
    app.add_option("--in", work, "work folder (with a completed reconstruct ingest of an rgbd scan)")->required();
    app.add_option("--scan", scan, "read the frames straight from this rgbd scan's PNGs instead of WORK/reconstruct/frames");
    AddCommonOptions(app, common);
    app.footer(ConfigFooter<LeavesOptions>());
    app.parse(argc, argv);
    SetupLogging("segment", ParseLogLevel(common.log_level));
    const LeavesOptions options = LoadOptionsSubtree<LeavesOptions>("leaves", common.config_file, common.sets);
    const std::vector<FrameSource> sources = scan.empty() ? WorkFrames(work) : ScanFrames(scan);

    StageSpec spec;
    spec.name = "leaves";
    spec.out_dir = fs::path(work) / "segment" / "leaves";
    for (const auto& s : sources)
      for (const auto& file : s.files)
        if (fs::exists(file)) spec.inputs.push_back(file);
    spec.outputs = {"leaves.csv"};
    spec.config = OptionsJson(options);
    spec.command_line = CommandLine(argc, argv);
    spec.force = common.force;
    fs::create_directories(spec.out_dir);
    StageRun run(spec);
    if (!run.Prepare()) return 0;

    const std::string scan_id = ScanIdOf(work, scan);
    std::ostringstream csv;
    csv << "scan_id,frame,leaf,area_cm2,angle_deg,u_px,v_px,points,occluded\n";
    Json frames = Json::array(), failed = Json::array();
    LeafStepTimes total;
    int ok = 0;
    for (const auto& source : sources) {
      try {
        const LeafFrame frame = source.load();
        const LeafResult r = SegmentLeaves(frame, options);
        WritePng(run.Output(source.id + ".instances.png"), r.instances);
        WritePng(run.Output(source.id + ".overlay.png"), Overlay(frame, r));
        WritePng(run.Output(source.id + ".vegetation.png"), r.vegetation);
        for (const auto& L : r.leaves)
          csv << scan_id << ',' << source.id << ',' << L.id << ',' << (L.points >= 3 && std::isfinite(L.area_cm2) ? Fmt(L.area_cm2, 2) : "") << ','
              << (L.points >= 3 ? Fmt(L.angle_deg, 1) : "") << ',' << Fmt(L.u_px, 1) << ',' << Fmt(L.v_px, 1) << ',' << L.points << ','
              << (L.occluded ? 1 : 0) << '\n';
        spdlog::info("{}: {} leaves from {} centres of divergence in {:.1f} ms (mean shift {:.1f}, vegetation {:.1f}, GVF {:.1f}, CoD {:.1f}, snakes {:.1f}, measures {:.1f})",
                     source.id, r.leaves.size(), r.seeds.size(), r.times.total(), r.times.mean_shift_ms, r.times.vegetation_ms, r.times.gvf_ms,
                     r.times.cod_ms, r.times.snakes_ms, r.times.measure_ms);
        frames.push_back({{"capture", source.id}, {"leaves", r.leaves.size()}, {"seeds", r.seeds.size()}, {"ms", r.times.total()}});
        total.mean_shift_ms += r.times.mean_shift_ms, total.vegetation_ms += r.times.vegetation_ms, total.gvf_ms += r.times.gvf_ms;
        total.cod_ms += r.times.cod_ms, total.snakes_ms += r.times.snakes_ms, total.measure_ms += r.times.measure_ms;
        ++ok;
      } catch (const InputError& e) {
        spdlog::error("frame {} skipped: {}", source.id, e.what());
        failed.push_back({{"capture", source.id}, {"reason", e.what()}});
      }
    }
    if (ok == 0) throw InputError(spec.out_dir, "no frame could be segmented (" + std::to_string(failed.size()) + " failed; see the messages above)");
    WriteFileAtomic(run.Output("leaves.csv"), csv.str());
    const double k = 1.0 / ok;
    run.Complete({{"frames", frames}, {"failed_frames", failed},
                  {"mean_ms", {{"mean_shift", total.mean_shift_ms * k}, {"vegetation", total.vegetation_ms * k}, {"gvf", total.gvf_ms * k},
                               {"cod", total.cod_ms * k}, {"snakes", total.snakes_ms * k}, {"measure", total.measure_ms * k}}}});
    if (!failed.empty()) spdlog::warn("{} of {} frames failed and have no output; leaves.csv holds the others", failed.size(), sources.size());
    return 0;
  });
}

namespace {

struct CsvLeaf {
  double area = NAN, angle = NAN;
};

std::map<std::pair<std::string, int>, CsvLeaf> ReadLeavesCsv(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, "cannot open");
  std::string line;
  std::getline(in, line);
  std::map<std::pair<std::string, int>, CsvLeaf> out;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream s(line);
    std::string cell;
    while (std::getline(s, cell, ',')) cells.push_back(cell);
    if (cells.size() < 9) continue;
    CsvLeaf l;
    if (!cells[3].empty()) l.area = std::stod(cells[3]);
    if (!cells[4].empty()) l.angle = std::stod(cells[4]);
    out[{cells[1], std::stoi(cells[2])}] = l;
  }
  return out;
}

}  // namespace

int LeavesEvaluateMain(int argc, char** argv) {
  return RunTool("segment leaves-evaluate", [&](CLI::App& app) {
    app.description("Paper 002's Table 1 (segmentation rate, failure detection, unseparated occlusion, over-segmentation) plus leaf area and angle errors, against SCAN/gt.");
    CommonOptions common;
    std::string work, gt, json_out;
    int min_visible = 150;
    app.add_option("--in", work, "work folder with a completed `segment leaves`")->required();
    app.add_option("--gt", gt, "the scan's gt/ folder (<id>.instances.png, <id>.leaves.json)")->required();
    app.add_option("--min-visible-px", min_visible, "GT leaves with fewer visible pixels are not targets (the paper left small leaves out)")->capture_default_str();
    app.add_option("--json", json_out, "also write the figures to this JSON file");
    AddCommonOptions(app, common);
    app.parse(argc, argv);
    SetupLogging("segment", ParseLogLevel(common.log_level));
    const fs::path dir = fs::path(work) / "segment" / "leaves";
    const Json marker = RequireCompleteStage(fs::path(work) / "segment", "leaves");
    const auto predicted = ReadLeavesCsv(dir / "leaves.csv");

    // Counters: [class][category], class 0 single, 1 occluded; categories below.
    enum { kTargets, kSegmented, kFailure, kUnseparated, kOver, kOther, kCount };
    std::array<std::array<int, kCount>, 2> c{};
    std::vector<double> area_err_single, area_err_all, angle_err_single, angle_err_all;
    long long tp = 0, fp = 0, fnn = 0;
    for (const Json& fr : marker.at("figures").at("frames")) {
      const std::string id = fr.at("capture");
      const cv::Mat g = cv::imread((fs::path(gt) / (id + ".instances.png")).string(), cv::IMREAD_UNCHANGED);
      const cv::Mat p = cv::imread((dir / (id + ".instances.png")).string(), cv::IMREAD_UNCHANGED);
      if (g.empty() || g.type() != CV_16U) throw InputError(fs::path(gt) / (id + ".instances.png"), "missing or not a 16-bit PNG");
      if (p.empty() || p.size() != g.size()) throw InputError(dir / (id + ".instances.png"), "missing or not the size of the ground truth");
      const Json truth = ReadJsonFile(fs::path(gt) / (id + ".leaves.json"));
      std::map<std::pair<int, int>, int> overlap;
      std::map<int, int> gsize, psize;
      for (size_t i = 0; i < g.total(); ++i) {
        const int a = g.ptr<uint16_t>(0)[i], b = p.ptr<uint16_t>(0)[i];
        if (a) ++gsize[a];
        if (b) ++psize[b];
        if (a && b) ++overlap[{a, b}];
        tp += a && b, fp += !a && b, fnn += a && !b;
      }
      std::map<int, std::vector<std::pair<int, int>>> by_gt, by_pred;
      for (const auto& [k, v] : overlap) by_gt[k.first].push_back({k.second, v}), by_pred[k.second].push_back({k.first, v});
      for (const Json& L : truth.at("leaves")) {
        const int gid = L.at("id");
        const int gs = gsize[gid];
        if (gs < min_visible) continue;
        const int cls = L.at("overlapping").get<bool>() ? 1 : 0;
        ++c[cls][kTargets];
        int best = 0, best_ov = 0, covered = 0, pieces = 0;
        bool matched = false;
        for (const auto& [pid, ov] : by_gt[gid]) {
          covered += ov;
          if (ov > best_ov) best = pid, best_ov = ov;
          if (double(ov) / (gs + psize[pid] - ov) >= 0.5) matched = true, best = pid;
          if (ov >= 0.5 * psize[pid]) ++pieces;
        }
        if (matched) {
          ++c[cls][kSegmented];
          const auto it = predicted.find({id, best});
          if (it != predicted.end()) {
            const double true_area = L.at("area_m2").get<double>() * 1e4;
            if (std::isfinite(it->second.area)) {
              const double e = std::abs(it->second.area - true_area) / true_area;
              area_err_all.push_back(e);
              if (!L.at("occluded").get<bool>()) area_err_single.push_back(e);
            }
            if (std::isfinite(it->second.angle)) {
              const double e = std::abs(it->second.angle - L.at("angle_deg").get<double>());
              angle_err_all.push_back(e);
              if (!L.at("occluded").get<bool>()) angle_err_single.push_back(e);
            }
          }
        } else if (covered < 0.5 * gs) {
          ++c[cls][kFailure];
        } else {
          int other = 0;
          for (const auto& [g2, ov] : by_pred[best])
            if (g2 != gid) other += ov;
          if (best_ov >= 0.3 * gs && other >= 0.3 * psize[best]) ++c[cls][kUnseparated];
          else if (pieces >= 2 || best_ov < 0.5 * gs) ++c[cls][kOver];
          else ++c[cls][kOther];
        }
      }
    }
    auto pct = [](int a, int b) { return b ? 100.0 * a / b : 0.0; };
    auto stats = [](std::vector<double> v, double scale) {
      if (v.empty()) return Json{{"n", 0}};
      std::sort(v.begin(), v.end());
      double mean = 0;
      for (double x : v) mean += x;
      mean /= v.size();
      return Json{{"n", v.size()}, {"mean", mean * scale}, {"median", v[v.size() / 2] * scale}, {"p90", v[v.size() * 9 / 10] * scale}};
    };
    std::array<int, kCount> all{};
    for (int k = 0; k < kCount; ++k) all[k] = c[0][k] + c[1][k];
    const int total = all[kTargets];
    std::printf("Table 1 layout (paper 002 in brackets). Single = GT leaf overlapping no other; occluded = overlapping.\n");
    std::printf("%-16s %-20s %-22s %-22s %-22s %-22s\n", "", "Proportion", "Segmentation rate", "Failure detection", "Unseparated occl.", "Over-segmentation");
    const char* paper[3][5] = {{"24.05%", "92.10%", "5.26%", "N/A", "5.26%"},
                               {"75.95%", "86.67%", "0.83%", "3.33%", "8.33%"},
                               {"100%", "87.97%", "1.90%", "2.53%", "7.59%"}};
    Json table = Json::object();
    for (int row = 0; row < 3; ++row) {
      const std::array<int, kCount>& r = row < 2 ? c[row] : all;
      const char* name = row == 0 ? "Single leaves" : row == 1 ? "Occluded leaves" : "Overall";
      auto cell = [&](int k, const char* pap) {
        char buf[64];
        std::snprintf(buf, sizeof buf, "%6.2f%% (%d) [%s]", pct(r[k], r[kTargets]), r[k], pap);
        return std::string(buf);
      };
      char prop[64];
      std::snprintf(prop, sizeof prop, "%6.2f%% (%d) [%s]", pct(r[kTargets], total), r[kTargets], paper[row][0]);
      std::printf("%-16s %-20s %-22s %-22s %-22s %-22s\n", name, prop, cell(kSegmented, paper[row][1]).c_str(), cell(kFailure, paper[row][2]).c_str(),
                  cell(kUnseparated, paper[row][3]).c_str(), cell(kOver, paper[row][4]).c_str());
      table[row == 0 ? "single" : row == 1 ? "occluded" : "overall"] = {
          {"leaves", r[kTargets]}, {"segmentation_rate_pct", pct(r[kSegmented], r[kTargets])}, {"failure_pct", pct(r[kFailure], r[kTargets])},
          {"unseparated_pct", pct(r[kUnseparated], r[kTargets])}, {"over_segmented_pct", pct(r[kOver], r[kTargets])},
          {"other_pct", pct(r[kOther], r[kTargets])}};
    }
    const Json area_u = stats(area_err_single, 100), area_a = stats(area_err_all, 100);
    const Json angle_u = stats(angle_err_single, 1), angle_a = stats(angle_err_all, 1);
    const double precision = tp + fp ? double(tp) / (tp + fp) : 0, recall = tp + fnn ? double(tp) / (tp + fnn) : 0;
    std::printf("Other (matched nothing, not a failure, split or merge): %.2f%% (%d)\n", pct(all[kOther], total), all[kOther]);
    std::printf("Leaf pixels: precision %.3f, recall %.3f\n", precision, recall);
    std::printf("Leaf area relative error, unoccluded matched leaves: mean %.2f%%, median %.2f%% (n %d); all matched: mean %.2f%%\n",
                area_u.value("mean", 0.0), area_u.value("median", 0.0), area_u.value("n", 0), area_a.value("mean", 0.0));
    std::printf("Leaf angle error, unoccluded matched leaves: mean %.2f deg, median %.2f deg (n %d); all matched: mean %.2f deg\n",
                angle_u.value("mean", 0.0), angle_u.value("median", 0.0), angle_u.value("n", 0), angle_a.value("mean", 0.0));
    if (!json_out.empty())
      WriteJsonAtomic(json_out, {{"format", "phenopod.leaves_evaluation"}, {"version", 1}, {"table", table},
                                 {"leaf_pixels", {{"precision", precision}, {"recall", recall}}},
                                 {"area_rel_error_pct", {{"unoccluded", area_u}, {"all", area_a}}},
                                 {"angle_error_deg", {{"unoccluded", angle_u}, {"all", angle_a}}}});
    return 0;
  });
}

}  // namespace phenopod
