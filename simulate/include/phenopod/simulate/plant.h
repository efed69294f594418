#pragma once
// The procedural sorghum plant: a slightly curved, tapered stem of sheaths, one blade per collar,
// an optional young whorl and tiller, and its ground truth computed from the model's own geometry
// with FORMATS.md's trait definitions. Deterministic for a seed.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/json_io.h"
#include "phenopod/simulate/mesh.h"
#include "phenopod/simulate/options.h"
#include "phenopod/simulate/random.h"

namespace phenopod::sim {

// The stem axis: a curve through the base, parameterised by height above the base.
struct StemAxis {
  Eigen::Vector3d base{0, 0, 0};
  Eigen::Vector2d lean{0, 0};  // xy offset reached at the top, growing with height squared
  double height = 1.0;         // z extent of the axis

  Eigen::Vector3d At(double z) const;       // point at height z above the base
  Eigen::Vector3d Tangent(double z) const;  // unit, upward
  double ArcLength(double z0, double z1) const;
};

// What the generator drew for one leaf, and what its geometry measures.
struct LeafTruth {
  int phytomer = 0;                 // 1 = lowest
  // construction parameters
  double insertion_angle_deg = 0;
  double azimuth_param_deg = 0;
  double length_param_m = 0;
  double max_width_param_m = 0;
  double droop_deg = 0;
  double twist_deg = 0;
  // measured from the geometry, FORMATS.md definitions
  Eigen::Vector3d node;             // on the axis at the collar height
  Eigen::Vector3d collar;           // where the midrib leaves the stem surface
  double node_height_m = 0;
  double internode_length_m = 0;
  double stem_diameter_m = 0;
  double leaf_length_m = 0;
  double leaf_max_width_m = 0;
  double leaf_area_m2 = 0;
  double leaf_angle_deg = 0;
  double leaf_azimuth_deg = 0;
  std::vector<Eigen::Vector3d> midrib;  // collar to tip
  // where its blade sits in the plant mesh (for wind)
  int first_vertex = 0;
  int vertex_count = 0;
};

struct Plant {
  StemAxis axis;
  std::vector<double> collar_heights;   // z of each collar above the base, lowest first
  double base_diameter_m = 0;
  double top_diameter_ratio = 0;       // diameter below the top collar / base diameter
  std::vector<LeafTruth> leaves;
  bool has_whorl = false;
  bool has_tiller = false;
  double plant_height_m = 0;            // highest point, world z
  Mesh mesh;

  // gt/plant.json content (without the scan fields), SI units as FORMATS.md names them.
  Json TruthJson() const;
};

// Builds a plant with its stem base at `base`. `label_override` (e.g. kOtherPlant for the
// neighbouring rows) replaces stem and leaf labels and clears phytomer ids.
Plant BuildSorghum(const PlantOptions& options, uint64_t seed, const Eigen::Vector3d& base,
                   Label label_override = Label::kUnlabeled);

// Visible stem diameter (sheath included) at height z above the base, as the model builds it.
double StemDiameterAt(const Plant& plant, double z);

// Wind: rotates each blade about a horizontal axis through its collar by a small random angle,
// independently per call; returns the perturbed mesh (the plant's ground truth is unchanged).
Mesh WithWind(const Plant& plant, double sigma_deg, Rng& rng);

}  // namespace phenopod::sim
