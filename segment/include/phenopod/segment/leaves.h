#pragma once
// Individual leaves from single RGB-D frames (issue #9; paper 002, Xia et al. 2015):
//   1. background removal: mean shift on the depth image mapped to 8 bits (s_p = 12, s_r = 6),
//      then a vegetation test of each segment's mean colour;
//   2. Xu & Prince's gradient vector flow (GVF) of the filtered depth's edge map;
//   3. centres of divergence (Eqs. 3-6) thinned by a distance threshold;
//   4. one GVF active contour per centre -> leaf boundaries;
//   5. per leaf: mask, 3-D points, area from a triangulated surface, PCA normal and angle.
// See docs/leaves.md for the options, artefacts and measured figures.

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "phenopod/core/config.h"

namespace phenopod {

enum class VegetationIndex { kExG, kExGR, kNGRDI };
enum class MeanShiftImpl { kGrey, kOpenCv };
enum class AreaSurface { kQuadric, kMesh };

struct LeavesOptions {
  static constexpr const char* kSection = "segment";  // keys live under segment.leaves

  double depth_min_m = 0.5;        // depth mapped to grey 0 (nearer = invalid)
  double depth_max_m = 2.5;        // depth mapped to grey 255 (farther = invalid)
  int spatial_radius = 12;         // mean shift s_p, pixels (paper: 12)
  int range_radius = 6;            // mean shift s_r, grey levels of the 8-bit depth (paper: 6)
  MeanShiftImpl mean_shift_impl = MeanShiftImpl::kGrey;  // ours (one channel) or OpenCV's (the bench baseline)
  int pyramid_levels = 1;          // cv::pyrMeanShiftFiltering maxLevel with impl opencv (0 = full resolution only)
  double mean_shift_scale = 1.0;   // mean shift grid relative to the image (1 = paper); < 1 is faster but loses leaves
  int segment_merge_levels = 1;    // neighbours whose filtered grey differs by <= this join a segment
  VegetationIndex index = VegetationIndex::kExG;
  double segment_threshold = 0.25; // segment is vegetation when its mean index >= this
  double pixel_threshold = 0.15;   // and a pixel in it when its own index >= this
  int hole_growth_px = 4;          // vegetation grows into green pixels without depth (beyond the paper)
  double hole_threshold = 0.22;    // colour index a depthless pixel needs to join by that growth (moss-tinted ground 0.21 median)
  bool depthless_leaves = true;    // green regions without depth (edge-on leaves) are leaves (beyond the paper)
  bool green_blobs = true;         // the same test finds green blobs with depth that failed the segment test
  double depthless_threshold = 0.25;  // colour index a depthless pixel needs
  int depthless_width_px = 5;      // opening diameter separating them from the rims leaves lose at their silhouette
  int min_segment_px = 40;         // smaller segments are dropped
  double edge_saturation_m = 0.006;  // depth step per pixel that counts as a full edge
  double gvf_mu = 0.2;             // Xu & Prince regularisation
  int gvf_iterations = 60;
  double gvf_scale = 0.5;          // GVF grid relative to the image (speed)
  double cod_min_distance_px = 9;  // centres of divergence closer than this are thinned
  bool reseed_uncovered = true;    // beyond the paper: seed vegetation no contour reached
  int reseed_width_px = 5;         // uncovered vegetation is opened by this disc before reseeding
  int reseed_rounds = 2;
  int snake_points = 32;
  int snake_iterations = 70;
  double snake_alpha = 0.15;       // elasticity
  double snake_init_radius_px = 2.5;
  double snake_gvf_gain = 4.0;     // GVF magnitude 1/gain moves a point one pixel per step
  double snake_balloon = 0.5;      // outward pressure, px per step
  int fill_px = 8;                 // unclaimed vegetation goes to the adjacent leaf, this many pixel rings
  double fill_depth_m = 0.01;      // across depth steps no larger than this
  bool refill_small = true;        // leaves under min_leaf_px after split and merge go back to the fill (beyond the paper)
  double merge_iou = 0.5;          // contours of one leaf converging on each other are merged
  bool split_depth_steps = true;   // a leaf whose depth falls apart into parts across steps is split into them
  double split_step_m = 0.01;      // ... a step between 4-neighbours larger than this
  int split_min_part_px = 15;      // ... when two or more parts have at least this many depth pixels each
  bool split_normals = true;       // a leaf whose normals fall into two orientations that one quadric cannot follow is split
  int split_normal_min_px = 300;   // ... leaves with at least this many pixels are tested
  int split_normal_step_px = 2;    // ... normals from central differences this far apart
  int split_normal_smooth_px = 2;  // ... each averaged with the leaf's normals within this many px (0 = none)
  double split_normal_min_angle_deg = 25;  // ... the two parts' mean normals differ by at least this
  double split_normal_min_part = 0.1;      // ... each part holds at least this fraction of the leaf's normal pixels
  double split_normal_min_ratio = 1.1;     // ... and one quadric over both fits this many times worse than the worse part
  bool merge_surfaces = true;      // adjacent leaves whose points one quadric fits as well as each alone are one leaf
  double merge_max_rms_m = 0.0045; // ... when that joint fit's RMS residual is at most this
  double merge_max_ratio = 1.1;    // ... and at most this times the worse of the two fits alone
  int merge_min_contact_px = 2;    // ... and they share at least this many 4-neighbour pixel pairs
  int min_leaf_px = 60;            // smaller leaves are dropped (the paper ignored small leaves)
  AreaSurface area_surface = AreaSurface::kQuadric;  // leaf surface the area integrates: fitted quadric, or the smoothed depth mesh
  double smooth_sigma_px = 2.0;    // depth smoothing inside a leaf before triangulation (area.surface mesh)
  double area_max_stretch = 1.75;  // a pixel's patch at most this times its fronto-parallel footprint (the Kinect: no return beyond 60 deg)
  int area_min_points = 30;        // leaves with fewer depth points get no area (edge-on: the surface is a guess)
  int area_robust_passes = 3;      // outlier-rejecting refits of the quadric (> 1: the PCA frame is redone each time)
  double camera_pitch_deg = 30;    // camera looks this far down with no roll (angles to vertical)

  void Declare(OptionSet& s);
  void Check() const { CheckDeclared(*this); }
};

// One frame as the method sees it: organized camera-frame points (NaN = no depth) and colour.
struct LeafFrame {
  std::string id;
  int width = 0, height = 0;
  std::vector<float> x, y, z;
  std::vector<uint8_t> red, green, blue;
};

struct LeafMeasure {
  int id = 0;
  double area_cm2 = 0;
  double angle_deg = 0;   // angle of the PCA normal to vertical (0 = horizontal blade)
  double u_px = 0, v_px = 0;  // centroid, COLMAP pixel convention (top-left centre at 0.5)
  int points = 0;         // valid 3-D points
  int pixels = 0;
  bool occluded = false;  // guessed: part of its boundary borders a nearer leaf
  std::vector<cv::Point> contour;
};

struct LeafStepTimes {
  double mean_shift_ms = 0, vegetation_ms = 0, gvf_ms = 0, cod_ms = 0, snakes_ms = 0, measure_ms = 0;
  double total() const { return mean_shift_ms + vegetation_ms + gvf_ms + cod_ms + snakes_ms + measure_ms; }
};

struct LeafResult {
  cv::Mat instances;   // CV_16U, 0 = none
  cv::Mat vegetation;  // CV_8U 0/255, after background removal
  std::vector<cv::Point2f> seeds;
  std::vector<LeafMeasure> leaves;
  LeafStepTimes times;
};

// The method on one frame. Throws InputError(frame.id...) for a frame it cannot use.
LeafResult SegmentLeaves(const LeafFrame& frame, const LeavesOptions& options);

// Command lines (`segment leaves ...`, `segment leaves-evaluate ...`); argv[0] is the subcommand.
int LeavesMain(int argc, char** argv);
int LeavesEvaluateMain(int argc, char** argv);

}  // namespace phenopod
