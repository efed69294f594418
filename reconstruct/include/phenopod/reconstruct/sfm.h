#pragma once
// Calibrated-rig structure from motion for sensor-pod scans, driven through the `colmap` binary
// (CPU only: every SIFT step gets use_gpu 0): SIFT with the rig's fixed intrinsics, matching of a
// pair list restricted to the same and the neighbouring arm heights (never exhaustive), a model
// with the known poses and the image ids COLMAP's database assigned, point_triangulator, then
// rig_bundle_adjuster (one pose per height, the rig held rigid; or bundle_adjuster, every image on
// its own) with the intrinsics fixed. Uncalibrated rigs (no params or no pod_from_camera)
// go through COLMAP's incremental mapper on the same pair list instead, and the model is then put
// into the metric world frame from the scan's cues (metric_alignment.h).

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/config.h"
#include "phenopod/core/json_io.h"
#include "phenopod/core/scan.h"
#include "phenopod/reconstruct/colmap_model.h"
#include "phenopod/reconstruct/metric_alignment.h"

namespace phenopod {

// Which cameras of neighbouring heights are matched against each other.
enum class CrossHeightPairs {
  kSameCamera,  // each camera with itself one height up: enough to tie heights together
  kAll,         // every camera with every camera of the neighbouring heights
};

// How the calibrated mode's bundle adjustment poses the images (intrinsics always fixed).
enum class PoseAdjustment {
  kRig,   // one pose per arm height; the rig's relative poses held (COLMAP rig_bundle_adjuster)
  kFree,  // every image on its own (COLMAP bundle_adjuster): slides along weakly seen directions
};

struct SfmOptions {
  static constexpr const char* kSection = "reconstruct";  // keys under reconstruct.pod.sfm

  int max_features = 4096;            // SIFT features per image
  // Calibrated rigs only (the uncalibrated mapper keeps COLMAP's 3200 and -1): SIFT runs on the
  // image downscaled to this longest side (COLMAP rescales the keypoints to full resolution);
  // 640 (measured, docs/reconstruct-pod.md): half the side of the field default 1280x960.
  int sift_max_image_size = 640;
  // Calibrated rigs only: COLMAP's first SIFT octave, -1 upsamples the image 2x first, 0 does not.
  int sift_first_octave = 0;
  int max_num_matches = 32768;        // COLMAP's cap on SIFT matches per image pair
  CrossHeightPairs cross_height = CrossHeightPairs::kSameCamera;
  int min_triangulated = 40;          // an image with fewer triangulated features is unregistered
  bool refine_poses = false;          // dense stage uses the bundle-adjusted poses (else the rig's)
  PoseAdjustment bundle_adjustment = PoseAdjustment::kRig;  // calibrated mode only
  int threads = 2;                    // COLMAP's SIFT, matching and mapper threads
  // Uncalibrated mode: the scale cues' RMS relative residual above which the scale is refused
  // (the cues disagree: a wrong arm_height_m, a rig that changed, or a broken reconstruction).
  double max_scale_residual = 0.02;
  // Uncalibrated intrinsics: the mapper starts from this simpler model, then a bundle
  // adjustment refines the rig's own model from the mapper's result. Measured on the pod sample
  // (docs/reconstruct-pod.md): the rig's OPENCV with no prior registered 6 of 20 images;
  // SIMPLE_RADIAL all 20 but focal 2.5 % off and scale 0.9 % off; RADIAL all 20, focal 0.1 %,
  // scale 0.4 %.
  CameraModel mapper_camera_model = CameraModel::kRadial;

  void Declare(OptionSet& s);
  void Check() const;
};

struct SfmImage {
  std::string name;        // relative to the scan's image root, e.g. "h00/cam03.png"
  std::string capture;     // "h00"
  std::string camera;      // "cam03"
  std::filesystem::path file;
  int image_id = 0;        // COLMAP's database id
  Eigen::Matrix4d nominal_world_from_camera = Eigen::Matrix4d::Identity();
  Eigen::Matrix4d refined_world_from_camera = Eigen::Matrix4d::Identity();
  int features = 0;
  int triangulated = 0;
  bool registered = false;
  std::string reason;      // why not registered
  bool has_nominal = false;  // the rig and the capture give a nominal pose (always when calibrated)
  double moved_mm = 0;     // refined vs nominal camera centre 
  double turned_deg = 0;   // refined vs nominal orientation
};

// A model of COLMAP's mapper other than the one kept (uncalibrated mode).
struct OtherModel {
  int index = 0;  // the mapper's output folder number
  std::vector<std::string> images;
  size_t points = 0;
};

struct SfmResult {
  bool uncalibrated = false;
  std::vector<SfmImage> images;
  SparseModel model;        // after bundle adjustment (uncalibrated: the mapper's, aligned), ids as in the database
  std::string bundle_adjustment;  // "rig" or "free" (calibrated); "mapper", or "mapper_then_rig" when the rig's extrinsics are known
  // Uncalibrated with known extrinsics: the cues measured on the mapper's model, before the rig
  // adjustment (`alignment` is then measured on the adjusted model).
  std::optional<MetricAlignment> mapper_alignment;
  SparseModel rig_model;    // the rig's poses with the points triangulated from them (uncalibrated: = model)
  MetricAlignment alignment;          // uncalibrated: how the mapper's model was made metric
  std::vector<OtherModel> other_models;  // uncalibrated: the mapper's smaller models, not used
  bool intrinsics_refined = false;    // uncalibrated: the mapper refined focal length and distortion
  std::map<std::string, double> seconds;  // per step
  size_t pairs = 0, verified_pairs = 0;
  double ba_initial_px = 0, ba_final_px = 0;
  Json Figures() const;
};

// Image names are relative to `image_root`. `work` receives the database and COLMAP's logs.
// InputError when nothing can be triangulated (no overlap). Needs a calibrated rig and a pose per
// capture (world_from_pod, or arm_height_m with the default pod orientation).
SfmResult CalibratedSfm(const Scan& scan, const std::filesystem::path& image_root,
                        const std::filesystem::path& work, const std::string& colmap_binary,
                        const SfmOptions& options);

// The uncalibrated mode: SIFT with one COLMAP camera per rig camera (shared across captures; the
// rig's params as the start, and kept fixed when every camera has them), the same pair list,
// COLMAP's mapper (the largest model is kept, the others reported), then AlignToWorld. The images
// of the model carry the aligned poses as refined_world_from_camera; the model's intrinsics are
// the mapper's. InputError when fewer than two images register, or no cue fixes the scale.
SfmResult UncalibratedSfm(const Scan& scan, const std::filesystem::path& image_root,
                          const std::filesystem::path& work, const std::string& colmap_binary,
                          const SfmOptions& options);

// The intrinsics converted to another model: focal lengths, principal point and the radial terms
// k1, k2 carry over, what the target lacks is dropped, what the source lacks is zero.
CameraIntrinsics ConvertIntrinsics(const CameraIntrinsics& from, CameraModel to);

// The nominal pose of a pod camera: world_from_pod * pod_from_camera. A capture without
// world_from_pod but with arm_height_m gets the default mount (pod looking along +y, its y axis
// down, at z = arm_height_m; docs/reconstruct-pod.md).
Eigen::Matrix4d PodWorldFromCamera(const Capture& capture, const RigCamera& camera);

// Runs argv[0] with the arguments, stdout and stderr appended to `log`. InternalError naming the
// command and the last lines of the log on failure.
void RunLoggedCommand(const std::vector<std::string>& argv, const std::filesystem::path& log);

}  // namespace phenopod
