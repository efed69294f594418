#include "phenopod/phenotype/phenotype.h"

#include <chrono>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/labels.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/stage.h"
#include "phenopod/phenotype/method.h"
#include "phenopod/phenotype/tables.h"

namespace phenopod {
namespace fs = std::filesystem;

namespace {

PlantPoints PlantPointsOf(const PlyCloud& cloud, bool* have_normals) {
  PlantPoints pts;
  const auto& x = cloud.Column("x").values;
  const auto& y = cloud.Column("y").values;
  const auto& z = cloud.Column("z").values;
  const auto& label = cloud.Column("label").values;
  const PlyColumn* nx = cloud.Find("nx");
  const PlyColumn* ny = cloud.Find("ny");
  const PlyColumn* nz = cloud.Find("nz");
  *have_normals = nx && ny && nz;
  for (size_t i = 0; i < cloud.size(); ++i) {
    const auto l = static_cast<uint8_t>(label[i]);
    if (l != LabelValue(Label::kStem) && l != LabelValue(Label::kLeaf)) continue;
    pts.position.emplace_back(x[i], y[i], z[i]);
    pts.label.push_back(l);
    pts.source.push_back(i);
    if (*have_normals) {
      Eigen::Vector3d n(nx->values[i], ny->values[i], nz->values[i]);
      if (!std::isfinite(n.norm()) || n.norm() < 1e-9) {
        *have_normals = false;  // one bad normal: estimate them all, consistently
      } else {
        pts.normal.push_back(n.normalized());
      }
    }
  }
  if (!*have_normals) pts.normal.clear();
  return pts;
}

}  // namespace

void RunPhenotype(const PhenotypeRequest& request) {
  if (request.work.empty()) throw UsageError("--in is required");
  RequireCompleteStage(request.work, "segment");
  const auto labels_path = request.work / "segment" / "labels.ply";
  const PlyCloud cloud = ReadPly(labels_path, {.non_finite = NonFinitePolicy::kReject});
  RequireColumns(cloud, labels_path, {"label"});
  bool have_normals = false;
  PlantPoints pts = PlantPointsOf(cloud, &have_normals);
  size_t stem_points = 0;
  for (auto l : pts.label) stem_points += l == LabelValue(Label::kStem) ? 1 : 0;
  spdlog::info("{}: {} points, {} stem and {} leaf", labels_path.string(), cloud.size(), stem_points,
               pts.position.size() - stem_points);
  // Checked before the stage touches WORK/phenotype, so a cloud without a plant leaves nothing.
  // Too few stem points is not bad input: the stem may be hidden (a partial pod view); the stage
  // completes with status "no_stem" and nothing measured (MeasurePlant).
  if (pts.position.empty())
    throw InputError(labels_path, "no stem- or leaf-labelled point (labels 1, 2) among " + std::to_string(cloud.size()) +
                                      " points: no plant to measure");

  const ScanIdentity id = FindScanIdentity(request.work);
  StageSpec spec;
  spec.name = "phenotype";
  spec.out_dir = request.work / "phenotype";
  spec.inputs = {labels_path};
  if (!id.scan_json.empty()) spec.inputs.push_back(id.scan_json);
  spec.outputs = {"phytomers.ply", "phytomers.json", "plant.csv", "phytomers.csv"};
  spec.config = OptionsJson(request.options);
  spec.command_line = request.command_line;
  spec.force = request.force;
  StageRun run(spec);
  if (!run.Prepare()) return;
  if (id.scan_json.empty())
    spdlog::warn("no scan.json found through the upstream markers: scan_id '{}' from the folder name, other identity columns empty", id.scan_id);

  const auto started = std::chrono::steady_clock::now();
  // Smoothing before the leaf curvature, so that Algorithm 1 sees the surface, not the noise.
  // Without normals in labels.ply, the first pass gives every point its normal and curvature;
  // the leaf curvature is redone only when smoothing moved the leaf points.
  if (!have_normals) EstimateNormalsAndCurvature(pts, request.options.normal_k, false);
  const LeafSmoothing smoothing = SmoothLeafSurface(pts, request.options);
  if (have_normals || smoothing.moved > 0) EstimateNormalsAndCurvature(pts, request.options.normal_k, true);
  // The occluded-collar refinements (blade bases as patches, nodes for unreached blades) are for
  // reconstructions, told by their leaf noise: on clean clouds the collars are in view, and
  // there they only turn a tiller's blade that passes the main stem into a false node (ground
  // truth labels, 12 plants: 0 -> 3 false nodes, leaf count exact 12 -> 10).
  PhenotypeOptions options = request.options;
  if (smoothing.noise_m < options.node_occluded_min_noise_m) {
    options.node_reach_edge_m = 0;
    options.node_unreached_min_points = 0;
  }
  const PlantResult result = MeasurePlant(pts, options, labels_path.string());
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  for (const auto& w : result.warnings) spdlog::warn("{}", w);

  PlyCloud out = cloud;
  std::vector<double> phytomer(cloud.size(), 0.0);
  for (size_t i = 0; i < pts.position.size(); ++i) phytomer[pts.source[i]] = result.point_phytomer[i];
  out.SetColumn("phytomer", PlyType::kInt32, std::move(phytomer));
  out.SetColumn("organ", PlyType::kUInt8, cloud.Column("label").values);
  WritePly(run.Output("phytomers.ply"), out);
  Json doc = result.ToJson();
  doc["scan_id"] = id.scan_id;
  WriteJsonAtomic(run.Output("phytomers.json"), doc);
  WriteFileAtomic(run.Output("plant.csv"), PlantCsv(id, result, pts.position.size()));
  WriteFileAtomic(run.Output("phytomers.csv"), PhytomersCsv(id, result));
  spdlog::info("phenotype: {} node(s), {} leaf/leaves, plant height {:.3f} m, {:.2f} s", result.node_count, result.leaf_count,
               result.plant_height_m.value_or(0.0), seconds);
  run.Complete({{"status", result.status},
                {"warnings", result.warnings},
                {"points", cloud.size()},
                {"plant_points", pts.position.size()},
                {"stem_points", stem_points},
                {"stem_segments", result.stem.segments.size()},
                {"node_count", result.node_count},
                {"leaf_count", result.leaf_count},
                {"unreached_leaf_points", result.regions.unreached},
                {"leaf_noise_m", smoothing.noise_m},
                {"smoothed_leaf_points", smoothing.moved},
                {"method_seconds", seconds},
                {"step_seconds", result.seconds}});
}

}  // namespace phenopod
