#pragma once
// Scene context around the plant: the field (soil, neighbouring rows) and the greenhouse (pot,
// turntable, bench, backdrop, floor).

#include <cstdint>
#include <vector>

#include "phenopod/core/ply.h"
#include "phenopod/simulate/mesh.h"
#include "phenopod/simulate/options.h"
#include "phenopod/simulate/plant.h"

namespace phenopod::sim {

constexpr double kRowSpacingM = 0.75;  // sorghum rows, FORMATS.md's field layout

struct FieldScene {
  Plant plant;        // the scanned plant, stem base at the origin
  Mesh surroundings;  // soil and the plants of the adjacent rows
};

// The scanned plant at the origin, rows along x, adjacent rows at y = +-0.75 m.
FieldScene BuildFieldScene(const SimulateOptions& options, uint64_t seed);

struct GreenhouseScene {
  Plant plant;      // stem base at the origin = pot soil level
  Mesh rotating;    // turns with the turntable: pot, pot soil, turntable plate
  Mesh fixed;       // bench, backdrop, floor
};

GreenhouseScene BuildGreenhouseScene(const SimulateOptions& options, uint64_t seed);

// Rotates a mesh about the world z axis (the turntable axis) by `degrees`.
Mesh RotatedAboutZ(const Mesh& mesh, double degrees);

// Samples the mesh surface uniformly with about one point per spacing^2 of area, with normals,
// `label` and `phytomer` columns (gt/points.ply). Only points inside [lo, hi] are kept.
PlyCloud SampleSurface(const Mesh& mesh, double spacing, uint64_t seed,
                       const Eigen::Vector3d& lo, const Eigen::Vector3d& hi);

}  // namespace phenopod::sim
