#pragma once
// Connected components of a neighbour graph over points 0..n-1, shared by the leaf-patch passes
// of nodes.cc (k nearest neighbours up to an edge length) and plant.cc (a radius graph). PCL's
// EuclideanClusterExtraction covers only the radius graph, and it reorders and size-filters its
// clusters; the callers here rely on the seed order below.

#include <cstddef>
#include <vector>

namespace phenopod {

// Depth-first flood fill from each unlabelled point in index order. `neighbours(i, &adjacent)`
// fills the points joined to point i (the graph need not be symmetric: a point joins the
// component of the first labelled point that lists it). Each component lists its points in the
// order they were reached.
template <class Neighbours>
std::vector<std::vector<size_t>> ConnectedComponents(size_t n, Neighbours&& neighbours) {
  std::vector<std::vector<size_t>> components;
  std::vector<int> label(n, -1);
  std::vector<size_t> adjacent, stack;
  for (size_t s = 0; s < n; ++s) {
    if (label[s] >= 0) continue;
    const int c = static_cast<int>(components.size());
    components.emplace_back();
    stack.assign(1, s);
    label[s] = c;
    while (!stack.empty()) {
      const size_t i = stack.back();
      stack.pop_back();
      components.back().push_back(i);
      adjacent.clear();
      neighbours(i, &adjacent);
      for (const size_t j : adjacent)
        if (label[j] < 0) {
          label[j] = c;
          stack.push_back(j);
        }
    }
  }
  return components;
}

}  // namespace phenopod
