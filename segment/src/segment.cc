#include "phenopod/segment/segment.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <unordered_map>

#include <pcl/ModelCoefficients.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/segmentation/sac_segmentation.h>

#include "phenopod/core/error.h"
#include "phenopod/core/labels.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/stage.h"
#include "phenopod/core/voxel_key.h"

namespace phenopod {
namespace fs = std::filesystem;
namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

const char* GlobalName(GlobalFeatureMode m) {
  switch (m) {
    case GlobalFeatureMode::kNone: return "none";
    case GlobalFeatureMode::kWhole: return "whole";
    case GlobalFeatureMode::kSlices: return "slices";
  }
  return "?";
}

// The ground plane by RANSAC (PCL), constrained to be near-horizontal. Returns false when none.
bool FitGround(const Points3f& points, const std::vector<uint8_t>& label, const SegmentOptions& o,
               Eigen::Vector4d& plane, size_t& inliers) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr candidates(new pcl::PointCloud<pcl::PointXYZ>);
  for (size_t i = 0; i < points.size(); ++i)
    if (label[i] == LabelValue(Label::kStem) && points[i].z() < o.ground_search_z_m)
      candidates->push_back(pcl::PointXYZ(points[i].x(), points[i].y(), points[i].z()));
  if (static_cast<int>(candidates->size()) < o.ground_min_inliers) return false;
  pcl::SACSegmentation<pcl::PointXYZ> sac;
  sac.setOptimizeCoefficients(true);
  sac.setModelType(pcl::SACMODEL_PERPENDICULAR_PLANE);
  sac.setMethodType(pcl::SAC_RANSAC);
  sac.setAxis(Eigen::Vector3f::UnitZ());
  sac.setEpsAngle(o.ground_max_tilt_deg * M_PI / 180.0);
  sac.setDistanceThreshold(o.ground_distance_m * 0.5);
  sac.setMaxIterations(500);
  sac.setInputCloud(candidates);
  pcl::PointIndices idx;
  pcl::ModelCoefficients coeff;
  sac.segment(idx, coeff);
  if (coeff.values.size() != 4 || static_cast<int>(idx.indices.size()) < o.ground_min_inliers) return false;
  plane = Eigen::Vector4d(coeff.values[0], coeff.values[1], coeff.values[2], coeff.values[3]);
  if (plane[2] < 0) plane = -plane;
  plane /= plane.head<3>().norm();
  inliers = idx.indices.size();
  if (plane[2] < std::cos(o.ground_max_tilt_deg * M_PI / 180.0)) return false;
  // Height of the plane above the origin.
  const double offset = -plane[3] / plane[2];
  return std::abs(offset) <= o.ground_max_offset_m;
}

// Connected components of points on a voxel grid (26-connected cells of the tolerance size).
// Ours: PCL's EuclideanClusterExtraction does one radius search per point, and in 1.13.0 calls
// exit(0) on a failed search (shared/DESIGN.md); cells are enough to separate plants.
std::vector<int> VoxelComponents(const Points3f& points, const std::vector<uint32_t>& members, double cell) {
  auto key_of = [cell](const Eigen::Vector3f& p) {
    const int64_t x = static_cast<int64_t>(std::floor(p.x() / cell)) + (1 << 20);
    const int64_t y = static_cast<int64_t>(std::floor(p.y() / cell)) + (1 << 20);
    const int64_t z = static_cast<int64_t>(std::floor(p.z() / cell)) + (1 << 20);
    return (x << 42) | (y << 21) | z;
  };
  std::unordered_map<int64_t, int> cells;
  cells.reserve(members.size());
  std::vector<int64_t> keys;
  std::vector<int> cell_of(members.size());
  for (size_t i = 0; i < members.size(); ++i) {
    const int64_t k = key_of(points[members[i]]);
    auto [it, fresh] = cells.emplace(k, static_cast<int>(keys.size()));
    if (fresh) keys.push_back(k);
    cell_of[i] = it->second;
  }
  std::vector<int> parent(keys.size());
  std::iota(parent.begin(), parent.end(), 0);
  std::function<int(int)> find = [&](int a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  };
  for (size_t c = 0; c < keys.size(); ++c) {
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const int64_t k = keys[c] + (static_cast<int64_t>(dx) << 42) + (static_cast<int64_t>(dy) << 21) + dz;
          auto it = cells.find(k);
          if (it != cells.end()) parent[find(static_cast<int>(c))] = find(it->second);
        }
  }
  std::vector<int> out(members.size());
  for (size_t i = 0; i < members.size(); ++i) out[i] = find(cell_of[i]);
  return out;
}

fs::path ExecutableDir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::path() : exe.parent_path();
}

}  // namespace

std::string SegmentOptions::Layout() const {
  std::string s = fpfh_radius_m > 0 ? "fpfh33[r=" + std::to_string(fpfh_radius_m) + "]"
                                    : "fpfh33[k=" + std::to_string(k_fpfh) + "]";
  if (voxel_m > 0) s = "voxel[" + std::to_string(voxel_m) + "]+" + s;
  if (curvature) s += "+curvature[k=" + std::to_string(k_normals) + "]";
  if (normal_z) s += "+normal_z[k=" + std::to_string(k_normals) + "]";
  if (global == GlobalFeatureMode::kWhole) s += "+mode_distance[whole]";
  if (global == GlobalFeatureMode::kSlices) s += "+mode_distance[slices=" + std::to_string(slice_height_m) + "]";
  return s;
}

std::vector<std::string> SegmentOptions::FeatureNames() const {
  std::vector<std::string> names;
  for (int i = 0; i < kFpfhBins; ++i) names.push_back("fpfh" + std::to_string(i));
  if (curvature) names.push_back("curvature");
  if (normal_z) names.push_back("normal_z");
  if (global != GlobalFeatureMode::kNone) names.push_back("mode_distance");
  return names;
}

PreparedCloud PrepareCloud(PlyCloud cloud, size_t non_finite_dropped, const SegmentOptions& o,
                           const fs::path& source) {
  const auto t0 = Clock::now();
  PreparedCloud out;
  out.non_finite_dropped = non_finite_dropped;
  if (cloud.empty())
    throw InputError(source, "the cloud has no points" +
                                 (non_finite_dropped ? " with finite coordinates (" + std::to_string(non_finite_dropped) +
                                                           " non-finite dropped)"
                                                     : std::string()));
  const size_t n = cloud.size();
  const auto& xs = cloud.Column("x").values;
  const auto& ys = cloud.Column("y").values;
  const auto& zs = cloud.Column("z").values;
  out.points.resize(n);
  for (size_t i = 0; i < n; ++i) out.points[i] = Eigen::Vector3f(float(xs[i]), float(ys[i]), float(zs[i]));
  const bool has_normals = cloud.Has("nx") && cloud.Has("ny") && cloud.Has("nz");
  Points3f input_normals;
  if (has_normals) {
    input_normals.resize(n);
    const auto &nx = cloud.Column("nx").values, &ny = cloud.Column("ny").values, &nz = cloud.Column("nz").values;
    size_t bad = 0;
    for (size_t i = 0; i < n; ++i) {
      input_normals[i] = Eigen::Vector3f(float(nx[i]), float(ny[i]), float(nz[i]));
      if (!input_normals[i].allFinite()) {
        input_normals[i] = Eigen::Vector3f::UnitZ();
        ++bad;
      }
    }
    if (bad) spdlog::warn("{}: {} points have non-finite normals; those are re-estimated", source.string(), bad);
  }

  // Candidates carry the stem label as "plant, not yet classified".
  const uint8_t kPlant = LabelValue(Label::kStem);
  out.label.assign(n, kPlant);
  Json fg;
  Eigen::Vector4d plane;
  size_t inliers = 0;
  if (o.ground_enabled && FitGround(out.points, out.label, o, plane, inliers)) {
    size_t ground = 0, structure = 0;
    for (size_t i = 0; i < n; ++i) {
      const double h = plane.head<3>().dot(out.points[i].cast<double>()) + plane[3];
      if (h < -o.structure_below_m) {
        out.label[i] = LabelValue(Label::kStructure);
        ++structure;
      } else if (h < o.ground_distance_m) {
        out.label[i] = LabelValue(Label::kGround);
        ++ground;
      }
    }
    fg["ground_plane"] = {plane[0], plane[1], plane[2], plane[3]};
    fg["ground_points"] = ground;
    fg["structure_points"] = structure;
  } else {
    fg["ground_plane"] = nullptr;
    fg["ground_points"] = 0;
    fg["structure_points"] = 0;
  }

  // Sparse noise: too few neighbours within the radius, among the points still in play.
  {
    std::vector<uint32_t> rest;
    for (size_t i = 0; i < n; ++i)
      if (out.label[i] == kPlant) rest.push_back(static_cast<uint32_t>(i));
    Points3f pts(rest.size());
    for (size_t i = 0; i < rest.size(); ++i) pts[i] = out.points[rest[i]];
    const Neighbourhoods nb = FindNeighbours(pts, o.noise_min_neighbours + 1);
    const float r2 = static_cast<float>(o.noise_radius_m * o.noise_radius_m);
    size_t noise = 0;
    for (size_t i = 0; i < rest.size(); ++i) {
      if (nb.Count(i) < static_cast<uint32_t>(o.noise_min_neighbours + 1) || nb.dist2[nb.offset[i + 1] - 1] > r2) {
        out.label[rest[i]] = LabelValue(Label::kUnlabeled);
        ++noise;
      }
    }
    fg["noise_points"] = noise;
  }

  // The plant's mode in xy, then other plants: far from it, or in a component that never
  // comes near it.
  std::vector<uint32_t> rest;
  for (size_t i = 0; i < n; ++i)
    if (out.label[i] == kPlant) rest.push_back(static_cast<uint32_t>(i));
  if (rest.empty())
    throw InputError(source, "no plant points left after removing ground and sparse noise (" +
                                 std::to_string(n) + " points)");
  std::vector<Eigen::Vector2d> xy(rest.size());
  for (size_t i = 0; i < rest.size(); ++i) xy[i] = out.points[rest[i]].head<2>().cast<double>();
  const KdeMode mode0 = FindKdeMode(xy);
  size_t other = 0;
  if (o.core_radius_m > 0) {
    const std::vector<int> comp = VoxelComponents(out.points, rest, o.cluster_tolerance_m);
    std::unordered_map<int, double> nearest;
    for (size_t i = 0; i < rest.size(); ++i) {
      const double d = (xy[i] - mode0.mode).norm();
      auto [it, fresh] = nearest.emplace(comp[i], d);
      if (!fresh) it->second = std::min(it->second, d);
    }
    for (size_t i = 0; i < rest.size(); ++i) {
      if (nearest[comp[i]] > o.core_radius_m) {
        out.label[rest[i]] = LabelValue(Label::kOtherPlant);
        ++other;
      }
    }
  }
  for (size_t i = 0; i < rest.size(); ++i) {
    if (out.label[rest[i]] == kPlant && (xy[i] - mode0.mode).norm() > o.plant_radius_m) {
      out.label[rest[i]] = LabelValue(Label::kOtherPlant);
      ++other;
    }
  }
  fg["other_plant_points"] = other;
  for (size_t i = 0; i < n; ++i)
    if (out.label[i] == kPlant) out.plant.push_back(static_cast<uint32_t>(i));
  if (out.plant.empty()) throw InputError(source, "no plant points near the plant's centre (all " + std::to_string(n) + " points are ground, noise or other plants)");
  fg["plant_points"] = out.plant.size();
  fg["seconds"] = Seconds(t0);

  // Normals for points the classifier does not see, when the input has none.
  if (!has_normals) {
    const Neighbourhoods nb = FindNeighbours(out.points, o.k_normals);
    const SurfaceFeatures sf = PcaNormals(out.points, nb, nullptr, mode0.mode.cast<float>());
    std::vector<double> nx(n), ny(n), nz(n);
    for (size_t i = 0; i < n; ++i) {
      nx[i] = sf.normals[i].x();
      ny[i] = sf.normals[i].y();
      nz[i] = sf.normals[i].z();
    }
    cloud.SetColumn("nx", PlyType::kFloat32, nx);
    cloud.SetColumn("ny", PlyType::kFloat32, ny);
    cloud.SetColumn("nz", PlyType::kFloat32, nz);
    input_normals.assign(n, Eigen::Vector3f::Zero());
    for (size_t i = 0; i < n; ++i) input_normals[i] = sf.normals[i];
    spdlog::info("{}: no normals in the input; computed by PCA over {} neighbours", source.string(), o.k_normals);
  }

  // Features of the plant points.
  const auto t1 = Clock::now();
  const size_t m = out.plant.size();
  out.plant_points.resize(m);
  Points3f orient(m);
  for (size_t i = 0; i < m; ++i) {
    out.plant_points[i] = out.points[out.plant[i]];
    orient[i] = input_normals[out.plant[i]];
  }
  // The points the local features are computed on: every plant point, or one centroid per voxel
  // (cell_of maps a plant point to its row).
  Points3f fpoints, forient;
  std::vector<uint32_t> cell_of(m);
  if (o.voxel_m > 0) {
    std::unordered_map<VoxelKey, uint32_t, VoxelHash> cells;
    cells.reserve(m);
    const double cells_per_m = 1.0 / o.voxel_m;
    std::vector<Eigen::Vector3d> sum, nsum;
    std::vector<int> count;
    for (size_t i = 0; i < m; ++i) {
      const Eigen::Vector3f& q = out.plant_points[i];
      auto [it, fresh] = cells.emplace(VoxelKey::Of(q.x(), q.y(), q.z(), cells_per_m), static_cast<uint32_t>(sum.size()));
      if (fresh) {
        sum.emplace_back(Eigen::Vector3d::Zero());
        nsum.emplace_back(Eigen::Vector3d::Zero());
        count.push_back(0);
      }
      cell_of[i] = it->second;
      sum[it->second] += q.cast<double>();
      nsum[it->second] += orient[i].cast<double>();
      ++count[it->second];
    }
    fpoints.resize(sum.size());
    forient.resize(sum.size());
    for (size_t c = 0; c < sum.size(); ++c) {
      fpoints[c] = (sum[c] / static_cast<double>(count[c])).cast<float>();
      forient[c] = nsum[c].norm() > 1e-9 ? Eigen::Vector3f(nsum[c].normalized().cast<float>()) : Eigen::Vector3f::UnitZ();
    }
  } else {
    fpoints = out.plant_points;
    forient = orient;
    std::iota(cell_of.begin(), cell_of.end(), 0u);
  }
  // The feature points in a spatial (Morton) order, so that the neighbour search and both FPFH
  // passes touch nearby memory for nearby points; cell_of follows. Measurably faster: on the
  // 200k-point bench cloud (stored in random order) the k = 125 search and FPFH took 14.6 s CPU in
  // the input order against 6.0 s in this order (2 threads, load ~9).
  {
    const std::vector<uint32_t> order = SpatialOrder(fpoints);
    std::vector<uint32_t> rank(order.size());
    Points3f sorted(fpoints.size()), sorted_orient(fpoints.size());
    for (size_t r = 0; r < order.size(); ++r) {
      rank[order[r]] = static_cast<uint32_t>(r);
      sorted[r] = fpoints[order[r]];
      sorted_orient[r] = forient[order[r]];
    }
    fpoints.swap(sorted);
    forient.swap(sorted_orient);
    for (uint32_t& c : cell_of) c = rank[c];
  }
  const Neighbourhoods nb_h = FindNeighbours(fpoints, o.k_fpfh, o.fpfh_radius_m);
  const Neighbourhoods nb_n =
      o.fpfh_radius_m > 0 ? FindNeighbours(fpoints, o.k_normals) : FirstNeighbours(nb_h, o.k_normals);
  const double t_search = Seconds(t1);
  const auto t2 = Clock::now();
  SurfaceFeatures sf = PcaNormals(fpoints, nb_n, &forient, mode0.mode.cast<float>());
  out.plant_normals.resize(m);
  for (size_t i = 0; i < m; ++i) out.plant_normals[i] = sf.normals[cell_of[i]];
  const double t_normals = Seconds(t2);
  const auto t3 = Clock::now();
  const std::vector<float> fpfh = ComputeFpfh(fpoints, sf.normals, nb_h);
  const double t_fpfh = Seconds(t3);
  const auto t4 = Clock::now();
  out.global = ModeDistance(out.plant_points, o.global, o.slice_height_m, o.slice_min_points);
  const double t_global = Seconds(t4);
  const std::vector<std::string> names = o.FeatureNames();
  out.features.resize(static_cast<Eigen::Index>(m), static_cast<Eigen::Index>(names.size()));
  for (size_t i = 0; i < m; ++i) {
    Eigen::Index c = 0;
    const size_t r = cell_of[i];
    for (int b = 0; b < kFpfhBins; ++b) out.features(i, c++) = fpfh[r * kFpfhBins + b];
    if (o.curvature) out.features(i, c++) = sf.curvature[r];
    if (o.normal_z) out.features(i, c++) = std::abs(sf.normals[r].z());
    if (o.global != GlobalFeatureMode::kNone) out.features(i, c++) = out.global.distance[i];
  }
  Json feats = {{"layout", o.Layout()},
                {"neighbour_search_seconds", t_search},
                {"normals_seconds", t_normals},
                {"fpfh_seconds", t_fpfh},
                {"global_seconds", t_global},
                {"feature_points", fpoints.size()},
                {"voxel_m", o.voxel_m},
                {"mean_fpfh_neighbours", double(nb_h.index.size()) / double(std::max<size_t>(fpoints.size(), 1))}};
  if (o.global != GlobalFeatureMode::kNone) {
    feats["mode_xy"] = {out.global.whole.mode.x(), out.global.whole.mode.y()};
    feats["bandwidth_xy"] = {out.global.whole.bandwidth.x(), out.global.whole.bandwidth.y()};
    feats["mean_shift_iterations"] = out.global.whole.mean_shift_iterations;
    feats["global"] = GlobalName(o.global);
  }
  out.figures = {{"points", n}, {"non_finite_dropped", non_finite_dropped}, {"foreground", fg}, {"features", feats}};
  out.cloud = std::move(cloud);
  return out;
}

Segmentation Classify(const PreparedCloud& p, const SvmModel& model, const SegmentOptions& o) {
  if (!model.has_probability())
    throw InputError("segment model", "the model has no probability estimates (train it with probabilities)");
  Segmentation s;
  const size_t n = p.points.size(), m = p.plant.size();
  s.label = p.label;
  s.label_svm = p.label;
  s.prob_stem.assign(n, 0.0f);
  const auto t0 = Clock::now();
  const std::vector<double> dec = model.Decision(p.features);
  std::vector<float> prob(m);
  size_t stem_svm = 0;
  for (size_t i = 0; i < m; ++i) {
    prob[i] = static_cast<float>(model.ProbabilityStem(dec[i]));
    const bool stem = dec[i] > 0;
    stem_svm += stem;
    s.label_svm[p.plant[i]] = LabelValue(stem ? Label::kStem : Label::kLeaf);
    s.prob_stem[p.plant[i]] = prob[i];
  }
  const double t_svm = Seconds(t0);
  Json crf = {{"enabled", o.crf_enabled}};
  size_t stem_final = stem_svm;
  if (o.crf_enabled) {
    const auto t1 = Clock::now();
    const CrfResult r = DenseCrf(p.plant_points, p.plant_normals, prob, o.crf);
    stem_final = 0;
    for (size_t i = 0; i < m; ++i) {
      const bool stem = r.q_stem[i] > 0.5f;
      stem_final += stem;
      s.label[p.plant[i]] = LabelValue(stem ? Label::kStem : Label::kLeaf);
    }
    crf["seconds"] = Seconds(t1);
    crf["seconds_per_iteration"] = r.seconds_per_iteration;
    crf["iterations"] = o.crf.iterations;
    crf["lattice_points"] = {r.lattice_points_smooth, r.lattice_points_surface};
    size_t changed = 0;
    for (size_t i = 0; i < m; ++i) changed += s.label[p.plant[i]] != s.label_svm[p.plant[i]];
    crf["changed_points"] = changed;
  } else {
    for (size_t i = 0; i < m; ++i) s.label[p.plant[i]] = s.label_svm[p.plant[i]];
  }
  if (static_cast<int>(stem_final) < o.min_stem_points_warn)
    spdlog::warn("only {} of {} plant points are stem (fewer than segment.warn_min_stem_points = {}); "
                 "the stem may be missing from the reconstruction or the model may not suit this plant",
                 stem_final, m, o.min_stem_points_warn);
  s.figures = {{"svm", {{"seconds", t_svm}, {"support_vectors", model.support_vectors()}, {"stem_points", stem_svm}, {"leaf_points", m - stem_svm}}},
               {"crf", crf},
               {"stem_points", stem_final},
               {"leaf_points", m - stem_final}};
  return s;
}

fs::path ResolveModelPath(const std::string& model, const fs::path& work) {
  std::string name = model;
  if (model == "auto") {
    std::string environment = "greenhouse";
    std::string why = "no scan.json named in the reconstruct marker";
    try {
      const fs::path marker = StageMarkerPath(work / "reconstruct", "reconstruct");
      const Json doc = ReadJsonFile(marker);
      // The marker's fingerprint lists the stage's inputs relative to its folder (docs/artefacts.md).
      const Json* inputs = nullptr;
      if (doc.contains("fingerprint") && doc["fingerprint"].is_object() && doc["fingerprint"].contains("inputs"))
        inputs = &doc["fingerprint"]["inputs"];
      else if (doc.contains("inputs"))
        inputs = &doc["inputs"];
      if (inputs != nullptr && inputs->is_object()) {
        for (const auto& [key, value] : inputs->items()) {
          if (fs::path(key).filename() != "scan.json") continue;
          const fs::path scan_json = (marker.parent_path() / key).lexically_normal();
          const Json scan = ReadJsonFile(scan_json);
          if (scan.contains("environment") && scan["environment"].is_string()) {
            environment = scan["environment"].get<std::string>();
            why = "";
          }
          break;
        }
      }
    } catch (const Error& e) {
      why = e.what();
    }
    if (environment != "field" && environment != "greenhouse") {
      why = "environment '" + environment + "' has no default model";
      environment = "greenhouse";
    }
    if (!why.empty()) spdlog::warn("segment.model = auto: {}; using the greenhouse model", why);
    name = "models/" + environment + ".model";
  }
  const fs::path p(name);
  if (p.is_absolute()) return p;
  std::vector<fs::path> candidates = {fs::current_path() / p};
  const fs::path exe = ExecutableDir();
  if (!exe.empty()) {
    candidates.push_back(exe / ".." / "configs" / p);
    candidates.push_back(exe / ".." / ".." / "configs" / p);
  }
#ifdef PHENOPOD_CONFIG_DIR
  candidates.push_back(fs::path(PHENOPOD_CONFIG_DIR) / p);
#endif
  std::error_code ec;
  for (const auto& c : candidates)
    if (fs::is_regular_file(c, ec)) return c.lexically_normal();
  std::string tried;
  for (const auto& c : candidates) tried += (tried.empty() ? "" : ", ") + c.lexically_normal().string();
  throw InputError(p, "segment model file not found (looked in " + tried +
                          "); set segment.model or run scripts/train-segment-models");
}

void RunSegment(const SegmentRequest& request) {
  if (request.work.empty()) throw UsageError("--in is required");
  const SegmentOptions& o = request.options;
  RequireCompleteStage(request.work, "reconstruct");
  const fs::path cloud_path = request.work / "reconstruct" / "cloud.ply";
  // Inputs are checked before anything else is said or done: the cloud, then the model.
  PlyReadReport report;
  PlyCloud cloud = ReadPly(cloud_path, {.non_finite = NonFinitePolicy::kDrop}, &report);
  const fs::path model_path = ResolveModelPath(o.model, request.work);
  const SvmModel model = SvmModel::Load(model_path, o.Layout());
  Json config = OptionsJson(o);
  StageRun run({.name = "segment",
                .out_dir = request.work / "segment",
                .inputs = {cloud_path, model_path},
                .outputs = {"labels.ply"},
                .config = config,
                .command_line = request.command_line,
                .force = request.force});
  if (!run.Prepare()) return;
  const auto t0 = Clock::now();
  if (report.non_finite_dropped)
    spdlog::warn("{}: dropped {} points with non-finite coordinates", cloud_path.string(), report.non_finite_dropped);
  spdlog::info("{}: {} points; model {} ({} support vectors)", cloud_path.string(), cloud.size(),
               model_path.string(), model.support_vectors());
  PreparedCloud prepared = PrepareCloud(std::move(cloud), report.non_finite_dropped, o, cloud_path);
  const Segmentation s = Classify(prepared, model, o);
  PlyCloud& out = prepared.cloud;
  std::vector<double> label(s.label.begin(), s.label.end()), label_svm(s.label_svm.begin(), s.label_svm.end()),
      prob(s.prob_stem.begin(), s.prob_stem.end());
  out.SetColumn("label", PlyType::kUInt8, std::move(label));
  out.SetColumn("label_svm", PlyType::kUInt8, std::move(label_svm));
  out.SetColumn("prob_stem", PlyType::kFloat32, std::move(prob));
  WritePly(run.Output("labels.ply"), out);
  Json figures = prepared.figures;
  figures["classification"] = s.figures;
  figures["model"] = {{"path", model_path.string()}, {"layout", model.layout()}, {"gamma", model.gamma()}, {"C", model.C()}};
  figures["seconds"] = Seconds(t0);
  spdlog::info("segment: {} plant points: {} stem, {} leaf ({:.2f} s)", prepared.plant.size(),
               s.figures["stem_points"].get<size_t>(), s.figures["leaf_points"].get<size_t>(), Seconds(t0));
  run.Complete(figures);
}

}  // namespace phenopod
