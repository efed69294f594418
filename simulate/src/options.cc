#include "phenopod/simulate/options.h"

#include "phenopod/core/error.h"
#include "presets.h"

namespace phenopod::sim {

void AddRange(OptionSet& s, const std::string& key, Range* range, const std::string& help,
              Rule<double> rule) {
  s.Add(key + ".min", &range->min, help + ", lower end", rule);
  s.Add(key + ".max", &range->max, help + ", upper end", rule);
  s.AddOrdered(key + ".min", &range->min, key + ".max", &range->max);
}

void PlantOptions::Declare(OptionSet& s, const std::string& p) {
  AddRange(s, p + "base_diameter_m", &base_diameter_m, "stem diameter at the base (sheath included), m", InRange(0.002, 0.1));
  AddRange(s, p + "top_diameter_ratio", &top_diameter_ratio, "stem diameter below the top collar / base diameter", InRange(0.1, 1.0));
  s.Add(p + "node_count.min", &node_count_min, "nodes (collars) on the main stem, lower end", InRange(1, 40));
  s.Add(p + "node_count.max", &node_count_max, "nodes (collars) on the main stem, upper end", InRange(1, 40));
  s.AddOrdered(p + "node_count.min", &node_count_min, p + "node_count.max", &node_count_max);
  AddRange(s, p + "first_internode_m", &first_internode_m, "length of the lowest internode, m", InRange(0.005, 0.5));
  AddRange(s, p + "internode_growth", &internode_growth, "ratio of each internode to the one below", InRange(0.8, 1.6));
  AddRange(s, p + "stem_lean", &stem_lean, "lateral offset of the stem top / stem height", InRange(0.0, 0.5));
  AddRange(s, p + "insertion_angle_deg", &insertion_angle_deg, "blade angle from vertical at the collar, deg", InRange(0.0, 90.0));
  s.Add(p + "phyllotaxis_jitter_deg", &phyllotaxis_jitter_deg, "sd of the azimuth around alternate 180 deg phyllotaxis", InRange(0.0, 90.0));
  AddRange(s, p + "leaf_length_m", &leaf_length_m, "blade length, m", InRange(0.02, 2.0));
  AddRange(s, p + "leaf_max_width_m", &leaf_max_width_m, "blade maximum width, m", InRange(0.005, 0.3));
  AddRange(s, p + "droop_deg", &droop_deg, "extra blade bending reached at the tip, deg", InRange(0.0, 150.0));
  AddRange(s, p + "twist_deg", &twist_deg, "blade twist about the midrib from base to tip, deg", InRange(0.0, 180.0));
  s.Add(p + "blade_fold", &blade_fold, "V-fold across the midrib, rise per unit half-width", InRange(0.0, 1.0));
  s.Add(p + "whorl_probability", &whorl_probability, "chance of a young whorl at the top", InRange(0.0, 1.0));
  s.Add(p + "tiller_probability", &tiller_probability, "chance of a tiller at the base", InRange(0.0, 1.0));
}

void PodOptions::Declare(OptionSet& s) {
  s.Add("pod.image_width", &image_width, "image width, px", InRange(32, 8192));
  s.Add("pod.image_height", &image_height, "image height, px", InRange(32, 8192));
  s.Add("pod.horizontal_fov_deg", &horizontal_fov_deg, "horizontal field of view of the undistorted lens, deg", InRange(20.0, 150.0));
  s.Add("pod.k1", &k1, "OPENCV radial distortion k1", InRange(-1.0, 1.0));
  s.Add("pod.k2", &k2, "OPENCV radial distortion k2", InRange(-1.0, 1.0));
  s.Add("pod.p1", &p1, "OPENCV tangential distortion p1", InRange(-0.1, 0.1));
  s.Add("pod.p2", &p2, "OPENCV tangential distortion p2", InRange(-0.1, 0.1));
  s.Add("pod.baseline_m", &baseline_m, "spacing of neighbouring forward cameras, m", InRange(0.005, 0.5));
  s.Add("pod.verge_deg", &verge_deg, "inward verge of the two end cameras, deg", InRange(0.0, 80.0));
  AddRange(s, "pod.plant_distance_m", &plant_distance_m, "pod to stem axis distance, m", InRange(0.05, 3.0));
  s.Add("pod.first_height_m", &first_height_m, "arm height of the first capture, m", InRange(0.0, 5.0));
  s.Add("pod.height_step_m", &height_step_m, "arm travel between captures, m", InRange(0.01, 1.0));
  s.Add("pod.exposure_jitter", &exposure_jitter, "spread of the per-height exposure gain (fraction)", InRange(0.0, 0.9));
  s.Add("pod.noise_sigma_dn", &noise_sigma_dn, "sensor read noise, 8-bit DN", InRange(0.0, 50.0));
  s.Add("pod.shot_noise_gain", &shot_noise_gain, "shot-noise variance per DN of signal", InRange(0.0, 5.0));
  s.Add("pod.motion_blur_px", &motion_blur_px, "horizontal motion blur length, px (0 = none)", InRange(0.0, 50.0));
  s.Add("pod.wind_deg", &wind_deg, "sd of leaf sway between heights, deg (0 = none)", InRange(0.0, 30.0));
  s.Add("pod.neighbour_plants_per_row", &neighbour_plants_per_row, "plants in each adjacent row (0.75 m away)", InRange(0, 20));
}

void TurntableOptions::Declare(OptionSet& s) {
  s.Add("turntable.image_width", &image_width, "colour and depth width, px", InRange(32, 4096));
  s.Add("turntable.image_height", &image_height, "colour and depth height, px", InRange(32, 4096));
  s.Add("turntable.focal_px", &focal_px, "focal length at 640 px width, px (scaled with the width)", InRange(50.0, 5000.0));
  s.Add("turntable.distance_m", &distance_m, "camera to turntable axis, horizontal, m", InRange(0.2, 5.0));
  s.Add("turntable.pitch_deg", &pitch_deg, "camera looks down by this angle, deg", InRange(0.0, 89.0));
  s.Add("turntable.aim_height_m", &aim_height_m, "height where the optical axis meets the plant axis, m", InRange(-1.0, 3.0));
  s.Add("turntable.step_deg", &step_deg, "turntable rotation between frames, deg", InRange(1.0, 180.0));
  s.Add("turntable.angle_jitter_deg", &angle_jitter_deg, "sd of the true stop angle around the nominal one, deg", InRange(0.0, 10.0));
  s.Add("turntable.depth_sigma_a_m", &depth_sigma_a_m, "depth noise sd = a + b (z - 0.4)^2: a, m", InRange(0.0, 0.1));
  s.Add("turntable.depth_sigma_b", &depth_sigma_b, "depth noise sd = a + b (z - 0.4)^2: b, 1/m", InRange(0.0, 0.1));
  s.Add("turntable.disparity_step_px", &disparity_step_px, "disparity quantisation step, px", InRange(0.0, 2.0));
  s.Add("turntable.baseline_m", &baseline_m, "projector-camera baseline of the disparity model, m", InRange(0.01, 0.5));
  s.Add("turntable.grazing_limit_deg", &grazing_limit_deg, "no depth where the ray meets the surface more obliquely, deg", InRange(30.0, 90.0));
  s.Add("turntable.edge_jump_m", &edge_jump_m, "depth jump that marks a silhouette edge, m", InRange(0.001, 1.0));
  s.Add("turntable.edge_dropout", &edge_dropout, "chance of losing a silhouette-edge pixel", InRange(0.0, 1.0));
  s.Add("turntable.noise_sigma_dn", &noise_sigma_dn, "colour noise, 8-bit DN", InRange(0.0, 50.0));
}

void SimulateOptions::Declare(OptionSet& s) {
  plant.Declare(s, "plant.");
  pod.Declare(s);
  turntable.Declare(s);
  s.Add("render.supersample", &supersample, "render samples per pixel along each axis", InRange(1, 4));
  s.Add("gt.point_spacing_m", &gt_point_spacing_m, "spacing of ground-truth surface samples, m", InRange(0.0005, 0.05));
  s.Add("scene.field_extent_m", &field_extent_m, "half-size of the simulated soil patch, m", InRange(0.5, 20.0));
}

void SimulateOptions::Check() const {
  CheckDeclared(*this);  // ranges and min/max pairs are declared with AddOrdered
}

const std::string& PresetYaml(const std::string& preset) {
  if (preset == "field") return kFieldPresetYaml;
  if (preset == "greenhouse") return kGreenhousePresetYaml;
  throw UsageError("--preset '" + preset + "': expected field or greenhouse");
}

SimulateOptions LoadSimulateOptions(const std::string& preset, const std::string& config_file,
                                    const std::vector<std::string>& overrides) {
  SimulateOptions options;
  OptionSet set(SimulateOptions::kSection);
  options.Declare(set);
  ApplyConfigText(set, PresetYaml(preset), "configs/" + preset + ".yaml (built in)");
  ApplyConfig(set, config_file, overrides);
  options.Check();
  return options;
}

}  // namespace phenopod::sim
