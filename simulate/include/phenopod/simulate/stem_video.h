#pragma once
// `simulate stem-video`: a row robot's pass along one biomass-sorghum plot (issue #10, paper
// 001): a side-facing camera video (MJPG AVI), wheel-encoder speed at 5 Hz and a 2-D LIDAR at
// 20 Hz, in FORMATS.md's `stem_video` scan layout, with ground truth in gt/ (docs/stem-width.md).
//
// World frame: x along the row (the robot drives +x), y to the robot's left, z up. The measured
// row is on the robot's right at y = -row_spacing/2; the camera looks along -y.

#include <cstdint>
#include <filesystem>
#include <string>

namespace phenopod::sim {

struct StemVideoParams {
  double plot_length_m = 1.0;        // the paper's plots are 3 m; 1 m keeps tests quick
  double plants_per_3m = 50;         // ~50 plants per 3 m plot
  double min_plant_gap_m = 0.03;     // closer stems merge in any side view
  double row_spacing_m = 0.76;
  double width_mean_m = 0.022;       // plot mean stem width
  double width_sd_m = 0.0055;        // between plants; with along-stem change ~ the paper's 0.256"
  double width_min_m = 0.010, width_max_m = 0.040;
  double taper_per_m = 0.25;         // relative width change per metre of height
  double ellipse_ratio_min = 0.75;   // minor / major axis of the stem section
  double row_jitter_m = 0.008;       // stems off the row line (sd)
  // Robot and sensors.
  double speed_mps = 0.4;
  double speed_wobble = 0.08;        // relative speed variation
  double camera_from_lidar_lateral_m = 0.08;  // camera sits this much nearer the row
  double weave_m = 0.03;             // lateral wander of the robot in the gap (amplitude)
  double camera_height_m = 0.45;
  int width = 640, height = 480;
  double fps = 90;
  double hfov_deg = 60;
  double exposure_fraction = 0.25;   // of the frame period; sets the motion blur
  double encoder_hz = 5;
  double encoder_noise = 0.02;       // relative, per reading
  double encoder_slip_bias = 0.01;   // wheels turn more than the ground moves
  double encoder_slip_event_p = 0.05;  // chance a reading catches a slip spike (+5..15 %)
  double lidar_hz = 20;
  double lidar_fov_deg = 270, lidar_step_deg = 0.25;
  double lidar_height_m = 0.25;
  double lidar_noise_m = 0.01;
  double lidar_near_leaf_p = 0.06;   // chance a beam hits a leaf close to the robot
  // Clutter per metre of row.
  double front_leaves_per_m = 3;     // leaves crossing between the camera and the row
  double row_leaves_per_m = 5;       // leaves hanging at the row
  double stemlike_leaves_per_m = 1;  // short near-vertical leaves (the paper's Figure 13a)
  double sun_patches_per_m = 2;
  // The detector window that gt/stems.csv's `visible` refers to (phenotype's default).
  int window_x = 0, window_width = 192;
};

struct StemVideoSummary {
  std::filesystem::path folder;
  int frames = 0;
  int stems = 0;
  int visible_stems = 0;
  double plot_mean_width_mm = 0;
  double render_seconds = 0;
};

StemVideoSummary WriteStemVideoScan(const StemVideoParams& params, uint64_t seed,
                                    const std::string& scan_id, const std::string& plot,
                                    const std::string& date, const std::filesystem::path& out,
                                    bool replace);

}  // namespace phenopod::sim
