#pragma once
// The ToF row pass (issue #8): an SR4000-like time-of-flight camera on a pushcart moving along a
// broccoli or green-bean row under heavy weeds, written as a `kind: tof` scan with ground truth.
//
// Scene: world x along the row, y across it (the crop row at y = 0, the cart's path at -y),
// z up, ground at z = 0. The camera is `mount_height_m` above the ground, its optical axis
// tilted `tilt_deg` from vertical towards +y so that it meets the ground on the row; image
// columns run along the row (+x to the right), so plants move from right to left as the cart
// advances, as in the paper.
//
// Sensor: each pixel integrates subpixels x subpixels rays; amplitude = gain * reflectance *
// cos(incidence) * illumination falloff / range^2, and the measured range is the
// amplitude-weighted mean of the subpixel ranges, so pixels across a depth edge become flying
// pixels between the two surfaces. Range noise sigma = depth_sigma_m * (reference / amplitude)^
// sigma_exponent, larger under sun; sun patches saturate some pixels (amplitude at full scale,
// range garbage, confidence 0); sparse outliers fall anywhere along their ray.

#include <cstdint>
#include <filesystem>
#include <string>

#include "phenopod/core/config.h"
#include "phenopod/simulate/mesh.h"
#include "phenopod/simulate/options.h"
#include "phenopod/simulate/scan_writer.h"

namespace phenopod::sim {

enum class TofCrop { kBroccoli, kGreenBean };
const char* TofCropName(TofCrop crop);         // "broccoli", "greenbean"
TofCrop ParseTofCrop(const std::string& name);  // UsageError naming the choices

// Amplitudes in the PCD are in the sensor's 16-bit unit; full scale = saturated.
constexpr double kTofAmplitudeFullScale = 65535.0;

struct TofSimOptions {
  static constexpr const char* kSection = "simulate";  // keys under simulate.tof

  // sensor and mount
  int width = 176;                    // SR4000 176 x 144
  int height = 144;
  double focal_px = 223;              // 43.1 deg horizontal field of view
  double mount_height_m = 0.95;       // camera above the ground
  double tilt_deg = 18;               // optical axis from vertical, towards the row
  double speed_mps = 0.2;             // pushcart speed along the row
  double frame_interval_s = 0.5;      // time between frames (0.1 m at 0.2 m/s: heavy overlap)
  int subpixels = 3;                  // rays per pixel along each axis (flying pixels)
  double amplitude_gain = 56000;      // amplitude of reflectance 1, normal incidence, 1 m
  double illumination_falloff = 3;    // LED field falls off as cos(off-axis angle)^this
  double depth_sigma_m = 0.004;       // range noise at the reference amplitude (datasheet 4 mm)
  double sigma_reference = 0.45;      // reference amplitude as a fraction of full scale
  double sigma_exponent = 1.3;        // noise grows as (reference / amplitude)^this
  double max_sigma_m = 0.04;          // cap for very dark pixels
  double sun_fraction = 0.12;         // image area under direct sun (beside the umbrella)
  double sun_noise_factor = 1.8;      // range noise multiplier under sun
  double sun_saturation = 0.12;       // probability that a sunlit pixel saturates
  double saturated_fraction = 0.002;  // saturated pixels elsewhere
  double outlier_fraction = 0.004;    // sparse outliers anywhere along the ray
  // scene
  double row_length_m = 2.3;          // crop row covered by the pass
  double broccoli_spacing_m = 0.46;   // in-row distance of broccoli plants
  Range broccoli_height_m{0.18, 0.30};
  double greenbean_spacing_m = 0.07;  // green-bean plants, a continuous row
  Range greenbean_height_m{0.25, 0.31};
  double weed_density_m2 = 26;        // weed plants per square metre (heavy infestation)
  double occluding_weed_probability = 0.6;  // per crop plant: a tall weed within its canopy
  double soil_roughness_m = 0.006;    // soil height noise amplitude
  double clod_height_m = 0.025;       // largest clods

  void Declare(OptionSet& s);
  void Check() const { CheckDeclared(*this); }
};

// Defaults, then `simulate.tof` of the config file, then --set simulate.tof.* overrides.
TofSimOptions LoadTofSimOptions(const std::string& config_file,
                                const std::vector<std::string>& overrides);

// One crop plant's truth: position, height, canopy, and for green bean its leaves.
struct TofPlantTruth {
  int id = 0;
  double x = 0, y = 0;           // stem base, world metres
  double height_m = 0;           // highest point
  double canopy_area_m2 = 0;     // top-view (projected) area of its leaves
  std::vector<int> leaves;       // green bean: global leaf ids (the instance ids)
};

// The scene: one mesh with labels (6 crop, 5 weed, 3 soil). triangle_phytomer carries the crop
// instance (broccoli: plant id; green bean: global leaf id) or, for weeds, the species code.
struct TofScene {
  TofCrop crop = TofCrop::kBroccoli;
  Mesh mesh;
  std::vector<TofPlantTruth> plants;
  std::vector<int> leaf_plant;   // green bean: leaf id -> plant id (index = leaf id)
  double x_min = 0, x_max = 0;   // extent of the simulated field along x
};

TofScene BuildTofScene(const TofSimOptions& options, TofCrop crop, uint64_t seed);

// Writes the scan folder: scan.json (kind tof, mount, per-capture t_s and world_from_camera),
// rig.json, frames/<id>.pcd, and gt/ (labels and instance PNGs per frame, crops.json).
SimulatedScanSummary WriteTofScan(const TofSimOptions& options, TofCrop crop, uint64_t seed,
                                  const ScanIdentity& identity, const std::filesystem::path& out,
                                  bool replace);

}  // namespace phenopod::sim
