#pragma once
// Single RGB-D frames of greenhouse paprika for the individual-leaf method (issue #9, paper 002):
// a Kinect v1-like camera 1 m from a row of potted plants, 1.3 m high, looking 30 degrees down.
// Each frame is a fresh arrangement of plants with 7-18 ovate leaves each in varied poses, heavy
// mutual occlusion, pots, greenhouse posts and pipes, ground of a leaf-like colour, a sunlit
// patch and cast shadows. Ground truth per frame (docs/leaves.md):
//   gt/<id>.labels.png     8-bit labels (core/labels.h)
//   gt/<id>.instances.png  16-bit leaf ids, 0 = none (ids are per frame, 1..n)
//   gt/<id>.leaves.json    phenopod.gt_leaves v1: per leaf true area, normal, angle, occlusion

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "phenopod/simulate/mesh.h"
#include "phenopod/simulate/options.h"
#include "phenopod/simulate/scan_writer.h"

namespace phenopod::sim {

struct RgbdOptions {
  int frames = 3;                   // captures in the scan, each its own arrangement of plants
  int plants_per_frame = 3;         // potted plants side by side in the view
  int leaves_min = 7, leaves_max = 18;  // per plant (the paper's images hold 7-18 target leaves)
  double leaf_length_min_m = 0.085, leaf_length_max_m = 0.15;
  double camera_distance_m = 1.0;   // horizontal distance camera -> plant row
  double camera_height_m = 1.3;
  double pitch_deg = 30;
  double grazing_limit_deg = 60;    // the paper: leaves steeper than 60 deg to the image plane are lost
  double stem_dropout = 0.85;       // fraction of thin stem / petiole depth pixels the Kinect misses
  double shadow_darkening = 0.45;   // colour factor in cast shadow
  double sun_patch_gain = 1.6;      // colour factor in the sunlit patch
  TurntableOptions kinect;          // focal length, noise, disparity and edge model (sensors.h)
};

// One simulated frame before the sensor model's bytes are written.
struct RgbdLeafTruth {
  int id = 0;                       // instance id in the frame
  int plant = 0;
  double area_m2 = 0;               // one-sided mesh area
  Eigen::Vector3d normal_world{0, 0, 1};  // area-weighted mean normal, pointing up
  double angle_deg = 0;             // angle between the normal and vertical (0 = horizontal blade)
  Eigen::Vector3d centroid_world{0, 0, 0};
  int visible_px = 0;               // pixels where this leaf is the visible surface
  int projected_px = 0;             // pixels it would cover alone in the view
  bool occluded = false;            // another surface hides >= 5 % of it
  bool overlapping = false;         // its projection overlaps another leaf's (the paper's "occluded leaves")
  std::string pose;                 // flat, tilted, twisted or edge-on
};

struct RgbdFrameSim {
  cv::Mat colour;     // CV_8UC3 BGR
  cv::Mat depth;      // CV_16U millimetres, 0 = no reading
  cv::Mat labels;     // CV_8U
  cv::Mat instances;  // CV_16U leaf ids
  std::vector<RgbdLeafTruth> leaves;
};

// The camera's pose in the world (z up, ground z = 0, plant row along x at y = 0).
Eigen::Matrix4d RgbdWorldFromCamera(const RgbdOptions& options);

// Renders one frame for `seed` (deterministic).
RgbdFrameSim SimulateRgbdFrame(const RgbdOptions& options, uint64_t seed);

// Writes a `kind: rgbd` scan folder with `options.frames` captures f00, f01, ... and gt/.
SimulatedScanSummary WriteRgbdScan(const RgbdOptions& options, uint64_t seed,
                                   const ScanIdentity& identity, const std::filesystem::path& out,
                                   bool replace);

}  // namespace phenopod::sim
