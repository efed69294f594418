#pragma once
// Removal of small 3-D regions over a ToF frame's neighbour graph (Features::start/adj, 10 mm
// connectivity): the further noise filter (step 3) and the crop steps' region filters share it.
// A template so that the membership tests inline into the search on the per-frame hot path.

#include <cstddef>
#include <cstdint>
#include <vector>

#include "phenopod/segment/crop.h"

namespace phenopod::crop {

// Calls remove(i) for every point i with in(i) whose region (the points with in() connected
// through f's graph) has fewer than min_points points; remove(i) must make in(i) false. A search
// stops as soon as its region is proven large enough: min_points found, or a point reached that
// is already known to be in a large region, or one with known_large() (e.g. enough neighbours of
// its own), so a large region is never walked whole.
template <class In, class KnownLarge, class Remove>
void RemoveSmallRegions(const Features& f, size_t n, int min_points, In in, KnownLarge known_large, Remove remove) {
  if (min_points <= 1) return;  // every region has a point
  thread_local std::vector<uint8_t> state;  // 0 unknown, 1 in a large region, 2 searched and too small
  thread_local std::vector<int32_t> stack, members, seeds;
  state.assign(n, 0);
  // The seeds first, in order and without branches (the tests on every pixel mispredicted).
  // Measured (bench-tof, same run): the further noise filter 0.44 -> 0.32 ms per frame.
  seeds.resize(n + 1);
  size_t count = 0;
  for (size_t s = 0; s < n; ++s) {
    seeds[count] = static_cast<int32_t>(s);
    count += static_cast<bool>(in(s)) & !static_cast<bool>(known_large(s));
  }
  for (size_t e = 0; e < count; ++e) {
    const size_t s = static_cast<size_t>(seeds[e]);
    if (!in(s) || state[s]) continue;  // removed or reached since
    members.assign(1, static_cast<int32_t>(s));
    stack.assign(1, static_cast<int32_t>(s));
    state[s] = 2;
    bool large = false;
    while (!stack.empty() && !large) {
      const size_t p = static_cast<size_t>(stack.back());
      stack.pop_back();
      for (int32_t k = f.start[p]; k < f.start[p + 1]; ++k) {
        const size_t q = static_cast<size_t>(f.adj[static_cast<size_t>(k)]);
        if (!in(q) || state[q] == 2) continue;
        if (state[q] == 1 || known_large(q)) {
          large = true;
          break;
        }
        state[q] = 2;
        members.push_back(static_cast<int32_t>(q));
        stack.push_back(static_cast<int32_t>(q));
      }
      if (static_cast<int>(members.size()) >= min_points) large = true;
    }
    for (int32_t p : members) {
      state[static_cast<size_t>(p)] = large ? 1 : 2;
      if (!large) remove(static_cast<size_t>(p));
    }
  }
}

}  // namespace phenopod::crop
