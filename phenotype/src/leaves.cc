// Leaves: Algorithm 1 of the pod paper (region growing from a node's junction points: a
// neighbour joins when its normal agrees within epsilon_th1, and grows on only when its
// curvature is below epsilon_th2), run for every blade at once as a multi-source Dijkstra over
// the k-nearest-neighbour graph of the leaf points, so that a point two regions compete for
// goes to the one geodesically closer to its node.
//
// Written here rather than with pcl::RegionGrowing because PCL's class picks its own seeds (the
// flattest points) and grows one region at a time with no competition between seeds; the issue
// needs seeds at the nodes and geodesic conflict resolution.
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
  struct Item {
    double d;
    size_t li;
    int region;
    bool operator>(const Item& other) const { return d > other.d; }
  };
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
  for (size_t li = 0; li < leaf.size(); ++li)
    if (seed_of[leaf[li]] >= 0) queue.push({0.0, li, seed_of[leaf[li]]});
  std::vector<bool> settled(leaf.size(), false);
  while (!queue.empty()) {
    const Item item = queue.top();
    queue.pop();
    if (settled[item.li]) continue;
    settled[item.li] = true;
    const size_t i = leaf[item.li];
    out.region[i] = item.region;
    out.geodesic[i] = item.d;
    // Algorithm 1: a member grows on only when it is flat enough (seeds always do).
    if (seed_of[i] < 0 && pts.curvature[i] >= o.leaf_curvature_max) continue;
    for (int lj : neighbours[item.li]) {
      const size_t sj = static_cast<size_t>(lj);
      if (settled[sj]) continue;
      const size_t j = leaf[sj];
      if (out.whorl[j]) continue;
      if (std::abs(pts.normal[i].dot(pts.normal[j])) < cos_limit) continue;
      queue.push({item.d + (pts.position[i] - pts.position[j]).norm(), sj, item.region});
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
