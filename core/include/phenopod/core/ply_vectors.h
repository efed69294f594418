#pragma once
// 3-vector columns of a PlyCloud (positions, normals), written from Eigen vectors: the x/y/z and
// nx/ny/nz triples that every cloud writer otherwise splits into six vectors by hand.

#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "phenopod/core/ply.h"

namespace phenopod {

// Appends (or replaces) the three float32 columns `names` from `values`.
inline void SetVectorColumns(PlyCloud& cloud, const std::array<std::string, 3>& names, const std::vector<Eigen::Vector3d>& values) {
  for (int axis = 0; axis < 3; ++axis) {
    std::vector<double> column;
    column.reserve(values.size());
    for (const auto& v : values) column.push_back(v[axis]);
    cloud.SetColumn(names[static_cast<size_t>(axis)], PlyType::kFloat32, std::move(column));
  }
}

// Positions then normals, as x y z nx ny nz.
inline void SetPointColumns(PlyCloud& cloud, const std::vector<Eigen::Vector3d>& positions, const std::vector<Eigen::Vector3d>& normals) {
  SetVectorColumns(cloud, {"x", "y", "z"}, positions);
  SetVectorColumns(cloud, {"nx", "ny", "nz"}, normals);
}

}  // namespace phenopod
