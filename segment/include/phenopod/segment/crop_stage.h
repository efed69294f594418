#pragma once
// `segment crop --in WORK [--crop broccoli|greenbean]`: every ingested ToF frame of
// WORK/reconstruct/frames/ through the paper's pipeline (crop.h), then plants merged across
// frames by world position. Writes WORK/segment/crop/:
//   <capture>.labels.png   8-bit labels (6 crop, 5 weed, 3 soil, 0 invalid), FORMATS.md
//   <capture>.labels.pcd   the organized cloud with a `label` field (crop.write_clouds)
//   detections.csv         per frame: frame,detection,x_m,y_m,z_m,u_px,v_px,pixels,area_cm2,
//                          height_cm,touches_border (world frame; height above ground)
//   frames.csv             frame,status,crop_px,weed_px,soil_px,invalid_px,detections,ms,message
//                          (status ok or skipped, with the reason)
//   crops.csv              FORMATS.md: scan_id,plot,plant,x_m,y_m,frames,area_cm2,height_cm
//   crop.json              the stage marker, written last
// `segment crop-evaluate` compares those with a simulated scan's gt/; `segment crop-bench`
// times our neighbourhood search against PCL's kd-tree on the same frames.

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/json_io.h"
#include "phenopod/core/scan.h"
#include "phenopod/segment/crop.h"

namespace phenopod::crop {

struct CropRequest {
  std::filesystem::path work;
  std::filesystem::path scan;   // empty: the scan.json that the reconstruct marker names
  std::string crop;             // empty: the scan's crop
  CropOptions options;
  std::vector<std::string> command_line;
  bool force = false;
};

void RunCropStage(const CropRequest& request);

// The camera pose of capture `index` (scan.json's world_from_camera, else mount + cart motion).
Eigen::Matrix4d CapturePose(const Scan& scan, size_t index);
// The scan a completed reconstruct stage in `work` ingested (its marker names it).
std::filesystem::path ScanOfWork(const std::filesystem::path& work);

struct Detection {
  int frame = 0;                 // index into the pass
  Eigen::Vector3d centroid{0, 0, 0};  // world, metres
  double u = 0, v = 0;           // image centroid, px (COLMAP centres)
  int pixels = 0;
  double area_m2 = 0;            // horizontal (top-view) area
  double height_m = 0;           // 95th percentile of height above ground
  bool touches_border = false;   // cut by the left or right image edge
};

struct PlantRow {
  double x_m = 0, y_m = 0, area_m2 = 0, height_m = 0;
  int frames = 0;
};

std::vector<Detection> FindDetections(const Frame& frame, const FrameResult& result, const Eigen::Matrix4d& world_from_camera,
                                      const CropOptions& options);
std::vector<PlantRow> MergeDetections(const std::vector<Detection>& detections, double merge_m);

// Temporal consistency across the frames of a pass (ours, crop_tracks.cc). Each frame's crop
// components of at least min_detection_px are linked to those of the next track_frames frames
// that their points land on (moved by the two capture poses, projected with `intrinsics`, at
// the depth the other frame measured within track_max_depth_m, covering track_min_overlap of
// the points that fall inside it). Broccoli: the components of a track whose largest top-view
// area is under broccoli.min_track_area_cm2 are relabelled weed/soil. Both crops: a component
// that most of the other frames which should show it again (most of its points project inside
// them) do not link to (share under <crop>.track_min_reappear) is a flicker, relabelled too.
// Then, with <crop>.track_vote > 0, every point is crop when at least that share of the views
// that see it (their depth there within track_max_depth_m), its own included, call it crop.
struct PassFrame {
  const Frame* frame = nullptr;   // camera-frame points; valid = labelled
  FrameResult* result = nullptr;  // labels changed in place
  Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
};
struct PinholeIntrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pixel (u, v) spans [u, u+1) (COLMAP centres)
};
struct TrackSummary {
  int tracks = 0, rejected_components = 0, flicker_components = 0;
  long voted_crop = 0, voted_background = 0;  // pixels the vote changed
};
TrackSummary ConfirmAcrossFrames(std::vector<PassFrame>& pass, Crop crop, const PinholeIntrinsics& intrinsics,
                                 const CropOptions& options);
// The horizontal (top-view) area of the surface seen through pixel i, m2: (z/f)^2 cos(alpha) /
// |ray . up| = (z/f)^2 z / |p . up| for a level leaf, the denominator bounded for grazing rays.
// Inline: the broccoli area test calls it for every crop pixel of every frame.
inline double TopViewArea(const Frame& frame, size_t i, const Eigen::Vector3f& up_camera, double focal_px) {
  const Eigen::Vector3f p(frame.x[i], frame.y[i], frame.z[i]);
  const double denom = std::max(std::abs(static_cast<double>(p.dot(up_camera))), 0.2 * p.norm());
  const double s = p.z() / focal_px;
  return s * s * p.z() / denom;
}

struct EvaluateRequest {
  std::filesystem::path work;
  std::filesystem::path gt;      // SCAN/gt
  int min_leaf_px = 10;          // green-bean leaves with fewer visible pixels are not counted
  double covered_fraction = 0.5; // a plant/leaf is detected when this share of its pixels is crop
  double visible_fraction = 0.6; // a plant counts in a frame with this share of its best view
  std::filesystem::path json_out;  // optional: figures as JSON
};

// Prints the paper's measures for our labels and for the Otsu-on-amplitude baseline; returns
// the figures.
Json EvaluateCrop(const EvaluateRequest& request, const CropOptions& options);

}  // namespace phenopod::crop
