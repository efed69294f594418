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
// Raw restrict pointers and preallocated stacks (every point is pushed at most once): through
// the vectors, each state store (a char may alias anything) made the compiler reload the graph's
// and the stacks' pointers (perf). Callers pass lambdas over raw pointers for the same reason.
template <class In, class KnownLarge, class Remove>
void RemoveSmallRegions(const Features& f, size_t n, int min_points, In in, KnownLarge known_large, Remove remove) {
  if (min_points <= 1) return;  // every region has a point
  thread_local std::vector<uint8_t> state_buf;  // 0 unknown, 1 in a large region, 2 searched and too small
  thread_local std::vector<int32_t> stack_buf, members_buf, seeds_buf;
  state_buf.assign(n, 0);
  stack_buf.resize(n);
  members_buf.resize(n);
  seeds_buf.resize(n + 1);
  uint8_t* __restrict state = state_buf.data();
  int32_t* __restrict stack = stack_buf.data();
  int32_t* __restrict members = members_buf.data();
  int32_t* __restrict seeds = seeds_buf.data();
  const int32_t* __restrict start = f.start.data();
  const int32_t* __restrict adj = f.adj.data();
  const size_t enough = static_cast<size_t>(min_points);
  // The seeds first, in order and without branches (the tests on every pixel mispredicted).
  // Measured (bench-tof, same run): the further noise filter 0.44 -> 0.32 ms per frame.
  size_t count = 0;
  for (size_t s = 0; s < n; ++s) {
    seeds[count] = static_cast<int32_t>(s);
    count += static_cast<bool>(in(s)) & !static_cast<bool>(known_large(s));
  }
  for (size_t e = 0; e < count; ++e) {
    const size_t s = static_cast<size_t>(seeds[e]);
    if (!in(s) || state[s]) continue;  // removed or reached since
    size_t member_count = 0, stack_size = 0;
    members[member_count++] = static_cast<int32_t>(s);
    stack[stack_size++] = static_cast<int32_t>(s);
    state[s] = 2;
    bool large = false;
    while (stack_size > 0 && !large) {
      const size_t p = static_cast<size_t>(stack[--stack_size]);
      for (int32_t k = start[p]; k < start[p + 1]; ++k) {
        const size_t q = static_cast<size_t>(adj[static_cast<size_t>(k)]);
        if (!in(q) || state[q] == 2) continue;
        if (state[q] == 1 || known_large(q)) {
          large = true;
          break;
        }
        state[q] = 2;
        members[member_count++] = static_cast<int32_t>(q);
        stack[stack_size++] = static_cast<int32_t>(q);
      }
      if (member_count >= enough) large = true;
    }
    for (size_t m = 0; m < member_count; ++m) {
      const size_t p = static_cast<size_t>(members[m]);
      state[p] = large ? 1 : 2;
      if (!large) remove(p);
    }
  }
}

}  // namespace phenopod::crop
