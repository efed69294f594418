#pragma once
// The phenotype method as library functions that tests call directly: stem, nodes, leaves,
// traits. Units are SI (metres, radians converted to degrees only in the traits).

#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/error.h"
#include "phenopod/core/json_io.h"
#include "phenopod/phenotype/phenotype.h"

namespace phenopod {

// The plant's points: stem- and leaf-labelled points of the cloud, with normals and curvature.
struct PlantPoints {
  std::vector<Eigen::Vector3d> position;
  std::vector<Eigen::Vector3d> normal;   // unit; orientation arbitrary
  std::vector<double> curvature;         // PCA surface variation, lambda0 / (l0 + l1 + l2)
  std::vector<uint8_t> label;            // Label enum: kStem or kLeaf
  std::vector<size_t> source;            // row in the input cloud
};

// Measures the leaf points' surface noise and, when it reaches leaves.smoothing_min_noise_m,
// moves every leaf point onto a moving-least-squares surface fitted over
// leaves.smoothing_radius_m (PCL), taking its normal from that surface when normals are present.
// Stem points are untouched.
struct LeafSmoothing {
  double noise_m = 0;  // median RMS distance of a leaf point's normal_k neighbours from their plane
  size_t moved = 0;    // leaf points moved (0: smoothing did not run)
};
LeafSmoothing SmoothLeafSurface(PlantPoints& points, const PhenotypeOptions& options);

// Fills normals (when `have_normals` is false) and curvature from k nearest neighbours (PCL).
void EstimateNormalsAndCurvature(PlantPoints& points, int k, bool have_normals);

// One cylinder piece: the axis through `point` with direction `axis` (unit, upward), radius.
struct StemSegment {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();
  double radius = 0;
  double z0 = 0, z1 = 0;  // height range of the piece
  int inliers = 0;
  double rms_m = 0;       // RMS point-to-surface distance of the inliers after refinement
};

// The stem: pieces, and the continuous centre line they blend into, sampled by height.
struct StemModel {
  std::vector<StemSegment> segments;
  std::vector<double> z;                  // sample heights, ascending, 2 mm apart
  std::vector<Eigen::Vector3d> centre;    // centre line at each sample
  std::vector<double> radius;             // blended radius at each sample
  double base_z = 0, top_z = 0;           // extent of the main stem's points
  std::vector<std::string> warnings;

  bool empty() const { return z.empty(); }
  Eigen::Vector3d CentreAt(double height) const;
  double RadiusAt(double height) const;
  Eigen::Vector3d TangentAt(double height) const;
  double ArcLength(double z0, double z1) const;
  // Distance of p from the centre line and the height of its foot; nullopt when p lies beyond
  // the sampled extent by more than `margin`.
  std::optional<std::pair<double, double>> Project(const Eigen::Vector3d& p, double margin) const;
};

// The stem cannot be measured on this cloud: too few stem-labelled points, or no cylinder piece
// fits them. An InputError (naming the labels file) for FitStem's callers; MeasurePlant turns it
// into status "no_stem", since a partial view whose stem is hidden (a pod scan of the plant's
// base behind a leaf) is a legitimate observation of a plant, not a malformed file.
class StemNotMeasured : public InputError {
 public:
  using InputError::InputError;
};

// Piecewise RANSAC (PCL SACSegmentationFromNormals, SACMODEL_CYLINDER) plus Ceres refinement.
// Throws StemNotMeasured naming `source` when there are too few stem points or no piece fits.
StemModel FitStem(const PlantPoints& points, const PhenotypeOptions& options, const std::string& source);

// Ceres fit of a circle's centre offset and radius in the slab |height - z| <= half around
// the centre line (axis direction fixed); nullopt with too few points.
std::optional<double> StemDiameterAt(const StemModel& stem, const PlantPoints& points, double z,
                                     double half, const PhenotypeOptions& options);

struct NodeLeaf {
  Eigen::Vector3d direction = Eigen::Vector3d::UnitX();  // unit, perpendicular to the axis, towards the blade
  std::vector<size_t> seeds;    // junction points (indices into PlantPoints) of this blade
};

struct Node {
  double z = 0;                 // height of the collar on the centre line
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // on the centre line
  std::vector<NodeLeaf> leaves; // usually one; two when two blades leave one node
  int junction_points = 0;
  bool extrapolated = false;    // found from a blade base within nodes.reach_m, not the shell
};

// Leaf points inside the expanded cylinders, clustered along the axis, then around it.
std::vector<Node> FindNodes(const StemModel& stem, const PlantPoints& points, const PhenotypeOptions& options);

struct LeafRegions;
// Blades no region reached: connected patches of unreached leaf points (nodes.unreached_min_points
// or more) that leave the stem within nodes.reach_m. Each gives an extrapolated node, or seeds the
// node already at its height. Returns the number of nodes added or seeded; MeasurePlant grows the
// regions again when it is not 0.
int AddNodesForUnreachedBlades(const StemModel& stem, std::vector<Node>& nodes, const LeafRegions& regions,
                               const PlantPoints& points, const PhenotypeOptions& options);

// Region growing from every node's seeds at once (Algorithm 1 with geodesic competition).
struct LeafRegions {
  std::vector<int> region;         // per point: index into the flattened node leaves, or -1
  std::vector<double> geodesic;    // per point: graph distance to its region's seeds
  int unreached = 0;               // leaf points no region reached (excluding whorl points)
  std::vector<bool> whorl;         // leaf points inside the expanded cylinder above the stem top
};
LeafRegions GrowLeaves(const StemModel& stem, const std::vector<Node>& nodes, const PlantPoints& points,
                       const PhenotypeOptions& options);

// Traits of one blade from its points (collar at the stem surface given).
struct LeafTraits {
  double length_m = 0;
  double max_width_m = 0;
  double area_m2 = 0;
  double angle_deg = 0;
  double azimuth_deg = 0;
  std::vector<Eigen::Vector3d> midrib;  // collar to tip
  int points = 0;
};
LeafTraits MeasureLeaf(const std::vector<Eigen::Vector3d>& points, const std::vector<double>& geodesic,
                       const Eigen::Vector3d& collar, const Eigen::Vector3d& stem_up);

// One-sided area of an unstructured patch: local Delaunay triangulation in the patch's own
// parameter plane (PCA), long edges dropped, plus the half-spacing boundary strip.
double PatchArea(const std::vector<Eigen::Vector3d>& points);

struct Phytomer {
  int index = 0;                        // 1 = lowest
  int node = 0;                         // index into nodes
  int region = -1;                      // index into the flattened leaves
  std::optional<double> node_height_m, internode_length_m, stem_diameter_m;
  std::optional<LeafTraits> leaf;
  Eigen::Vector3d node_position = Eigen::Vector3d::Zero(), collar = Eigen::Vector3d::Zero();
};

struct PlantResult {
  StemModel stem;
  std::vector<Node> nodes;
  std::vector<Phytomer> phytomers;
  LeafRegions regions;
  std::optional<double> plant_height_m;
  std::optional<double> stem_diameter_mean_m, stem_diameter_base_m, internode_length_mean_m;
  double leaf_area_total_m2 = 0;
  double unreached_leaf_area_m2 = 0;
  int node_count = 0, leaf_count = 0;
  std::map<std::string, double> seconds;  // wall time of each step
  double spacing_m = 0;                 // median nearest-neighbour distance of the plant points
  std::string status = "ok";
  std::vector<std::string> warnings;
  std::vector<int> point_phytomer;      // per plant point
  Json ToJson() const;
};

// The whole method on a plant's points. When the stem cannot be measured (StemNotMeasured), the
// result has status "no_stem", the reason as its warning, and no trait measured.
PlantResult MeasurePlant(const PlantPoints& points, const PhenotypeOptions& options, const std::string& source);

}  // namespace phenopod
