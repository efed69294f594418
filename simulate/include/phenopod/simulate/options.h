#pragma once
// Options of the simulator (config section `simulate`). The built-in defaults are the field
// preset; configs/greenhouse.yaml's `simulate` section is the greenhouse preset (both files are
// embedded in the binary, so `simulate --preset greenhouse` works from any folder).

#include <string>

#include "phenopod/core/config.h"

namespace phenopod::sim {

// A parameter drawn uniformly from [min, max] for each plant.
struct Range {
  double min = 0;
  double max = 0;
};

// Declares KEY.min and KEY.max; the rule applies to both ends, and min <= max is checked.
void AddRange(OptionSet& s, const std::string& key, Range* range, const std::string& help,
              Rule<double> rule);

struct PlantOptions {
  Range base_diameter_m{0.012, 0.028};     // visible stem diameter at the base, sheath included
  Range top_diameter_ratio{0.45, 0.7};     // diameter just below the top collar / base diameter
  int node_count_min = 6;
  int node_count_max = 14;
  Range first_internode_m{0.04, 0.09};
  Range internode_growth{1.04, 1.14};      // each internode this much longer than the one below
  Range stem_lean{0.0, 0.06};              // lateral offset of the top as a fraction of height
  Range insertion_angle_deg{15, 70};       // blade angle from vertical at the collar
  double phyllotaxis_jitter_deg = 15;      // around the alternate 180 degrees
  Range leaf_length_m{0.2, 1.0};
  Range leaf_max_width_m{0.03, 0.10};
  Range droop_deg{20, 100};                // extra bending reached at the tip
  Range twist_deg{0, 60};                  // blade twist about the midrib, base to tip
  double blade_fold = 0.12;                // V-fold across the midrib (rise per unit half-width)
  double whorl_probability = 0.8;
  double tiller_probability = 0.3;

  void Declare(OptionSet& s, const std::string& prefix);
};

struct PodOptions {
  int image_width = 1280;
  int image_height = 960;
  double horizontal_fov_deg = 85;          // wide-angle lenses
  double k1 = -0.22, k2 = 0.05, p1 = 0.0004, p2 = -0.0003;  // OPENCV distortion
  double baseline_m = 0.04;                // between neighbouring forward cameras
  double verge_deg = 30;                   // inward verge of the two end cameras
  Range plant_distance_m{0.2, 0.5};        // pod front to the stem axis
  double first_height_m = 0.3;             // arm height of the first capture
  double height_step_m = 0.1;              // the arm captures every 10 cm
  double exposure_jitter = 0.12;           // per-height gain spread (fraction)
  double noise_sigma_dn = 1.5;             // read noise, 8-bit digital numbers
  double shot_noise_gain = 0.02;           // shot-noise variance per DN
  double motion_blur_px = 0;               // horizontal blur length; 0 = none
  double wind_deg = 0;                     // leaf sway between heights; 0 = none
  int neighbour_plants_per_row = 3;        // in each adjacent row, 0.75 m away

  void Declare(OptionSet& s);
};

struct TurntableOptions {
  int image_width = 640;
  int image_height = 480;
  double focal_px = 525;                   // Kinect v1 colour/depth (aligned)
  double distance_m = 1.0;                 // camera to the turntable axis, horizontally
  double pitch_deg = 30;                   // looking down
  double aim_height_m = 0.35;              // where the optical axis meets the plant axis
  double step_deg = 30;                    // a frame every 30 degrees
  double angle_jitter_deg = 0.5;           // sd of the true stop angle around the nominal one
  double depth_sigma_a_m = 0.0012;         // Kinect noise sigma = a + b (z - 0.4)^2
  double depth_sigma_b = 0.0019;
  double disparity_step_px = 0.125;        // disparity quantisation (1/8 pixel)
  double baseline_m = 0.075;               // projector-camera baseline for the disparity model
  double grazing_limit_deg = 75;           // no depth where the surface is steeper to the ray
  double edge_jump_m = 0.03;               // depth jump that marks a silhouette edge
  double edge_dropout = 0.7;               // probability of losing a silhouette-edge pixel
  double noise_sigma_dn = 2.0;             // colour noise

  void Declare(OptionSet& s);
};

struct SimulateOptions {
  static constexpr const char* kSection = "simulate";

  PlantOptions plant;
  PodOptions pod;
  TurntableOptions turntable;
  int supersample = 2;                     // render samples per pixel along each axis
  double gt_point_spacing_m = 0.004;       // ground-truth surface sample spacing
  double field_extent_m = 2.5;             // half-size of the simulated soil patch

  void Declare(OptionSet& s);
  void Check() const;
};

// The embedded YAML text of a preset ("field" or "greenhouse"); UsageError for another name.
const std::string& PresetYaml(const std::string& preset);

// Defaults, then the preset's `simulate` section, then the config file, then --set.
SimulateOptions LoadSimulateOptions(const std::string& preset, const std::string& config_file,
                                    const std::vector<std::string>& overrides);

}  // namespace phenopod::sim
