// Leaves: Algorithm 1 of the pod paper (region growing from a node's junction points: a
// neighbour joins when its normal agrees within epsilon_th1, and grows on only when its
// curvature is below epsilon_th2), run for every blade at once as a multi-source Dijkstra over
// the k-nearest-neighbour graph of the leaf points, so that a point two regions compete for
// goes to the one geodesically closer to its node.
//
// Written here rather than with pcl::RegionGrowing because PCL's class picks its own seeds (the
// flattest points) and grows one region at a time with no competition between seeds; the issue
// needs seeds at the nodes and geodesic conflict resolution, and crossing blades need the
// competition to follow each blade's continuity (below).
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <cmath>
#include <queue>

#include "phenopod/core/labels.h"
#include "pcl_cloud.h"
#include "phenopod/phenotype/method.h"

namespace phenopod {

LeafRegions GrowLeaves(const StemModel& stem, const std::vector<Node>& nodes, const PlantPoints& pts,
                       const PhenotypeOptions& o) {
  const size_t n = pts.position.size();
  LeafRegions out;
  out.region.assign(n, -1);
  out.geodesic.assign(n, 0.0);
  out.whorl.assign(n, false);

  std::vector<size_t> leaf;  // leaf-point index -> plant point
  std::vector<long> local(n, -1);
  for (size_t i = 0; i < n; ++i) {
    if (pts.label[i] != LabelValue(Label::kLeaf)) continue;
    local[i] = static_cast<long>(leaf.size());
    leaf.push_back(i);
  }
  if (leaf.empty()) return out;

  std::vector<int> seed_of(n, -1);
  int region_count = 0;
  for (const auto& node : nodes)
    for (const auto& l : node.leaves) {
      for (size_t s : l.seeds) seed_of[s] = region_count;
      ++region_count;
    }

  // The young whorl: leaf-labelled rolled leaves on the axis continued above the stem top, inside
  // the stem's radius (a blade leaves from the stem surface outwards, so it never is). It is not
  // a blade and must not feed the top leaf's region.
  if (!stem.empty()) {
    const Eigen::Vector3d top = stem.CentreAt(stem.top_z), t = stem.TangentAt(stem.top_z);
    const double limit = 0.95 * stem.radius.back();
    for (size_t i : leaf) {
      if (seed_of[i] >= 0) continue;
      const Eigen::Vector3d v = pts.position[i] - top;
      const double along = v.dot(t);
      if (along > 0 && (v - along * t).norm() < limit) out.whorl[i] = true;
    }
  }

  const pcl::PointCloud<pcl::PointXYZ>::Ptr cloud = ToPclCloud(pts.position, leaf);
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  const int k = std::min<int>(o.leaf_k_neighbours + 1, static_cast<int>(leaf.size()));
  std::vector<std::vector<int>> neighbours(leaf.size());
  {
    std::vector<int> ids;
    std::vector<float> d2;
    const float max2 = static_cast<float>(o.leaf_max_edge_m * o.leaf_max_edge_m);
#pragma omp parallel for schedule(static) private(ids, d2)
    for (long li = 0; li < static_cast<long>(leaf.size()); ++li) {
      ids.resize(static_cast<size_t>(k));
      d2.resize(static_cast<size_t>(k));
      const int found = tree.nearestKSearch((*cloud)[static_cast<size_t>(li)], k, ids, d2);
      auto& nb = neighbours[static_cast<size_t>(li)];
      for (int j = 0; j < found; ++j)
        if (ids[static_cast<size_t>(j)] != li && d2[static_cast<size_t>(j)] <= max2) nb.push_back(ids[static_cast<size_t>(j)]);
    }
  }

  const double cos_limit = std::cos(o.leaf_normal_angle_deg * 3.14159265358979323846 / 180.0);
  // Crossing blades (leaves.continuity_angle_deg): where a steep blade runs up past the base of
  // the blade two nodes above it on the same side, the two surfaces cross, and the upper blade's
  // seeds, being nearer, reach the crossing first and flow on into the lower blade's outer part.
  // The smoothed normals turn gradually across the crossing (the fit blends the two sheets
  // there), so the neighbour-to-neighbour test passes. Compared with the normal the path had
  // leaves.continuity_length_m behind it, the turn onto the other sheet is the two blades'
  // inclination difference (30-40 deg). A step that turns more than the limit is not refused
  // (a blade's own droop can turn as much, and nothing else would reach its tip): it counts as a
  // turn, and the queue orders by turns first, then distance, so a point goes to the region
  // whose path reaches it with the fewest turns, the geodesically nearest among those. Paths
  // shorter than the length (at the collar) are not tested.
  // The lower blade's region still meets the band at the crossing that the upper one settled
  // before it turned; it may pass through up to leaves.pass_through_m of another region's points
  // (settling them for itself without taking them) to reach its own outer part beyond.
  const bool continuity = o.leaf_continuity_angle_deg > 0;
  const bool pass = o.leaf_pass_through_m > 0;
  const double cos_continuity = std::cos(o.leaf_continuity_angle_deg * 3.14159265358979323846 / 180.0);
  struct State {       // a point settled by a region: its owner, or one passing through
    size_t li;
    double d;
    long parent;       // state it was reached from (-1: a seed)
    double foreign;    // length of the path's current run through another region's points
  };
  struct Item {
    int turns;         // steps where the path failed the continuity test
    double d;
    size_t li;
    int region;
    long parent;
    bool operator>(const Item& other) const { return turns != other.turns ? turns > other.turns : d > other.d; }
  };
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
  for (size_t li = 0; li < leaf.size(); ++li)
    if (seed_of[leaf[li]] >= 0) queue.push({0, 0.0, li, seed_of[leaf[li]], -1});
  std::vector<State> states;
  // The owner of leaf point li is out.region[leaf[li]] (-1: none yet).
  auto owner = [&](size_t li) { return out.region[leaf[li]]; };
  // (point, region) settled by a region passing through, one flag per pair: looked up for every
  // neighbour another region owns, so a flat array rather than a hash set.
  const size_t regions = static_cast<size_t>(std::max(region_count, 1));
  std::vector<uint8_t> passed(pass ? leaf.size() * regions : 0, 0);
  auto settled = [&](size_t li, int region) {
    const int own = owner(li);
    return own == region || (own >= 0 && pass && passed[li * regions + static_cast<size_t>(region)] != 0);
  };
  while (!queue.empty()) {
    const Item item = queue.top();
    queue.pop();
    const bool unowned = owner(item.li) < 0;  // first region here: it takes the point
    if (!unowned && (!pass || settled(item.li, item.region))) continue;
    const size_t i = leaf[item.li];
    const State* from = item.parent < 0 ? nullptr : &states[static_cast<size_t>(item.parent)];
    const double foreign = unowned || !from ? 0.0 : from->foreign + (item.d - from->d);
    if (unowned) {
      out.region[i] = item.region;
      out.geodesic[i] = item.d;
    } else {
      passed[item.li * regions + static_cast<size_t>(item.region)] = 1;
    }
    const long self = static_cast<long>(states.size());
    states.push_back({item.li, item.d, item.parent, foreign});
    // Algorithm 1: a member grows on only when it is flat enough (seeds always do).
    if (seed_of[i] < 0 && pts.curvature[i] >= o.leaf_curvature_max) continue;
    if (foreign > o.leaf_pass_through_m) continue;
    // The normal the path had continuity_length_m back (none on a shorter path).
    const Eigen::Vector3d* behind = nullptr;
    if (continuity)
      for (long a = item.parent; a >= 0; a = states[static_cast<size_t>(a)].parent)
        if (item.d - states[static_cast<size_t>(a)].d >= o.leaf_continuity_length_m) {
          behind = &pts.normal[leaf[states[static_cast<size_t>(a)].li]];
          break;
        }
    for (int lj : neighbours[item.li]) {
      const size_t sj = static_cast<size_t>(lj);
      if (pass ? settled(sj, item.region) : owner(sj) >= 0) continue;
      const size_t j = leaf[sj];
      if (out.whorl[j]) continue;
      if (std::abs(pts.normal[i].dot(pts.normal[j])) < cos_limit) continue;
      const int turn = behind && std::abs(behind->dot(pts.normal[j])) < cos_continuity ? 1 : 0;
      queue.push({item.turns + turn, item.d + (pts.position[i] - pts.position[j]).norm(), sj, item.region, self});
    }
  }

  // Regions too small to be blades give their points back.
  std::vector<int> size(static_cast<size_t>(region_count), 0);
  for (size_t i : leaf)
    if (out.region[i] >= 0) ++size[static_cast<size_t>(out.region[i])];
  for (size_t i : leaf)
    if (out.region[i] >= 0 && size[static_cast<size_t>(out.region[i])] < o.leaf_min_points) out.region[i] = -1;
  for (size_t i : leaf)
    if (out.region[i] < 0 && !out.whorl[i]) ++out.unreached;
  return out;
}

}  // namespace phenopod
