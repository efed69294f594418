#include "phenopod/phenotype/evaluate.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <random>

#include "phenopod/core/error.h"
#include "phenopod/core/labels.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/stage.h"

namespace phenopod {
namespace fs = std::filesystem;

std::vector<int> HungarianAssign(const std::vector<std::vector<double>>& cost) {
  const int rows = static_cast<int>(cost.size());
  const int cols = rows ? static_cast<int>(cost[0].size()) : 0;
  const int n = std::max(rows, cols);
  std::vector<int> result(static_cast<size_t>(rows), -1);
  if (n == 0) return result;
  constexpr double kPad = 0;
  auto a = [&](int i, int j) { return (i < rows && j < cols) ? cost[static_cast<size_t>(i)][static_cast<size_t>(j)] : kPad; };
  // Potentials form (e-maxx), 1-based.
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> u(static_cast<size_t>(n + 1)), v(static_cast<size_t>(n + 1));
  std::vector<int> p(static_cast<size_t>(n + 1)), way(static_cast<size_t>(n + 1));
  for (int i = 1; i <= n; ++i) {
    p[0] = i;
    int j0 = 0;
    std::vector<double> minv(static_cast<size_t>(n + 1), inf);
    std::vector<bool> used(static_cast<size_t>(n + 1), false);
    do {
      used[static_cast<size_t>(j0)] = true;
      const int i0 = p[static_cast<size_t>(j0)];
      double delta = inf;
      int j1 = 0;
      for (int j = 1; j <= n; ++j) {
        if (used[static_cast<size_t>(j)]) continue;
        const double cur = a(i0 - 1, j - 1) - u[static_cast<size_t>(i0)] - v[static_cast<size_t>(j)];
        if (cur < minv[static_cast<size_t>(j)]) {
          minv[static_cast<size_t>(j)] = cur;
          way[static_cast<size_t>(j)] = j0;
        }
        if (minv[static_cast<size_t>(j)] < delta) {
          delta = minv[static_cast<size_t>(j)];
          j1 = j;
        }
      }
      for (int j = 0; j <= n; ++j) {
        if (used[static_cast<size_t>(j)]) {
          u[static_cast<size_t>(p[static_cast<size_t>(j)])] += delta;
          v[static_cast<size_t>(j)] -= delta;
        } else {
          minv[static_cast<size_t>(j)] -= delta;
        }
      }
      j0 = j1;
    } while (p[static_cast<size_t>(j0)] != 0);
    do {
      const int j1 = way[static_cast<size_t>(j0)];
      p[static_cast<size_t>(j0)] = p[static_cast<size_t>(j1)];
      j0 = j1;
    } while (j0);
  }
  for (int j = 1; j <= n; ++j) {
    const int i = p[static_cast<size_t>(j)] - 1;
    if (i >= 0 && i < rows && j - 1 < cols) result[static_cast<size_t>(i)] = j - 1;
  }
  return result;
}

namespace {

std::optional<double> Get(const Json& j, const char* key) {
  if (!j.contains(key) || !j[key].is_number()) return std::nullopt;
  return j[key].get<double>();
}

struct ErrorStats {
  std::vector<double> e, rel;
  void Add(double pred, double truth, bool circular_deg = false) {
    double d = pred - truth;
    if (circular_deg) d = std::remainder(d, 360.0);
    e.push_back(d);
    rel.push_back(truth != 0 ? std::abs(d) / std::abs(truth) : 0.0);
  }
  Json ToJson() const {
    if (e.empty()) return {{"n", 0}};
    double mae = 0, bias = 0, rel_mean = 0, rel_max = 0;
    for (size_t i = 0; i < e.size(); ++i) {
      mae += std::abs(e[i]);
      bias += e[i];
      rel_mean += rel[i];
      rel_max = std::max(rel_max, rel[i]);
    }
    const double n = static_cast<double>(e.size());
    return {{"n", e.size()}, {"mae", mae / n}, {"bias", bias / n}, {"rel_error_mean", rel_mean / n}, {"rel_error_max", rel_max}};
  }
};

}  // namespace

Json EvaluatePhenotype(const fs::path& work, const fs::path& gt_folder, double gate_m) {
  RequireCompleteStage(work, "phenotype");
  const fs::path pred_file = work / "phenotype" / "phytomers.json";
  const Json pred = ReadJsonArtefact(pred_file, "phenopod.phytomers", 1);
  const fs::path gt_file = gt_folder / "plant.json";
  const Json gt = ReadJsonArtefact(gt_file, "phenopod.gt_plant", 1);
  const Json& gp = gt.at("phytomers");
  const Json& pp = pred.at("phytomers");

  std::vector<std::vector<double>> cost(gp.size(), std::vector<double>(pp.size(), 0.0));
  const double big = 1e3;
  for (size_t i = 0; i < gp.size(); ++i)
    for (size_t j = 0; j < pp.size(); ++j) {
      const auto zg = Get(gp[i], "node_height_m"), zp = Get(pp[j], "node_height_m");
      const double d = (zg && zp) ? std::abs(*zg - *zp) : big;
      cost[i][j] = d <= gate_m ? d : big;
    }
  const std::vector<int> match = HungarianAssign(cost);

  const char* traits[] = {"node_height_m", "internode_length_m", "stem_diameter_m", "leaf_length_m", "leaf_max_width_m",
                          "leaf_area_m2", "leaf_angle_deg", "leaf_azimuth_deg"};
  std::map<std::string, ErrorStats> stats;
  int matched = 0, within_2cm = 0;
  std::vector<bool> pred_used(pp.size(), false);
  Json pairs = Json::array();
  for (size_t i = 0; i < gp.size(); ++i) {
    const int j = match[i];
    if (j < 0 || cost[i][static_cast<size_t>(j)] >= big) continue;
    ++matched;
    pred_used[static_cast<size_t>(j)] = true;
    if (cost[i][static_cast<size_t>(j)] <= 0.02) ++within_2cm;
    Json pair = {{"gt_phytomer", gp[i].value("phytomer", 0)}, {"phytomer", pp[static_cast<size_t>(j)].value("phytomer", 0)}};
    for (const char* t : traits) {
      const auto g = Get(gp[i], t), p = Get(pp[static_cast<size_t>(j)], t);
      pair[std::string("gt_") + t] = g ? Json(*g) : Json(nullptr);
      pair[t] = p ? Json(*p) : Json(nullptr);
      if (g && p) stats[t].Add(*p, *g, std::string(t) == "leaf_azimuth_deg");
    }
    pairs.push_back(pair);
  }
  const int false_nodes = static_cast<int>(std::count(pred_used.begin(), pred_used.end(), false));
  Json trait_json = Json::object();
  for (const char* t : traits) trait_json[t] = stats[t].ToJson();

  Json plant = Json::object();
  auto plant_error = [&](const char* key) {
    const auto g = Get(gt, key), p = Get(pred, key);
    Json j = {{"gt", g ? Json(*g) : Json(nullptr)}, {"pred", p ? Json(*p) : Json(nullptr)}};
    if (g && p) {
      j["error"] = *p - *g;
      j["rel_error"] = *g != 0 ? std::abs(*p - *g) / std::abs(*g) : 0.0;
    }
    plant[key] = j;
  };
  for (const char* k : {"plant_height_m", "stem_diameter_mean_m", "stem_diameter_base_m", "leaf_area_total_m2",
                        "internode_length_mean_m", "node_count", "leaf_count"})
    plant_error(k);
  const int gt_leaves = gt.value("leaf_count", static_cast<int>(gp.size()));
  // null when phenotype measured no leaf count (status no_stem).
  const Json pred_leaves = pred.contains("leaf_count") && pred["leaf_count"].is_number() ? pred["leaf_count"] : Json(nullptr);
  return {{"format", "phenopod.phenotype_evaluation"},
          {"version", 1},
          {"work", work.string()},
          {"gt", gt_folder.string()},
          {"gate_m", gate_m},
          {"nodes",
           {{"gt", gp.size()},
            {"predicted", pp.size()},
            {"matched", matched},
            {"within_2cm", within_2cm},
            {"detection_rate", gp.empty() ? 0.0 : static_cast<double>(within_2cm) / static_cast<double>(gp.size())},
            {"false_nodes", false_nodes}}},
          {"leaf_count", {{"gt", gt_leaves}, {"predicted", pred_leaves}, {"exact", pred_leaves.is_number() && gt_leaves == pred_leaves.get<int>()}}},
          {"traits", trait_json},
          {"plant", plant},
          {"status", pred.value("status", "")},
          {"pairs", pairs}};
}

void WriteLabelsFromGt(const fs::path& gt_folder, const fs::path& work, const GtLabelsOptions& o,
                       const std::vector<std::string>& command_line, bool force) {
  const fs::path points_file = gt_folder / "points.ply";
  PlyCloud gt = ReadPly(points_file, {.non_finite = NonFinitePolicy::kReject});
  RequireColumns(gt, points_file, {"nx", "ny", "nz", "label"});
  StageSpec spec;
  spec.name = "segment";
  spec.out_dir = work / "segment";
  spec.inputs = {points_file};
  // The scan.json beside gt/, so phenotype finds the scan's identity columns.
  const fs::path scan_json = gt_folder.parent_path() / "scan.json";
  std::error_code ec;
  if (fs::exists(scan_json, ec)) spec.inputs.push_back(scan_json);
  spec.outputs = {"labels.ply"};
  spec.config = {{"source", "ground_truth"}, {"noise_m", o.noise_m}, {"flip_fraction", o.flip_fraction},
                 {"drop_fraction", o.drop_fraction}, {"seed", o.seed}};
  spec.command_line = command_line;
  spec.force = force;
  StageRun run(spec);
  if (!run.Prepare()) return;

  std::mt19937_64 rng(o.seed);
  std::normal_distribution<double> noise(0.0, o.noise_m);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::vector<bool> keep(gt.size(), true);
  auto& x = gt.Column("x").values;
  auto& y = gt.Column("y").values;
  auto& z = gt.Column("z").values;
  auto& label = gt.Column("label").values;
  int flipped = 0;
  for (size_t i = 0; i < gt.size(); ++i) {
    if (o.drop_fraction > 0 && uniform(rng) < o.drop_fraction) keep[i] = false;
    if (o.noise_m > 0) {
      x[i] += noise(rng);
      y[i] += noise(rng);
      z[i] += noise(rng);
    }
    const auto l = static_cast<uint8_t>(label[i]);
    if (o.flip_fraction > 0 && (l == LabelValue(Label::kStem) || l == LabelValue(Label::kLeaf)) && uniform(rng) < o.flip_fraction) {
      label[i] = l == LabelValue(Label::kStem) ? LabelValue(Label::kLeaf) : LabelValue(Label::kStem);
      ++flipped;
    }
  }
  gt.KeepRows(keep);
  PlyCloud out;
  for (const char* c : {"x", "y", "z", "nx", "ny", "nz"}) out.SetColumn(c, PlyType::kFloat32, gt.Column(c).values);
  out.SetColumn("label", PlyType::kUInt8, gt.Column("label").values);
  out.SetColumn("label_svm", PlyType::kUInt8, gt.Column("label").values);
  std::vector<double> prob(out.size());
  for (size_t i = 0; i < out.size(); ++i) prob[i] = out.Column("label").values[i] == LabelValue(Label::kStem) ? 1.0 : 0.0;
  out.SetColumn("prob_stem", PlyType::kFloat32, std::move(prob));
  out.comments.push_back("phenopod labels-from-gt: ground-truth labels, not a segmentation");
  WritePly(run.Output("labels.ply"), out);
  run.Complete({{"method", "ground_truth_labels"}, {"points", out.size()}, {"flipped_labels", flipped}});
}

}  // namespace phenopod
