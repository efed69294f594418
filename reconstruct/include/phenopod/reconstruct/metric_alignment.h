#pragma once
// Puts an uncalibrated (COLMAP mapper) reconstruction of a pod scan into the metric world frame
// (z up, ground at z = 0) from what the scan does know: the rig's baseline (pod_from_camera, when
// known), the arm motion between captures (world_from_pod or arm_height_m differences), and the
// absolute pod pose (world_from_pod, or arm_height_m with the default mount).
//
// Scale: each cue gives pairs of distances, one in the SfM frame and one in metres: the distance
// between two cameras of one capture against the same two in pod_from_camera ("rig_baseline"),
// and the distance one camera travelled between two captures against the arm's travel
// ("arm_motion"). The scale is their least-squares ratio; the residual is the RMS distance
// error over the RMS distance. No cue: InputError (a non-metric cloud must never look complete).
// Rotation: with pod_from_camera known, the mean of the rotations the rig predicts
// ("rig_orientation"); else gravity from the direction of the arm motion and the heading from
// the cameras' mean optical axis, which on the field pod is the pod's forward (z) axis.
// Translation: the rig's camera centres when known; else the pod origin is taken as the centroid
// of the rig's cameras (true of the field pod's symmetric layout).
//
// Written here: a similarity from distances and directions of a known rig motion is not what
// Eigen's Umeyama (point correspondences) solves, and no library offers it.

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/json_io.h"
#include "phenopod/core/scan.h"

namespace phenopod {

// x_world = scale * rotation * x_sfm + translation.
struct Similarity {
  double scale = 1.0;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Eigen::Vector3d Apply(const Eigen::Vector3d& x) const { return scale * rotation * x + translation; }
  // A camera pose in the SfM frame moved into the world frame (rotation and centre; stays rigid).
  Eigen::Matrix4d ApplyToPose(const Eigen::Matrix4d& world_from_camera) const;
};

// One registered image as the mapper placed it.
struct AlignmentImage {
  std::string capture;                       // capture id
  std::string camera;                        // rig camera name
  Eigen::Matrix4d sfm_world_from_camera = Eigen::Matrix4d::Identity();
};

struct ScaleCue {
  std::string name;         // "rig_baseline" or "arm_motion"
  size_t pairs = 0;         // distance pairs used
  double scale = 0;         // metres per SfM unit from this cue alone
  double rms_relative = 0;  // RMS of (scale * d_sfm - d_m) over the RMS of d_m, combined scale
  double max_relative = 0;  // the largest |scale * d_sfm - d_m| / d_m of one pair
  double rms_m = 0;         // the same in metres
};

struct MetricAlignment {
  Similarity world_from_sfm;
  std::vector<ScaleCue> scale_cues;
  double scale_rms_relative = 0;     // over every pair of every cue, with the combined scale
  std::string gravity_cue;           // "rig_orientation" or "arm_motion"
  double gravity_residual_deg = 0;   // RMS angle between predicted and aligned directions/rotations
  // Arm-motion gravity only: the angle between the aligned cameras' mean image-down axis and the
  // pod's down (y) axis; a check, not a cue (it is 0 for a rig whose cameras are mounted upright
  // on average, like the field pod). Negative when not computed.
  double mean_image_down_deg = -1;
  std::string heading_cue;           // "rig_orientation" or "mean_optical_axis"
  std::string origin_cue;            // "world_from_pod" or "arm_height_m"
  double origin_rms_m = 0;           // camera centres against the rig (or the rig's consistency)
  std::vector<std::string> assumptions;

  Json ToJson() const;
};

// The pod's pose in the world for one capture: world_from_pod, else the default mount at
// arm_height_m (sfm.h PodWorldFromCamera); nullopt when the capture has neither.
std::optional<Eigen::Matrix4d> CaptureWorldFromPod(const Capture& capture);

// InputError naming the scan when no cue fixes the scale, or gravity cannot be fixed.
MetricAlignment AlignToWorld(const Scan& scan, const std::vector<AlignmentImage>& images);

}  // namespace phenopod
