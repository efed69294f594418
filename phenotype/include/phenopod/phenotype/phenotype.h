#pragma once
// The phenotype stage: WORK/segment/labels.ply in, WORK/phenotype/ phytomers, traits and tables
// out (FORMATS.md; docs/phenotype.md). Section III-E of the pod paper: stem cylinders, nodes from
// the 25 %-expanded cylinder, region-grown leaves (Algorithm 1), phytomers, then the traits
// breeders record.

#include <filesystem>
#include <string>
#include <vector>

#include "phenopod/core/config.h"

namespace phenopod {

struct PhenotypeOptions {
  static constexpr const char* kSection = "phenotype";

  // stem: piecewise RANSAC cylinders (PCL), refined with Ceres
  int stem_min_points = 50;                // fewer stem-labelled points than this: no stem fit
  double stem_segment_length_m = 0.08;     // length of one cylinder piece along the axis
  double stem_segment_overlap = 0.5;       // fraction by which neighbouring pieces overlap
  double stem_radius_min_m = 0.002;        // RANSAC radius limits (PCL applies them only when both are set)
  double stem_radius_max_m = 0.03;
  int stem_ransac_iterations = 2000;       // PCL's default of 50 finds no stem in clutter
  double stem_distance_threshold_m = 0.003;  // RANSAC inlier distance to the cylinder surface
  double stem_normal_weight = 0.1;         // weight of the normal angle in PCL's cylinder distance
  double stem_axis_prior_deg = 30;         // the axis lies within this angle of +z
  double stem_robust_loss_m = 0.0015;      // Huber scale of the Ceres point-to-surface residual
  double stem_diameter_window_m = 0.01;    // half-height of the slab fitted at mid-internode
  // nodes
  double node_radius_expansion = 0.25;     // the paper's 25 % radius growth that finds leaf junctions
  double node_min_shell_m = 0.005;         // the expanded shell is at least this thick (a thin stem's 25 % holds no samples)
  double node_gap_m = 0.01;                // junction points further apart along the axis: two nodes
  int node_min_points = 3;                 // junction points a node needs
  double node_reach_m = 0.03;              // a blade base this far from the stem surface, unexplained by the shell, gives a node (0: off)
  double node_leaf_separation_deg = 60;    // angular gap around the axis that splits two leaves at one node
  double node_reach_edge_m = 0.005;        // reach points closer than this are one blade base (0: cluster along the axis)
  int node_reach_min_points = 30;          // a blade base within the reach needs this many points
  double node_occluded_min_noise_m = 0.0003;  // reach_edge_m and unreached_min_points apply only at this leaf noise (reconstructions)
  bool node_shell_base_height = true;      // on reconstructed clouds a shell node's height is its base patch's line at the stem surface
  int node_unreached_min_points = 200;     // an unreached leaf patch this large that leaves the stem within the reach gives a node (0: off)
  // leaves: region growing (Algorithm 1) over a k-nearest-neighbour graph
  int leaf_k_neighbours = 12;
  double leaf_max_edge_m = 0.015;          // neighbours further than this are not adjacent
  double leaf_normal_angle_deg = 30;       // epsilon_th1: a neighbour joins when normals agree this well
  double leaf_curvature_max = 0.1;         // epsilon_th2: a member grows on only when flatter than this
  int leaf_min_points = 15;                // smaller regions are not leaves
  double leaf_continuity_angle_deg = 15;   // a step turning the normal more than this over continuity_length_m is a turn (0: off)
  double leaf_continuity_length_m = 0.04;
  double leaf_pass_through_m = 0.08;       // a region may pass through this much of another's points (0: never)
  // normals, when labels.ply has none, and curvature
  int normal_k = 15;
  // moving-least-squares smoothing of noisy leaf points before normals and curvature
  double leaf_smoothing_radius_m = 0.01;
  double leaf_smoothing_min_noise_m = 0.0003;

  void Declare(OptionSet& s) {
    s.Add("stem.min_points", &stem_min_points, "stem-labelled points needed to fit the stem", AtLeast(10));
    s.Add("stem.segment_length_m", &stem_segment_length_m, "length of one cylinder piece along the axis", InRange(0.01, 1.0));
    s.Add("stem.segment_overlap", &stem_segment_overlap, "fraction by which neighbouring pieces overlap", InRange(0.0, 0.9));
    s.Add("stem.radius_min_m", &stem_radius_min_m, "smallest stem radius RANSAC accepts", GreaterThan(0.0));
    s.Add("stem.radius_max_m", &stem_radius_max_m, "largest stem radius RANSAC accepts", GreaterThan(0.0));
    s.AddOrdered("stem.radius_min_m", &stem_radius_min_m, "stem.radius_max_m", &stem_radius_max_m, true);
    s.Add("stem.ransac_iterations", &stem_ransac_iterations, "RANSAC iterations per cylinder piece", AtLeast(50));
    s.Add("stem.distance_threshold_m", &stem_distance_threshold_m, "RANSAC inlier distance to the cylinder surface", GreaterThan(0.0));
    s.Add("stem.normal_weight", &stem_normal_weight, "weight of the normal angle in the RANSAC distance", InRange(0.0, 1.0));
    s.Add("stem.axis_prior_deg", &stem_axis_prior_deg, "the stem axis lies within this angle of +z", InRange(1.0, 89.0));
    s.Add("stem.robust_loss_m", &stem_robust_loss_m, "Huber scale of the Ceres point-to-surface residual", GreaterThan(0.0));
    s.Add("stem.diameter_window_m", &stem_diameter_window_m, "half-height of the slab fitted at mid-internode", GreaterThan(0.0));
    s.Add("nodes.radius_expansion", &node_radius_expansion,
          "fraction by which a stem cylinder's radius grows to catch leaf junctions", InRange(0.0, 2.0));
    s.Add("nodes.min_shell_m", &node_min_shell_m,
          "the expanded cylinder reaches at least this far beyond the stem surface", AtLeast(0.0));
    s.Add("nodes.gap_m", &node_gap_m, "junction points further apart along the axis belong to two nodes", GreaterThan(0.0));
    s.Add("nodes.min_points", &node_min_points, "junction points a node needs", AtLeast(1));
    s.Add("nodes.reach_m", &node_reach_m,
          "a blade whose base is this close to the stem surface but misses the shell still gives a node, extrapolated (0: off)",
          InRange(0.0, 0.1));
    s.Add("nodes.leaf_separation_deg", &node_leaf_separation_deg,
          "angular gap around the axis that splits two leaves at one node", InRange(10.0, 180.0));
    s.Add("nodes.reach_edge_m", &node_reach_edge_m,
          "leaf points within nodes.reach_m closer than this belong to one blade base (0: cluster along the axis instead)",
          InRange(0.0, 0.05));
    s.Add("nodes.reach_min_points", &node_reach_min_points, "points a blade base within nodes.reach_m needs to give a node",
          AtLeast(1));
    s.Add("nodes.occluded_min_noise_m", &node_occluded_min_noise_m,
          "nodes.reach_edge_m and nodes.unreached_min_points apply only when the leaf noise reaches this (reconstructed clouds)",
          InRange(0.0, 0.01));
    s.Add("nodes.shell_base_height", &node_shell_base_height,
          "with nodes.reach_edge_m (reconstructed clouds), a shell node's height is where its base patch's line meets the "
          "stem surface, when that lies below the junction's low percentile (the hidden collar corner) and above the node below");
    s.Add("nodes.unreached_min_points", &node_unreached_min_points,
          "a patch of leaf points no region reached, this large and leaving the stem within nodes.reach_m, gives an extrapolated node (0: off)",
          AtLeast(0));
    s.Add("leaves.k_neighbours", &leaf_k_neighbours, "neighbours of a point in the region-growing graph", AtLeast(3));
    s.Add("leaves.max_edge_m", &leaf_max_edge_m, "neighbours further apart than this are not adjacent", GreaterThan(0.0));
    s.Add("leaves.normal_angle_deg", &leaf_normal_angle_deg, "a neighbour joins a leaf when the normals differ by less", InRange(1.0, 90.0));
    s.Add("leaves.curvature_max", &leaf_curvature_max, "a leaf member grows further only when its curvature is below this", InRange(0.0, 1.0 / 3.0));
    s.Add("leaves.min_points", &leaf_min_points, "smaller regions are not leaves", AtLeast(3));
    s.Add("leaves.continuity_angle_deg", &leaf_continuity_angle_deg,
          "a step whose normal differs by more than this from the normal leaves.continuity_length_m back along its path "
          "counts as a turn; a point goes to the region reaching it with the fewest turns, so a crossing blade is not "
          "followed (0: off)",
          InRange(0.0, 90.0));
    s.Add("leaves.continuity_length_m", &leaf_continuity_length_m,
          "how far back along a region's path leaves.continuity_angle_deg compares the normal", InRange(0.001, 0.2));
    s.Add("leaves.pass_through_m", &leaf_pass_through_m,
          "a region may pass through this much of another region's points, without taking them, to reach points beyond (0: never)",
          InRange(0.0, 0.2));
    s.Add("normals.k", &normal_k, "neighbours for PCA normals and curvature", AtLeast(3));
    s.Add("leaves.smoothing_radius_m", &leaf_smoothing_radius_m,
          "moving-least-squares radius that smooths leaf points before curvature and area (0: off)", InRange(0.0, 0.05));
    s.Add("leaves.smoothing_min_noise_m", &leaf_smoothing_min_noise_m,
          "smooth only when the leaf points' median plane residual reaches this (ground truth: 0.01 mm; fused scans: ~1 mm)",
          InRange(0.0, 0.01));
  }
  void Check() const { CheckDeclared(*this); }
};

struct PhenotypeRequest {
  std::filesystem::path work;
  PhenotypeOptions options;
  std::vector<std::string> command_line;
  bool force = false;
};

void RunPhenotype(const PhenotypeRequest& request);

}  // namespace phenopod
