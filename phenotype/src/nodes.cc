// Nodes: the paper grows the fitted stem cylinder by 25 % and takes the leaf points inside it as
// the places where blades leave the stem. Those junction points are clustered along the axis
// (a gap of nodes.gap_m splits two nodes), and each node's points around the axis (an angular
// gap of nodes.leaf_separation_deg splits two blades at one node).
//
// Our addition for reconstructed clouds, where the concave corner between blade and stem is hidden
// from most views and its remains are often labelled stem: on simulated turntable reconstructions
// only 43 % of the true leaf surface within 2 cm of a collar is there as leaf, so most blades never
// meet the expanded cylinder. A blade whose base lies within nodes.reach_m of the stem surface,
// and that no shell junction explains, still gives a node: its base points, clustered like the
// shell's, are extrapolated along the blade back to the stem surface for the node height.
// Cost on clean ground-truth clouds: a tiller's blade that passes within the reach of the main
// stem becomes a false node (2 -> 4 false of 182 on 20 held-out plants). Requiring the nearest
// stem point to lie on the main stem's shell removed half of those but lost true nodes end to
// end (84 % -> 80 %), since the junction's stem-labelled remains lie outside the shell.
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>

#include "phenopod/core/labels.h"
#include "phenopod/core/logging.h"
#include "components.h"
#include "pcl_cloud.h"
#include "phenopod/phenotype/method.h"

namespace phenopod {

namespace {

constexpr double kPi = 3.14159265358979323846;

struct Junction {
  size_t point;
  double z;      // height of its foot on the centre line
  double angle;  // around the axis, radians in [0, 2 pi)
};

void Frame(const Eigen::Vector3d& t, Eigen::Vector3d* e1, Eigen::Vector3d* e2) {
  Eigen::Vector3d x = Eigen::Vector3d::UnitX() - t.x() * t;
  if (x.norm() < 1e-6) x = Eigen::Vector3d::UnitY() - t.y() * t;
  *e1 = x.normalized();
  *e2 = t.cross(*e1);
}

double Percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const size_t i = static_cast<size_t>(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1));
  return v[i];
}

// Splits one node's junctions into blades by angular gaps. A blade's junction points span
// about +-40 degrees around its direction; a ring of points with no gap (the young whorl sitting
// on the top node) keeps only its densest quarter, the blade.
std::vector<std::vector<Junction>> SplitByAngle(std::vector<Junction> js, const PhenotypeOptions& o) {
  std::sort(js.begin(), js.end(), [](const Junction& a, const Junction& b) { return a.angle < b.angle; });
  const double gap_limit = o.node_leaf_separation_deg * kPi / 180.0;
  const size_t n = js.size();
  std::vector<size_t> cuts;  // index i: a gap between i-1 and i (circularly)
  for (size_t i = 0; i < n; ++i) {
    const double prev = i == 0 ? js[n - 1].angle - 2 * kPi : js[i - 1].angle;
    if (js[i].angle - prev > gap_limit) cuts.push_back(i);
  }
  std::vector<std::vector<Junction>> out;
  if (cuts.empty()) {
    // No gap: the densest 90-degree window.
    size_t best_start = 0, best_count = 0;
    for (size_t i = 0; i < n; ++i) {
      size_t count = 0;
      for (size_t k = 0; k < n; ++k) {
        double d = js[k].angle - js[i].angle;
        if (d < 0) d += 2 * kPi;
        if (d <= 0.5 * kPi) ++count;
      }
      if (count > best_count) {
        best_count = count;
        best_start = i;
      }
    }
    std::vector<Junction> window;
    for (size_t k = 0; k < n; ++k) {
      double d = js[k].angle - js[best_start].angle;
      if (d < 0) d += 2 * kPi;
      if (d <= 0.5 * kPi) window.push_back(js[k]);
    }
    out.push_back(window);
    return out;
  }
  for (size_t c = 0; c < cuts.size(); ++c) {
    const size_t start = cuts[c], end = cuts[(c + 1) % cuts.size()];
    std::vector<Junction> group;
    for (size_t i = start; group.size() < n; i = (i + 1) % n) {
      if (i == end && !group.empty()) break;
      group.push_back(js[i]);
    }
    if (static_cast<int>(group.size()) >= o.node_min_points) out.push_back(group);
  }
  return out;
}

}  // namespace

namespace {

// Leaf points whose foot lies on the stem's extent and whose distance from the centre line is
// within `limit(r)`.
// `subset`: only these points (all leaf points when null).
template <typename Limit>
std::vector<Junction> Junctions(const StemModel& stem, const PlantPoints& pts, double margin, Limit limit,
                                const std::vector<size_t>* subset = nullptr) {
  std::vector<Junction> js;
  const size_t count = subset ? subset->size() : pts.position.size();
  for (size_t k = 0; k < count; ++k) {
    const size_t i = subset ? (*subset)[k] : k;
    if (pts.label[i] != LabelValue(Label::kLeaf)) continue;
    const auto proj = stem.Project(pts.position[i], margin);
    if (!proj) continue;
    const double z = proj->second;
    if (z < stem.base_z || z > stem.top_z + margin) continue;
    if (proj->first > limit(stem.RadiusAt(z))) continue;
    Eigen::Vector3d e1, e2;
    const Eigen::Vector3d t = stem.TangentAt(z);
    Frame(t, &e1, &e2);
    const Eigen::Vector3d v = pts.position[i] - stem.CentreAt(z);
    double a = std::atan2(v.dot(e2), v.dot(e1));
    if (a < 0) a += 2 * kPi;
    js.push_back({i, z, a});
  }
  return js;
}

std::vector<std::vector<Junction>> ClusterAlongAxis(std::vector<Junction> js, double gap) {
  std::sort(js.begin(), js.end(), [](const Junction& a, const Junction& b) { return a.z < b.z; });
  std::vector<std::vector<Junction>> clusters;
  for (const auto& j : js) {
    if (clusters.empty() || j.z - clusters.back().back().z > gap) clusters.emplace_back();
    clusters.back().push_back(j);
  }
  return clusters;
}

NodeLeaf BladeOf(const std::vector<Junction>& group, const Eigen::Vector3d& e1, const Eigen::Vector3d& e2) {
  NodeLeaf leaf;
  double sx = 0, sy = 0;
  for (const auto& j : group) {
    sx += std::cos(j.angle);
    sy += std::sin(j.angle);
    leaf.seeds.push_back(j.point);
  }
  const double a = std::atan2(sy, sx);
  leaf.direction = (std::cos(a) * e1 + std::sin(a) * e2).normalized();
  return leaf;
}

double AngleBetween(double a, double b) {
  const double d = std::fmod(std::abs(a - b), 2 * kPi);
  return std::min(d, 2 * kPi - d);
}

double MeanAngle(const std::vector<Junction>& group) {
  double sx = 0, sy = 0;
  for (const auto& j : group) {
    sx += std::cos(j.angle);
    sy += std::sin(j.angle);
  }
  double a = std::atan2(sy, sx);
  return a < 0 ? a + 2 * kPi : a;
}

// Height where the blade base meets the stem surface: a least-squares line z(s) through the
// base points, with s the distance from the centre line along the blade's direction (not the
// radial distance, which grows across a wide blade at one height and flattens the line),
// evaluated at the stem radius, and kept within the base's own height range widened by the reach
// (a blade that leaves the stem steeply has an ill-conditioned line).
double ExtrapolatedHeight(const std::vector<Junction>& group, const PlantPoints& pts, const StemModel& stem, double reach) {
  const double a = MeanAngle(group);
  double ss = 0, sz = 0, sss = 0, ssz = 0, zmin = 1e30, zmax = -1e30;
  for (const auto& j : group) {
    Eigen::Vector3d e1, e2;
    Frame(stem.TangentAt(j.z), &e1, &e2);
    const double d = (pts.position[j.point] - stem.CentreAt(j.z)).dot(std::cos(a) * e1 + std::sin(a) * e2);
    ss += d;
    sz += j.z;
    sss += d * d;
    ssz += d * j.z;
    zmin = std::min(zmin, j.z);
    zmax = std::max(zmax, j.z);
  }
  const double n = static_cast<double>(group.size());
  const double var = sss / n - (ss / n) * (ss / n);
  const double zmean = sz / n;
  double z = zmean;
  if (var > 1e-8) {
    const double slope = (ssz / n - (ss / n) * zmean) / var;
    z = zmean + slope * (stem.RadiusAt(zmean) - ss / n);
  }
  return std::clamp(z, zmin - reach, zmax + reach);
}

// Connected patches of the points `ids` over a graph of k nearest neighbours up to `edge` apart;
// each patch as indices into `ids`.
std::vector<std::vector<size_t>> Patches(const PlantPoints& pts, const std::vector<size_t>& ids, int k_neighbours, double edge) {
  if (ids.empty()) return {};
  const pcl::PointCloud<pcl::PointXYZ>::Ptr cloud = ToPclCloud(pts.position, ids);
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  const int k = std::min<int>(k_neighbours + 1, static_cast<int>(ids.size()));
  const float max2 = static_cast<float>(edge * edge);
  std::vector<int> nb(static_cast<size_t>(k));
  std::vector<float> d2(static_cast<size_t>(k));
  return ConnectedComponents(ids.size(), [&](size_t i, std::vector<size_t>* adjacent) {
    const int found = tree.nearestKSearch((*cloud)[i], k, nb, d2);
    for (int j = 0; j < found; ++j)
      if (d2[static_cast<size_t>(j)] <= max2) adjacent->push_back(static_cast<size_t>(nb[static_cast<size_t>(j)]));
  });
}

}  // namespace

std::vector<Node> FindNodes(const StemModel& stem, const PlantPoints& pts, const PhenotypeOptions& o) {
  std::vector<Node> nodes;
  if (stem.empty()) return nodes;
  // Junctions may sit up to a stem radius above the top stem point (the top collar's blade).
  const double margin = std::max(1.5 * stem.radius.back(), 2 * o.node_min_shell_m);
  const auto shell = [&](double r) { return std::max((1 + o.node_radius_expansion) * r, r + o.node_min_shell_m); };
  const auto clusters = ClusterAlongAxis(Junctions(stem, pts, margin, shell), o.node_gap_m);
  struct Blade {
    double z0, z1, angle;
    size_t node;  // index in `nodes`: its height is the node's, also after the node moves down
  };
  std::vector<Blade> shell_blades;
  std::vector<int> shell_node_of(pts.position.size(), -1);  // the shell node a junction point seeds
  for (const auto& cluster : clusters) {
    if (static_cast<int>(cluster.size()) < o.node_min_points) continue;
    Node node;
    // The collar row is the lowest part of a blade's junction: a low percentile, robust to a
    // stray label below it, rather than the middle of the junction patch.
    std::vector<double> zs;
    for (const auto& j : cluster) zs.push_back(j.z);
    node.z = Percentile(zs, 0.05);
    node.position = stem.CentreAt(node.z);
    node.junction_points = static_cast<int>(cluster.size());
    Eigen::Vector3d e1, e2;
    Frame(stem.TangentAt(node.z), &e1, &e2);
    for (const auto& group : SplitByAngle(cluster, o)) {
      node.leaves.push_back(BladeOf(group, e1, e2));
      Blade blade{group.front().z, group.back().z, MeanAngle(group), nodes.size()};
      for (const auto& j : group) {
        shell_node_of[j.point] = static_cast<int>(nodes.size());
        blade.z0 = std::min(blade.z0, j.z);
        blade.z1 = std::max(blade.z1, j.z);
      }
      shell_blades.push_back(blade);
    }
    for (const auto& l : node.leaves)
      spdlog::debug("shell node z {:.4f}: blade of {} junction points", node.z, l.seeds.size());
    if (!node.leaves.empty()) nodes.push_back(node);
  }

  if (o.node_reach_m > 0) {
    const auto reach = [&](double r) { return r + o.node_reach_m; };
    const auto js = Junctions(stem, pts, margin + o.node_reach_m, reach);
    // A base group is explained by a shell blade on the same side of the stem whose junction
    // reaches within the base's height range (widened by the reach: a blade base climbs or drops
    // by up to about the reach before the shell would have caught it).
    const double separation = o.node_leaf_separation_deg * kPi / 180.0;
    // Base groups: connected patches of the reach points (edges up to nodes.reach_edge_m), not
    // clusters along the axis. A steep blade climbs up to 10 cm within the reach, so along the
    // axis the bases of phytomers i and i+2 (same side) chain into one cluster that the shell
    // blade of i explains, and the blades between them break the angular split; as surfaces
    // they stay apart.
    std::vector<std::vector<Junction>> clusters;
    if (o.node_reach_edge_m > 0) {
      std::vector<size_t> ids;
      for (const auto& j : js) ids.push_back(j.point);
      for (const auto& patch : Patches(pts, ids, o.leaf_k_neighbours, o.node_reach_edge_m)) {
        if (static_cast<int>(patch.size()) < o.node_reach_min_points) continue;
        clusters.emplace_back();
        for (size_t i : patch) clusters.back().push_back(js[i]);
      }
    } else {
      clusters = ClusterAlongAxis(js, o.node_gap_m);
    }
    // One patch can still hold two bases on the same side: a steep blade i passes the base of
    // blade i+2 and touches it. Near the stem (within a third of the reach) their points are
    // centimetres apart along the axis; each such inner cluster is a base of its own.
    std::vector<std::vector<Junction>> groups;
    for (const auto& cluster : clusters) {
      if (static_cast<int>(cluster.size()) < o.node_min_points) continue;
      for (const auto& group : SplitByAngle(cluster, o)) {
        std::vector<Junction> inner;
        if (o.node_reach_edge_m > 0)
          for (const auto& j : group)
            if ((pts.position[j.point] - stem.CentreAt(j.z)).norm() < stem.RadiusAt(j.z) + o.node_reach_m / 3) inner.push_back(j);
        std::vector<std::vector<Junction>> bases;
        for (auto& c : ClusterAlongAxis(inner, std::max(o.node_gap_m, o.node_reach_m / 3)))
          if (static_cast<int>(c.size()) >= o.node_min_points) bases.push_back(std::move(c));
        if (bases.size() < 2) {
          groups.push_back(group);
        } else {
          for (auto& b : bases) groups.push_back(std::move(b));
        }
      }
    }
    // Shell nodes on reconstructed clouds: the concave corner between blade and stem is hidden
    // from most views, so the lowest shell junction points lie above the collar by the missing
    // length of blade times the cosine of its insertion angle (tuning set: +4.5 mm mean on 44
    // shell nodes). The base patch holding the node's junction points gives the height where the
    // blade's base line meets the stem surface, the estimate the extrapolated nodes use (+0.0 mm
    // mean on 54). Taken only below the percentile (the collar is the lowest part of the
    // junction) and above the node below by at least the node gap. A steep blade (15-20 deg from
    // vertical) with 3 cm of its base hidden sits 1-1.5 cm high, so the gap is no bound on the
    // shift (the tuning set's three worst, 10-12 mm high, moved to within -4..-1 mm).
    struct BaseLine {
      double z = 0;   // where the base patch's line meets the stem surface
      int seeds = 0;  // the node's junction points in that patch
    };
    std::vector<BaseLine> shell_base(nodes.size());
    if (o.node_reach_edge_m > 0 && o.node_shell_base_height) {
      for (const auto& group : groups) {
        std::map<int, int> seeds;
        for (const auto& j : group)
          if (shell_node_of[j.point] >= 0) ++seeds[shell_node_of[j.point]];
        if (seeds.empty()) continue;
        const auto best = std::max_element(seeds.begin(), seeds.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
        auto& slot = shell_base[static_cast<size_t>(best->first)];
        if (best->second <= slot.seeds) continue;
        slot = {ExtrapolatedHeight(group, pts, stem, o.node_reach_m), best->second};
      }
    }
    for (size_t n = 0; n < shell_base.size(); ++n) {
      const double z = shell_base[n].z;
      const double below = n > 0 ? nodes[n - 1].z + o.node_gap_m : stem.base_z;
      if (shell_base[n].seeds == 0 || z >= nodes[n].z || z < below) continue;
      spdlog::debug("shell node z {:.4f}: its base line meets the stem at {:.4f}", nodes[n].z, z);
      nodes[n].z = z;
      nodes[n].position = stem.CentreAt(z);
    }
    {
      for (const auto& group : groups) {
        double z0 = 1e30, z1 = -1e30;
        for (const auto& j : group) {
          z0 = std::min(z0, j.z);
          z1 = std::max(z1, j.z);
        }
        const double angle = MeanAngle(group);
        bool explained = false;
        double z = 0;
        if (o.node_reach_edge_m > 0) {
          // A patch is one blade's surface: the shell explains it when it holds that blade's
          // junction points, or when a shell node sits at the height it extrapolates to (within
          // half the reach on the same side, a fragment of that blade; within the node gap on any
          // side, since the shell's blade direction at a sparse junction can be off).
          for (const auto& j : group)
            if (shell_node_of[j.point] >= 0) explained = true;
          z = ExtrapolatedHeight(group, pts, stem, o.node_reach_m);
          for (const auto& b : shell_blades) {
            const double node_z = nodes[b.node].z;  // nodes only grow at the back in this loop
            if ((std::abs(node_z - z) < 0.5 * o.node_reach_m && AngleBetween(b.angle, angle) < separation) ||
                std::abs(node_z - z) < o.node_gap_m)
              explained = true;
          }
        } else {
          for (const auto& b : shell_blades)
            if (b.z1 >= z0 - o.node_reach_m && b.z0 <= z1 + o.node_reach_m && AngleBetween(b.angle, angle) < separation) explained = true;
          z = ExtrapolatedHeight(group, pts, stem, o.node_reach_m);
        }
        spdlog::debug("reach group z {:.4f}..{:.4f} angle {:.0f} deg, {} points{}", z0, z1, angle * 180 / kPi, group.size(),
                      explained ? ", explained by a shell blade" : "");
        if (explained || z < stem.base_z) continue;  // below the stem base: a drooping strip, not a collar
        Node node;
        node.z = z;
        node.position = stem.CentreAt(node.z);
        node.junction_points = static_cast<int>(group.size());
        node.extrapolated = true;
        Eigen::Vector3d e1, e2;
        Frame(stem.TangentAt(node.z), &e1, &e2);
        node.leaves.push_back(BladeOf(group, e1, e2));
        nodes.push_back(node);
      }
    }
    std::sort(nodes.begin(), nodes.end(), [](const Node& a, const Node& b) { return a.z < b.z; });
  }
  return nodes;
}

// Second pass, after region growing (our addition): a blade that no region reached — its
// collar hidden and its base outside the shell, or its base within the reach but joined to a
// lower blade's base patch on the same side — is a connected patch of unreached leaf points.
// When the patch is a blade (at least nodes.unreached_min_points points, reaching beyond
// nodes.reach_m) whose base lies within the reach of the stem, that base gives an extrapolated
// node. When a node already sits at that height (within the node gap on any side: a sparse
// shell junction's blade direction can be off; within half the reach on the same side: a
// fragment of that node's blade) the base's points seed that node's blade instead.
int AddNodesForUnreachedBlades(const StemModel& stem, std::vector<Node>& nodes, const LeafRegions& regions,
                               const PlantPoints& pts, const PhenotypeOptions& o) {
  if (stem.empty() || o.node_reach_m <= 0 || o.node_unreached_min_points <= 0) return 0;
  std::vector<size_t> unreached;
  for (size_t i = 0; i < pts.position.size(); ++i)
    if (pts.label[i] == LabelValue(Label::kLeaf) && regions.region[i] < 0 && !regions.whorl[i]) unreached.push_back(i);
  if (static_cast<int>(unreached.size()) < o.node_unreached_min_points) return 0;
  std::vector<std::vector<size_t>> patches = Patches(pts, unreached, o.leaf_k_neighbours, o.leaf_max_edge_m);
  for (auto& patch : patches)
    for (size_t& i : patch) i = unreached[i];

  struct Side {
    double z, angle;
    size_t node, leaf;
  };
  std::vector<Side> sides;
  for (size_t n = 0; n < nodes.size(); ++n) {
    Eigen::Vector3d e1, e2;
    Frame(stem.TangentAt(nodes[n].z), &e1, &e2);
    for (size_t l = 0; l < nodes[n].leaves.size(); ++l) {
      const Eigen::Vector3d& d = nodes[n].leaves[l].direction;
      const double a = std::atan2(d.dot(e2), d.dot(e1));
      sides.push_back({nodes[n].z, a < 0 ? a + 2 * kPi : a, n, l});
    }
  }
  const double margin = std::max(1.5 * stem.radius.back(), 2 * o.node_min_shell_m) + o.node_reach_m;
  const double separation = o.node_leaf_separation_deg * kPi / 180.0;
  const auto reach = [&](double r) { return r + o.node_reach_m; };
  std::vector<Node> added;
  int changes = 0;
  for (const auto& patch : patches) {
    if (static_cast<int>(patch.size()) < o.node_unreached_min_points) continue;
    // A blade leaves the reach: some of it lies beyond it (a stray patch on the stem does not).
    bool leaves_reach = false;
    for (size_t i : patch) {
      const auto proj = stem.Project(pts.position[i], margin);
      if (!proj || proj->first > stem.RadiusAt(proj->second) + o.node_reach_m) {
        leaves_reach = true;
        break;
      }
    }
    if (!leaves_reach) continue;
    const auto base = Junctions(stem, pts, margin, reach, &patch);
    if (static_cast<int>(base.size()) < o.node_min_points) continue;
    // The patch is one blade; a second angular group within the reach is a stray part of it.
    std::vector<Junction> group;
    for (const auto& g : SplitByAngle(base, o))
      if (g.size() > group.size()) group = g;
    if (static_cast<int>(group.size()) < o.node_min_points) continue;
    const double z = ExtrapolatedHeight(group, pts, stem, o.node_reach_m);
    const double angle = MeanAngle(group);
    const Side* owner = nullptr;
    bool explained = false;
    for (const auto& s : sides) {
      const double dz = std::abs(s.z - z);
      const bool same_side = AngleBetween(s.angle, angle) < separation;
      if (dz < o.node_reach_m && same_side) explained = true;
      if ((dz < o.node_gap_m || (dz < 0.5 * o.node_reach_m && same_side)) && (!owner || dz < std::abs(owner->z - z))) owner = &s;
    }
    spdlog::debug("unreached patch of {} points, base {} points at z {:.4f}, angle {:.0f} deg{}", patch.size(), group.size(), z,
                  angle * 180 / kPi, owner ? ", seeds the node there" : explained ? ", explained by a node's blade" : "");
    if (owner) {
      for (const auto& j : group) nodes[owner->node].leaves[owner->leaf].seeds.push_back(j.point);
      ++changes;
      continue;
    }
    if (explained || z < stem.base_z) continue;
    Node node;
    node.z = z;
    node.position = stem.CentreAt(z);
    node.junction_points = static_cast<int>(group.size());
    node.extrapolated = true;
    Eigen::Vector3d e1, e2;
    Frame(stem.TangentAt(z), &e1, &e2);
    node.leaves.push_back(BladeOf(group, e1, e2));
    sides.push_back({z, angle, nodes.size() + added.size(), 0});
    added.push_back(node);
  }
  changes += static_cast<int>(added.size());
  for (auto& n : added) nodes.push_back(std::move(n));
  std::stable_sort(nodes.begin(), nodes.end(), [](const Node& a, const Node& b) { return a.z < b.z; });
  return changes;
}

}  // namespace phenopod
