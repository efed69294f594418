// `phenotype stem-width-evaluate`: the stage's tables against the simulator's ground truth.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/cli.h"
#include "phenopod/core/error.h"
#include "phenopod/core/stage.h"
#include "phenopod/phenotype/stem_width.h"
#include "phenopod/phenotype/stem_width_internal.h"

namespace phenopod {
namespace fs = std::filesystem;

namespace {

// Rows of a CSV as strings, with the header checked to start with `columns`.
std::vector<std::vector<std::string>> ReadCsv(const fs::path& file, const std::vector<std::string>& columns) {
  std::ifstream in(file);
  if (!in) throw InputError(file, "cannot open the file");
  std::string line;
  if (!std::getline(in, line)) throw InputError(file, "empty file");
  std::vector<std::string> header;
  {
    std::stringstream s(line);
    for (std::string f; std::getline(s, f, ',');) header.push_back(f);
  }
  if (header != columns) {
    std::string want;
    for (const auto& c : columns) want += (want.empty() ? "" : ",") + c;
    throw InputError(file, "line 1: expected the header '" + want + "', found '" + line + "'");
  }
  std::vector<std::vector<std::string>> rows;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    std::vector<std::string> row;
    std::stringstream s(line);
    for (std::string f; std::getline(s, f, ',');) row.push_back(f);
    if (!line.empty() && line.back() == ',') row.push_back("");
    if (row.size() != columns.size()) throw InputError(file, "a row with " + std::to_string(row.size()) + " fields: '" + line + "'");
    rows.push_back(row);
  }
  return rows;
}

double Parse(const std::string& s) { return s.empty() ? std::nan("") : std::stod(s); }

double Match(double estimate, double truth) { return 100 * (1 - std::abs(estimate - truth) / truth); }

}  // namespace

StemWidthEvaluation EvaluateStemWidth(const fs::path& gt_dir, const fs::path& work) {
  const fs::path out = work / "phenotype" / "stem_width";
  RequireCompleteStage(work / "phenotype", "stem_width");
  const Json truth = ReadJsonArtefact(gt_dir / "stem_width.json", "phenopod.gt_stem_width", 1);
  struct GtStem {
    double x, width;
    bool visible;
    int matches = 0;
  };
  std::vector<GtStem> gt;
  for (const auto& r : ReadCsv(gt_dir / "stems.csv", {"stem", "x_m", "width_mm", "visible", "visible_frames"}))
    gt.push_back({Parse(r[1]), Parse(r[2]), r[3] == "1"});
  const auto distance = stemwidth::ReadNumericCsv(gt_dir / "distance.csv", {"t_s", "camera_to_row_m", "camera_x_m", "speed_mps"});
  if (distance.empty()) throw InputError(gt_dir / "distance.csv", "no rows");
  struct Found {
    double x, flow, lidar;
    int gt = -1;
  };
  std::vector<Found> found;
  for (const auto& r : ReadCsv(out / "stems.csv", {"scan_id", "plot", "stem", "x_m", "frames", "width_flow_mm", "width_lidar_mm"}))
    found.push_back({Parse(r[3]), Parse(r[5]), Parse(r[6])});
  const auto plot = ReadCsv(out / "plot_stem_width.csv", {"scan_id", "plot", "stems", "width_flow_mean_mm", "width_flow_sd_mm",
                                                          "width_lidar_mean_mm", "width_lidar_sd_mm"});
  if (plot.size() != 1) throw InputError(out / "plot_stem_width.csv", "expected one plot row, found " + std::to_string(plot.size()));

  // Positions are relative to the camera at the first frame and come from integrated encoder
  // speed, which slips: map them onto the world by offset and scale, refined on matches.
  double offset = distance.front()[2], scale = 1;
  std::vector<double> local(found.size(), 0.0);  // slip between spikes: a local correction
  auto match = [&](double tolerance) {
    for (auto& g : gt) g.matches = 0;
    std::vector<std::pair<double, std::pair<size_t, size_t>>> pairs;
    for (size_t f = 0; f < found.size(); ++f) {
      found[f].gt = -1;
      for (size_t g = 0; g < gt.size(); ++g) {
        const double d = std::abs(offset + scale * found[f].x + local[f] - gt[g].x);
        if (d < tolerance) pairs.push_back({d, {f, g}});
      }
    }
    std::sort(pairs.begin(), pairs.end());
    for (const auto& [d, fg] : pairs)
      if (found[fg.first].gt < 0 && gt[fg.second].matches == 0) {
        found[fg.first].gt = static_cast<int>(fg.second);
        gt[fg.second].matches = 1;
      }
  };
  // The reported travel can be off in scale by a per cent or two (encoder slip, the visual
  // scale), 3-6 cm at the end of a 3 m plot, more than a match tolerance and about a stem
  // spacing: started from scale 1, the matching below went wrong on one tuning plot when the
  // travel was 1.3 % short (half of its stems "false"). So first the scale (within +-5 %) and
  // offset under which most stems lie within 1.5 cm of a true stem.
  {
    int best = -1;
    double best_scale = 1, best_offset = offset;
    for (double s = 0.95; s <= 1.05 + 1e-9; s += 0.001) {
      // Offset: the median nearest-stem residual (within 4 cm) at this scale, twice.
      double o = offset;
      for (int pass = 0; pass < 2; ++pass) {
        std::vector<double> r;
        for (const auto& f : found) {
          double nearest = 1e9;
          for (const auto& g : gt)
            if (std::abs(g.x - (o + s * f.x)) < std::abs(nearest)) nearest = g.x - (o + s * f.x);
          if (std::abs(nearest) < 0.04) r.push_back(nearest);
        }
        if (!r.empty()) o += stemwidth::Median(std::move(r));
      }
      int n = 0;
      for (const auto& f : found)
        for (const auto& g : gt)
          if (std::abs(g.x - (o + s * f.x)) < 0.015) {
            ++n;
            break;
          }
      if (n > best) {
        best = n;
        best_scale = s;
        best_offset = o;
      }
    }
    scale = best_scale;
    offset = best_offset;
  }
  for (const double tolerance : {0.04, 0.025, 0.015}) {
    match(tolerance);
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    int n = 0;
    for (const auto& f : found)
      if (f.gt >= 0) {
        const double y = gt[static_cast<size_t>(f.gt)].x;
        sx += f.x; sy += y; sxx += f.x * f.x; sxy += f.x * y; ++n;
      }
    if (n >= 3 && n * sxx - sx * sx > 1e-9) {
      scale = (n * sxy - sx * sy) / (n * sxx - sx * sx);
      offset = (sy - scale * sx) / n;
    }
  }
  // Encoder slip spikes shift positions locally by a centimetre or two, more than the match
  // tolerance: correct each detection by the median residual of the matches within 0.4 m.
  for (int pass = 0; pass < 2; ++pass) {
    match(pass == 0 ? 0.025 : 0.015);
    std::vector<double> next(found.size(), 0.0);
    for (size_t f = 0; f < found.size(); ++f) {
      std::vector<double> r;
      for (const auto& m : found)
        if (m.gt >= 0 && std::abs(m.x - found[f].x) < 0.4)
          r.push_back(gt[static_cast<size_t>(m.gt)].x - (offset + scale * m.x));
      if (r.size() >= 3) next[f] = stemwidth::Median(std::move(r));
    }
    local = next;
  }
  match(0.015);
  // A detection left over next to a stem another detection already has is a double count.
  int doubles = 0, false_positives = 0;
  StemWidthEvaluation e;
  for (const auto& f : found) {
    const size_t i = static_cast<size_t>(&f - found.data());
    const double world = offset + scale * f.x + local[i];
    e.found_world_x.push_back(world);
    if (f.gt >= 0) {
      e.found_gt.push_back(f.gt + 1);
      e.found_class.push_back("match");
      continue;
    }
    int near = 0;
    for (size_t g = 0; g < gt.size(); ++g)
      if (gt[g].matches > 0 && std::abs(world - gt[g].x) < 0.02) near = static_cast<int>(g) + 1;
    (near ? doubles : false_positives) += 1;
    e.found_gt.push_back(near);
    e.found_class.push_back(near ? "double" : "false");
  }
  int visible = 0, visible_found = 0, found_all = 0;
  double err_flow = 0, err_lidar = 0, rel_flow = 0, rel_lidar = 0;
  int n_err = 0;
  for (const auto& g : gt) {
    visible += g.visible;
    visible_found += g.visible && g.matches > 0;
    found_all += g.matches > 0;
  }
  for (const auto& f : found) {
    if (f.gt < 0 || std::isnan(f.flow) || std::isnan(f.lidar)) continue;
    const double w = gt[static_cast<size_t>(f.gt)].width;
    err_flow += std::abs(f.flow - w);
    err_lidar += std::abs(f.lidar - w);
    rel_flow += std::abs(f.flow - w) / w;
    rel_lidar += std::abs(f.lidar - w) / w;
    ++n_err;
  }
  const double truth_mean = truth.at("width_mean_mm").get<double>();
  const double flow_mean = Parse(plot[0][3]), lidar_mean = Parse(plot[0][5]);
  e.figures = {{"plot", truth.value("plot", "")},
               {"gt_width_mean_mm", truth_mean},
               {"width_flow_mean_mm", flow_mean},
               {"width_lidar_mean_mm", lidar_mean},
               {"plot_mean_match_flow_pct", Match(flow_mean, truth_mean)},
               {"plot_mean_match_lidar_pct", Match(lidar_mean, truth_mean)},
               {"stems_present", gt.size()},
               {"stems_visible", visible},
               {"stems_reported", found.size()},
               {"visible_found", visible_found},
               {"visible_found_pct", visible ? 100.0 * visible_found / visible : 0.0},
               {"stems_found", found_all},
               {"double_counts", doubles},
               {"false_positives", false_positives},
               {"stem_abs_error_flow_mm", n_err ? err_flow / n_err : std::nan("")},
               {"stem_abs_error_lidar_mm", n_err ? err_lidar / n_err : std::nan("")},
               {"stem_rel_error_flow_pct", n_err ? 100 * rel_flow / n_err : std::nan("")},
               {"stem_rel_error_lidar_pct", n_err ? 100 * rel_lidar / n_err : std::nan("")},
               {"position_scale", scale}};
  return e;
}

int StemWidthEvaluateMain(int argc, char** argv) {
  return RunTool("phenotype stem-width-evaluate", [&](CLI::App& app) {
    app.description("WORK/phenotype/stem_width/ against SCAN/gt/ (simulated ground truth); prints JSON figures");
    std::string gt, work, out;
    app.add_option("--gt", gt, "the scan's gt/ folder (stems.csv, stem_width.json, distance.csv)")->required();
    app.add_option("--in", work, "work folder holding a completed stem-width stage")->required();
    std::string details;
    app.add_option("--out", out, "also write the figures to this JSON file");
    app.add_option("--details", details, "also write, per reported stem, its ground-truth stem and class (CSV)");
    app.parse(argc, argv);
    const auto e = EvaluateStemWidth(gt, work);
    if (!out.empty()) WriteJsonAtomic(out, e.figures);
    if (!details.empty()) {
      std::string csv = "stem,gt_stem,class,world_x_m\n";
      for (size_t i = 0; i < e.found_gt.size(); ++i) {
        char x[32];
        std::snprintf(x, sizeof x, "%.4f", e.found_world_x[i]);
        csv += std::to_string(i + 1) + "," + std::to_string(e.found_gt[i]) + "," + e.found_class[i] + "," + x + "\n";
      }
      WriteFileAtomic(details, csv);
    }
    std::printf("%s\n", e.figures.dump(2).c_str());
    return 0;
  });
}

}  // namespace phenopod
