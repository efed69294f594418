#pragma once
// Greenhouse turntable fusion: each RGB-D frame becomes a cloud through the camera intrinsics,
// placed in the turntable frame from the rig calibration and the frame's turntable angle, then
// refined by point-to-plane ICP (PCL) against the growing model, and fused by a voxel average.

#include <string>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/config.h"
#include "phenopod/core/json_io.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/scan.h"

namespace phenopod {

// What ICP may change about each frame's nominal pose.
enum class TurntableMotion {
  kTurntable,  // rotation about the turntable axis and a shift across it (x, y, yaw): the table's
               // own errors; tilt and height come from the calibration
  kRigid,      // all six degrees of freedom
};

struct TurntableOptions {
  static constexpr const char* kSection = "reconstruct";  // keys live under reconstruct.turntable

  double min_depth_m = 0.3;         // Kinect-like sensors return nothing nearer
  double max_depth_m = 3.0;
  double icp_voxel_m = 0.004;       // frames are thinned to this before ICP
  double icp_max_distance_m = 0.01; // correspondences farther apart are ignored
  int icp_iterations = 60;
  TurntableMotion icp_motion = TurntableMotion::kTurntable;
  double fusion_voxel_m = 0.002;    // the fused cloud's resolution
  // On the fused cloud the statistical filter takes more of the points pushed off a convex stem
  // than of those pushed into it, and the stem comes out 0.7 mm thin; the per-frame filter with a
  // radius count on the fused cloud fixes that but cost leaf count on held-out plants, so it is
  // not the default (docs/reconstruct-turntable.md).
  int outlier_neighbours = 16;      // statistical outlier removal: k
  double outlier_sigma = 2.0;       //   the fused cloud's threshold in standard deviations (0 = off)
  double frame_outlier_sigma = 0.0; //   each frame's, before ICP and fusion (0 = off)
  double radius_outlier_m = 0.0;    // fused cloud: radius outlier removal's radius (0 = off)
  int radius_min_neighbours = 8;    //   and the neighbours a point needs within it

  void Declare(OptionSet& s);
  void Check() const;
};

struct TurntableFrameReport {
  std::string capture;
  size_t points = 0;            // valid depth pixels inside the workspace
  bool registered = false;
  double icp_fitness_m2 = 0;    // PCL's fitness score (mean squared correspondence distance)
  double correction_deg = 0;    // rotation ICP applied on top of the nominal pose
  double correction_m = 0;      // translation ICP applied
  std::string note;             // why a frame was not registered
};

struct TurntableResult {
  PlyCloud cloud;  // world (turntable) frame: x y z nx ny nz red green blue views confidence
  std::vector<TurntableFrameReport> frames;
  std::vector<Eigen::Matrix4d> world_from_camera;  // refined, one per capture
  Json Figures() const;
};

TurntableResult FuseTurntable(const Scan& scan, const TurntableOptions& options);

// A frame's pose before ICP: the rig calibration (the camera in the turntable frame at angle 0)
// turned by the capture's nominal angle. The plant turns by +deg about z, so in the plant's
// frame the camera turns by -deg.
Eigen::Matrix4d NominalWorldFromCamera(const Capture& capture, const RigCamera& camera);

}  // namespace phenopod
