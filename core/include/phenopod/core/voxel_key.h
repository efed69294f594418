#pragma once
// The cell of a regular voxel grid that a point falls in, as a hash-map key: for voxel averages
// (pod fusion, turntable fusion) and for per-cell features (segment's features.voxel_m).

#include <cmath>
#include <cstddef>
#include <cstdint>

namespace phenopod {

struct VoxelKey {
  int64_t x = 0, y = 0, z = 0;
  // The cell of (px, py, pz) on a grid of 1 / cells_per_m metres with a corner at the origin.
  static VoxelKey Of(double px, double py, double pz, double cells_per_m) {
    return {static_cast<int64_t>(std::floor(px * cells_per_m)), static_cast<int64_t>(std::floor(py * cells_per_m)),
            static_cast<int64_t>(std::floor(pz * cells_per_m))};
  }
  bool operator==(const VoxelKey& o) const { return x == o.x && y == o.y && z == o.z; }
};

struct VoxelHash {
  size_t operator()(const VoxelKey& k) const { return static_cast<size_t>(k.x * 73856093LL ^ k.y * 19349663LL ^ k.z * 83492791LL); }
};

}  // namespace phenopod
