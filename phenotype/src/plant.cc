// The whole plant: stem, nodes, leaves, then phytomers (a leaf plus the stem from its node to the
// one below) and the plant's traits, status and warnings.
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>

#include "phenopod/core/labels.h"
#include "phenopod/core/logging.h"
#include "components.h"
#include "pcl_cloud.h"
#include "phenopod/phenotype/method.h"

namespace phenopod {

namespace {

Json Vec(const Eigen::Vector3d& v) { return Json::array({v.x(), v.y(), v.z()}); }
Json Opt(const std::optional<double>& v) { return v ? Json(*v) : Json(nullptr); }

// Connected patches of the given points (graph of neighbours closer than `edge`).
std::vector<std::vector<size_t>> Components(const std::vector<Eigen::Vector3d>& pts, double edge) {
  if (pts.empty()) return {};
  const pcl::PointCloud<pcl::PointXYZ>::Ptr cloud = ToPclCloud(pts);
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  std::vector<int> ids;
  std::vector<float> d2;
  return ConnectedComponents(pts.size(), [&](size_t i, std::vector<size_t>* adjacent) {
    tree.radiusSearch((*cloud)[i], edge, ids, d2);
    for (const int j : ids) adjacent->push_back(static_cast<size_t>(j));
  });
}

// Median distance to the nearest neighbour over a subsample of the points.
double MedianSpacing(const std::vector<Eigen::Vector3d>& pts) {
  if (pts.size() < 2) return 0;
  const pcl::PointCloud<pcl::PointXYZ>::Ptr cloud = ToPclCloud(pts);
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  std::vector<double> d;
  std::vector<int> ids(2);
  std::vector<float> d2(2);
  const size_t step = std::max<size_t>(1, pts.size() / 2000);
  for (size_t i = 0; i < pts.size(); i += step)
    if (tree.nearestKSearch((*cloud)[i], 2, ids, d2) == 2) d.push_back(std::sqrt(d2[1]));
  if (d.empty()) return 0;
  std::nth_element(d.begin(), d.begin() + static_cast<long>(d.size() / 2), d.end());
  return d[d.size() / 2];
}

}  // namespace

PlantResult MeasurePlant(const PlantPoints& pts, const PhenotypeOptions& options, const std::string& source) {
  PlantResult r;
  using Clock = std::chrono::steady_clock;
  auto t0 = Clock::now();
  auto lap = [&](const char* what) {
    const auto now = Clock::now();
    r.seconds[what] = std::chrono::duration<double>(now - t0).count();
    t0 = now;
  };
  // Sparse clouds: the junction shell, the region graph's longest edge and the node gap must
  // hold a few samples, whatever the configured floor.
  r.spacing_m = MedianSpacing(pts.position);
  PhenotypeOptions o = options;
  o.node_min_shell_m = std::max(o.node_min_shell_m, 2.5 * r.spacing_m);
  o.leaf_max_edge_m = std::max(o.leaf_max_edge_m, 4.0 * r.spacing_m);
  o.node_gap_m = std::max(o.node_gap_m, 2.0 * r.spacing_m);
  if (o.node_reach_edge_m > 0) o.node_reach_edge_m = std::max(o.node_reach_edge_m, 2.5 * r.spacing_m);
  lap("spacing");
  try {
    r.stem = FitStem(pts, o, source);
  } catch (const StemNotMeasured& e) {
    // Nothing hangs off a stem that is not there: no nodes, phytomers or plant traits (all "not
    // measured"), every point phytomer 0.
    r.status = "no_stem";
    r.warnings.push_back(std::string("stem not measured: ") + e.what());
    r.point_phytomer.assign(pts.position.size(), 0);
    lap("stem");
    return r;
  }
  lap("stem");
  for (const auto& w : r.stem.warnings) r.warnings.push_back(w);
  r.nodes = FindNodes(r.stem, pts, o);
  lap("nodes");
  r.regions = GrowLeaves(r.stem, r.nodes, pts, o);
  if (AddNodesForUnreachedBlades(r.stem, r.nodes, r.regions, pts, o) > 0) r.regions = GrowLeaves(r.stem, r.nodes, pts, o);
  lap("leaves");
  r.node_count = static_cast<int>(r.nodes.size());
  if (r.nodes.empty()) r.warnings.push_back("no nodes: no leaf points meet the stem cylinder");

  // Gather each region's points.
  int regions = 0;
  for (const auto& n : r.nodes) regions += static_cast<int>(n.leaves.size());
  std::vector<std::vector<size_t>> members(static_cast<size_t>(regions));
  for (size_t i = 0; i < pts.position.size(); ++i)
    if (r.regions.region[i] >= 0) members[static_cast<size_t>(r.regions.region[i])].push_back(i);

  int region = 0;
  double previous_z = r.stem.base_z;
  for (size_t k = 0; k < r.nodes.size(); ++k) {
    const Node& node = r.nodes[k];
    for (size_t l = 0; l < node.leaves.size(); ++l, ++region) {
      Phytomer ph;
      ph.node = static_cast<int>(k);
      ph.region = region;
      ph.node_height_m = node.z;
      ph.node_position = node.position;
      ph.collar = node.position + r.stem.RadiusAt(node.z) * node.leaves[l].direction;
      if (l == 0) {  // the stem section below belongs to the node's first blade
        ph.internode_length_m = r.stem.ArcLength(previous_z, node.z);
        const double mid = 0.5 * (previous_z + node.z);
        const double half = std::min(o.stem_diameter_window_m, 0.25 * (node.z - previous_z));
        if (half > 0) ph.stem_diameter_m = StemDiameterAt(r.stem, pts, mid, half, o);
      }
      const auto& ids = members[static_cast<size_t>(region)];
      if (static_cast<int>(ids.size()) >= o.leaf_min_points) {
        std::vector<Eigen::Vector3d> p;
        std::vector<double> g;
        for (size_t i : ids) {
          p.push_back(pts.position[i]);
          g.push_back(r.regions.geodesic[i]);
        }
        ph.leaf = MeasureLeaf(p, g, ph.collar, r.stem.TangentAt(node.z));
      }
      r.phytomers.push_back(ph);
    }
    if (node.leaves.size() > 1)
      r.warnings.push_back("node at " + std::to_string(node.z) + " m carries " + std::to_string(node.leaves.size()) + " blades");
    previous_z = node.z;
  }
  for (size_t i = 0; i < r.phytomers.size(); ++i) r.phytomers[i].index = static_cast<int>(i) + 1;

  lap("traits");
  // Unreached leaf points: blades whose collar no node saw. They count in the leaf area.
  std::vector<Eigen::Vector3d> unreached;
  for (size_t i = 0; i < pts.position.size(); ++i)
    if (pts.label[i] == LabelValue(Label::kLeaf) && r.regions.region[i] < 0 && !r.regions.whorl[i])
      unreached.push_back(pts.position[i]);
  for (const auto& c : Components(unreached, o.leaf_max_edge_m)) {
    if (c.size() < 3) continue;
    std::vector<Eigen::Vector3d> patch;
    for (size_t i : c) patch.push_back(unreached[i]);
    r.unreached_leaf_area_m2 += PatchArea(patch);
  }
  if (!unreached.empty())
    r.warnings.push_back(std::to_string(unreached.size()) + " leaf point(s) reached from no node (occluded collar?), " +
                         "counted in the leaf area");

  lap("unreached");
  // Plant traits.
  double height = -1e300;
  for (size_t i = 0; i < pts.position.size(); ++i) height = std::max(height, pts.position[i].z());
  if (!pts.position.empty()) r.plant_height_m = height;
  std::vector<double> diameters, internodes;
  for (const auto& ph : r.phytomers) {
    if (ph.stem_diameter_m) diameters.push_back(*ph.stem_diameter_m);
    if (ph.internode_length_m) internodes.push_back(*ph.internode_length_m);
    if (ph.leaf) {
      ++r.leaf_count;
      r.leaf_area_total_m2 += ph.leaf->area_m2;
    }
  }
  r.leaf_area_total_m2 += r.unreached_leaf_area_m2;
  auto mean = [](const std::vector<double>& v) -> std::optional<double> {
    if (v.empty()) return std::nullopt;
    return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  };
  r.stem_diameter_mean_m = mean(diameters);
  if (!r.phytomers.empty() && r.phytomers.front().stem_diameter_m) r.stem_diameter_base_m = r.phytomers.front().stem_diameter_m;
  r.internode_length_mean_m = mean(internodes);

  // Per-point phytomer: a leaf point its region's; a stem point on the main stem the phytomer
  // whose internode holds it.
  r.point_phytomer.assign(pts.position.size(), 0);
  std::vector<int> region_phytomer(static_cast<size_t>(regions), 0);
  for (const auto& ph : r.phytomers)
    if (ph.leaf) region_phytomer[static_cast<size_t>(ph.region)] = ph.index;
  std::vector<std::pair<double, int>> tops;  // node height -> phytomer of its first blade
  for (const auto& ph : r.phytomers)
    if (ph.internode_length_m) tops.emplace_back(*ph.node_height_m, ph.index);
  for (size_t i = 0; i < pts.position.size(); ++i) {
    if (r.regions.region[i] >= 0) {
      r.point_phytomer[i] = region_phytomer[static_cast<size_t>(r.regions.region[i])];
    } else if (pts.label[i] == LabelValue(Label::kStem) && !tops.empty()) {
      const auto proj = r.stem.Project(pts.position[i], 0.0);
      if (!proj || proj->first > 1.5 * r.stem.RadiusAt(proj->second) + 0.003) continue;
      for (const auto& [z, index] : tops)
        if (proj->second <= z) {
          r.point_phytomer[i] = index;
          break;
        }
    }
  }

  if (r.nodes.empty()) r.status = "no_nodes";
  else if (!r.warnings.empty()) r.status = "partial";
  return r;
}

Json PlantResult::ToJson() const {
  Json segments = Json::array();
  for (const auto& s : stem.segments)
    segments.push_back({{"point", Vec(s.point)}, {"axis", Vec(s.axis)}, {"radius_m", s.radius},
                        {"z_range_m", {s.z0, s.z1}}, {"inliers", s.inliers}, {"rms_m", s.rms_m}});
  Json centre = Json::array();
  for (size_t i = 0; i < stem.z.size(); i += 5)
    centre.push_back({stem.centre[i].x(), stem.centre[i].y(), stem.centre[i].z(), stem.radius[i]});
  Json nodes_json = Json::array();
  for (const auto& n : nodes) {
    Json dirs = Json::array();
    for (const auto& l : n.leaves) dirs.push_back(Vec(l.direction));
    nodes_json.push_back({{"height_m", n.z}, {"position", Vec(n.position)}, {"junction_points", n.junction_points},
                          {"extrapolated", n.extrapolated}, {"leaf_directions", dirs}});
  }
  Json phytomers_json = Json::array();
  for (const auto& p : phytomers) {
    Json j = {{"phytomer", p.index},
              {"node", Vec(p.node_position)},
              {"collar", Vec(p.collar)},
              {"node_height_m", Opt(p.node_height_m)},
              {"internode_length_m", Opt(p.internode_length_m)},
              {"stem_diameter_m", Opt(p.stem_diameter_m)}};
    if (p.leaf) {
      Json midrib = Json::array();
      for (const auto& m : p.leaf->midrib) midrib.push_back(Vec(m));
      j["leaf_length_m"] = p.leaf->length_m;
      j["leaf_max_width_m"] = p.leaf->max_width_m;
      j["leaf_area_m2"] = p.leaf->area_m2;
      j["leaf_angle_deg"] = p.leaf->angle_deg;
      j["leaf_azimuth_deg"] = p.leaf->azimuth_deg;
      j["leaf_points"] = p.leaf->points;
      j["midrib"] = midrib;
    } else {
      for (const char* k : {"leaf_length_m", "leaf_max_width_m", "leaf_area_m2", "leaf_angle_deg", "leaf_azimuth_deg"})
        j[k] = nullptr;
      j["leaf_points"] = 0;
    }
    phytomers_json.push_back(j);
  }
  int whorl = 0;
  for (bool w : regions.whorl) whorl += w ? 1 : 0;
  return {{"format", "phenopod.phytomers"},
          {"version", 1},
          {"status", status},
          {"warnings", warnings},
          {"plant_height_m", Opt(plant_height_m)},
          {"stem_diameter_mean_m", Opt(stem_diameter_mean_m)},
          {"stem_diameter_base_m", Opt(stem_diameter_base_m)},
          {"internode_length_mean_m", Opt(internode_length_mean_m)},
          {"node_count", status == "no_stem" ? Json(nullptr) : Json(node_count)},
          {"leaf_count", status == "no_stem" ? Json(nullptr) : Json(leaf_count)},
          {"leaf_area_total_m2", status == "no_stem" ? Json(nullptr) : Json(leaf_area_total_m2)},
          {"unreached_leaf_points", regions.unreached},
          {"unreached_leaf_area_m2", unreached_leaf_area_m2},
          {"whorl_points", whorl},
          {"point_spacing_m", spacing_m},
          {"seconds", seconds},
          {"stem",
           {{"base_z_m", stem.base_z},
            {"top_z_m", stem.top_z},
            {"segments", segments},
            {"centre_line", centre},
            {"centre_line_columns", {"x_m", "y_m", "z_m", "radius_m"}}}},
          {"nodes", nodes_json},
          {"phytomers", phytomers_json}};
}

}  // namespace phenopod
