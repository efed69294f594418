#pragma once
// The sensor-pod method of reconstruct: calibrated-rig SfM through COLMAP, or for uncalibrated
// rigs COLMAP's mapper made metric from the scan's cues (sfm.h, metric_alignment.h), our CPU
// PatchMatch MVS on undistorted images at a reduced scale (patch_match.h), and fusion with
// cleanup (fusion.h). docs/reconstruct-pod.md describes the options and the measured figures.

#include <string>

#include "phenopod/core/config.h"
#include "phenopod/core/json_io.h"
#include "phenopod/core/scan.h"
#include "phenopod/core/stage.h"
#include "phenopod/reconstruct/fusion.h"
#include "phenopod/reconstruct/patch_match.h"
#include "phenopod/reconstruct/sfm.h"

namespace phenopod {

struct PodOptions {
  static constexpr const char* kSection = "reconstruct";  // keys under reconstruct.pod

  SfmOptions sfm;
  // Depth maps are computed on images undistorted and scaled so their longer side is at most
  // this many pixels, and at most `max_image_scale` of the camera's own size (chosen by measuring
  // accuracy against time: docs/reconstruct-pod.md). On the field pod's 1280x960 images 560 px
  // (scale 0.44) raised plant accuracy at 2 mm against a dense ground truth from 0.55 to 0.78
  // (seed 11) for 1.6x the run's CPU time, within the one-height time target; 640 px was more
  // accurate still but would leave no margin on that target.
  int max_image_size = 560;
  // The scale cap: at least 2x down, because the averaging of a downscale is what brings the
  // sensor noise under the leaves' weak texture. On the 640x480 sample, 560 px (scale 0.875) lost
  // whole-scene accuracy at 5 mm (0.771 against 0.807 at 320 px, scale 0.5), and 640 px (no
  // downscale) was less accurate than 320 px before (0.526 against 0.561 plant accuracy at 2 mm).
  double max_image_scale = 0.5;
  // Cameras that get a depth map, comma-separated rig names; "all" = every registered image.
  // Default: the four centre cameras and the two verged end cameras (docs/reconstruct-pod.md).
  std::string depth_cameras = "cam01,cam02,cam05,cam06,cam08,cam09";
  int sources = 4;  // source views per depth map (sharing sparse points), ranked by triangulation angle
  double source_angle_deg = 5.0;   // the preferred triangulation angle at the reference's median sparse depth (rounded to 5 cm)
  PatchMatchOptions mvs;
  FusionOptions fusion;

  void Declare(OptionSet& s);
  void Check() const;
};

// Checks everything that can be checked before work starts (rig calibration, capture poses,
// every image decodes and has the rig's size): InputError naming the file otherwise.
void CheckPodScan(const Scan& scan);

// Runs the method into `run`'s folder and completes it. InputError (exit 3, no marker, no cloud)
// when nothing registers or no consistent depth survives.
void RunPod(const Scan& scan, StageRun& run, const PodOptions& options, const std::string& colmap_binary);

}  // namespace phenopod
