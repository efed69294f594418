#pragma once
// Crop/weed recognition from ToF frames (issue #8), after the paper
// shared/papers/000_1b28a06b792549d0.txt (broccoli and green bean under weeds, SR4000 camera).
//
// Units (the paper's thresholds are in its camera's and software's units; ours are fixed here):
// - depth: camera-frame z in millimetres. G_z is the Sobel gradient magnitude of that image,
//   sqrt(Gx^2 + Gy^2) of OpenCV's 3x3 Sobel, in mm (per pixel step, times Sobel's weight 4).
// - amplitude: the PCD `intensity` scaled so that `crop.amplitude_full_scale` maps to 255 (8
//   bits, as the paper's histograms run 0-255). G_I is the Sobel magnitude of that image.
// - N_C: the number of other points within `crop.neighbour_radius_m` (10 mm) in 3-D.
// - delta: Pauly's lambda_min / (lambda_1 + lambda_2 + lambda_3) of the covariance of the point
//   and those neighbours; undefined (fails every delta rule) below curvature_min_neighbours.
// - API: the fraction of the valid pixels of the same image column whose amplitude is lower.
// With a 176x144 frame at ~0.9 m (4 mm pixels) and ~4 mm range noise, these are the quantities
// the paper thresholds, so its numbers (Tables 2-3, Eqs. 2-8) are our defaults unchanged.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/config.h"
#include "phenopod/core/pcd.h"

namespace phenopod::crop {

enum class Crop { kBroccoli, kGreenBean };
const char* CropName(Crop crop);
// Empty optional-like: returns false for an unknown name.
bool ParseCrop(const std::string& name, Crop* crop);

// One S1/S2 rule set: a pixel passes when every bound holds.
struct Thresholds {
  double max_gz = 1e9;          // G_z <= (mm)
  double max_gi = 1e9;          // G_I <= (8-bit amplitude)
  int min_nc = 0;               // N_C >=
  double max_curvature = 1.0;   // delta <= (1.0: no rule, also no validity requirement)
  double min_api = 0;           // API >=
  void Declare(OptionSet& s, const std::string& prefix, bool with_gi, bool with_curvature);
};

struct GreenBeanOptions {
  Thresholds s1{80, 25, 7, 0.25, 0.3};   // Eq. 2
  Thresholds s2{100, 35, 5, 0.3, 0.3};   // Eq. 3 (Table 2's column says 36; the equation 35)
  // Steps 2-3's region sizes ("threshold" in the paper) are 1, no filter: small leaves (10-60
  // px) were lost to them (leaf detection 76 %); noise is removed by the across-frame steps
  // and the final median rules instead (crop_stage.h, docs/crop-weed.md).
  int min_region_px = 1;                 // step 2: 2-D regions below this are noise
  double max_region_mean_gi = 25;        // step 2: regions with a higher mean G_I are background
  int min_leaf_points = 1;               // step 3: 3-D regions below this are not leaves
  int expand_iterations = 5;             // step 4
  double boundary_max_dz_mm = 7;         // step 5, Eq. 4
  double boundary_max_gz = 130;          // step 5, Eq. 5
  double boundary_max_gi = 70;           // step 5, Eq. 6
  int boundary_iterations = 5;           // step 5
  double track_min_reappear = 0.9;        // ours: share of the frames that should show a leaf
                                          // component again that must (crop_stage.h; 0: off)
  double track_vote = 0.5;                // ours: pixel vote across views, crop_stage.h (0: off)
  double final_max_median_gi = 70;        // ours: final regions with a higher median G_I are removed (0: off)
  double final_max_median_gz = 45;        // ours: ... median G_z, mm (0: off)
  void Declare(OptionSet& s);
};

struct BroccoliOptions {
  Thresholds s1{150, 1e9, 5, 1.0, 0.65};  // Eq. 7 (no G_I and no curvature rule)
  Thresholds s2{220, 65, 5, 1.0, 0.6};    // Eq. 8 (no curvature rule)
  int opening_px = 3;                     // step 2: square structuring element
  int min_region_px = 20;                 // step 2
  int min_region_points = 30;             // step 3
  int expand_iterations = 2;              // step 4 (10 mm, twice)
  double dilation_min_api = 0.3;          // step 5
  int dilation_iterations = 5;            // step 5
  double dam_mm = 15;                     // step 6: water climbs at most this per pixel step
  int min_plant_points = 100;             // step 6
  // The paper lets the flood cover any pixel, S14's too; on our frames water then climbs the
  // leaves (flying pixels at leaf edges make ramps under 15 mm a step) and drowns most plants.
  // false (ours): S14, the 3-D-grown core, is dry land, and the flood removes only what the
  // API-limited dilation spilled onto lower ground.
  bool flood_into_core = false;
  double min_plant_area_cm2 = 60;         // ours: smaller uncut crop components are weeds (0: off)
  // ours: a track (one object linked through frames, crop_stage.h) whose largest view is
  // smaller is weed (0: off, per-frame decisions only).
  double min_track_area_cm2 = 150;
  // ours, see crop_stage.h (0: off): a component linked in fewer than half of the frames that
  // should show it again is a flicker. On broccoli that is a weed next to a plant that a later
  // frame shows merged with the plant's component (it links to the plant's track once).
  double track_min_reappear = 0.5;
  double track_vote = 0;                  // ours: pixel vote across views, crop_stage.h (0: off)
  void Declare(OptionSet& s);
};

struct CropOptions {
  static constexpr const char* kSection = "segment";  // keys under segment.crop

  int frame_width = 176;                  // frames of another size are bad input
  int frame_height = 144;
  double amplitude_full_scale = 65535;    // PCD intensity that maps to 8-bit 255
  double saturation_amplitude = 250;      // 8-bit amplitude at or above = saturated (noise)
  double max_depth_m = 1.5;               // farther = noise (the ground is ~1 m away)
  double neighbour_radius_m = 0.010;      // the paper's 10 mm
  int max_window_px = 7;                  // cap of the pixel window of the neighbour search
  int curvature_min_neighbours = 4;       // delta is defined from this many neighbours
  int min_region_points = 4;              // further noise filter: 3-D regions below this
  double weed_min_height_m = 0.03;        // non-crop points this high above ground are weed
  double min_crop_height_m = 0.04;        // ours: lower points are never crop (0: the paper)
  double min_detection_px = 30;           // crop components below this are not detections
  double broccoli_merge_m = 0.2;          // detections of one plant across frames, broccoli
  double greenbean_merge_m = 0.04;        // ... green bean (canopy clusters of a continuous row)
  // ours, across frames (crop_stage.h ConfirmAcrossFrames): link crop components through this
  // many following frames (0: off) ...
  int track_frames = 3;
  double track_min_overlap = 0.3;         // ... when this share of the projected points hit one
  double track_max_depth_m = 0.03;        // ... at a depth within this of the measured one, m
  bool skip_bad_frames = true;            // a bad frame is skipped and listed; false: exit 3
  double max_skipped_fraction = 0.5;      // more skipped frames than this: exit 3
  bool write_clouds = true;               // <capture>.labels.pcd beside each labels PNG
  GreenBeanOptions greenbean;
  BroccoliOptions broccoli;

  void Declare(OptionSet& s);
  void Check() const { CheckDeclared(*this); }
};

CropOptions LoadCropOptions(const std::string& config_file, const std::vector<std::string>& overrides);

// One frame in the working layout: row-major W x H, float.
struct Frame {
  int width = 0, height = 0;
  std::vector<float> x, y, z;     // camera frame, metres (NaN when invalid)
  std::vector<float> amplitude;   // 8-bit scale
  std::vector<uint8_t> valid;     // after the initial noise filter
  size_t size() const { return static_cast<size_t>(width) * height; }
};

// Reads an ingested frame (reconstruct/frames/<id>.pcd: x y z intensity [confidence] valid);
// InputError naming the file for a wrong size, a missing field or no valid pixel.
Frame ReadFrame(const std::filesystem::path& pcd, const CropOptions& options);
// The same from a PcdCloud already in memory (`file` names it in messages).
Frame FrameFromCloud(const PcdCloud& cloud, const std::filesystem::path& file, const CropOptions& options);

// Features of one frame (Eq. 1, N_C, G_z, G_I, API) and the 3-D neighbourhood graph.
struct Features {
  std::vector<uint16_t> nc;
  std::vector<float> curvature;     // NaN where undefined
  std::vector<float> gz, gi, api;
  // 3-D neighbours within the radius, CSR: neighbours of i are adj[start[i] .. start[i+1]),
  // each list in pixel order; adj may be longer than start[n] (ComputeNeighbours keeps slack).
  std::vector<int32_t> start, adj;
  double focal_px = 0;              // estimated from the cloud
};

// Neighbour search on the organized grid: a per-pixel window wide enough to hold every point
// within the radius (bounded from the point's depth and the focal length), checked in 3-D.
// Written here because PCL's radius search builds and walks a kd-tree for what the pixel grid
// already gives; bench-crop measures both and tests assert equal output.
// with_curvature false: delta is left NaN everywhere, for ComputeCurvature to fill where wanted.
void ComputeNeighbours(const Frame& frame, const CropOptions& options, Features* features, bool with_curvature = true);
// delta (the same value ComputeNeighbours gives) for the pixels where `wanted` is set. The
// per-frame pipeline asks only where an S1/S2 curvature rule is reached (every other rule of
// that set passes): the eigen-decomposition was the largest single cost of the neighbour step.
void ComputeCurvature(const Frame& frame, const CropOptions& options, const std::vector<uint8_t>& wanted, Features* features);
// Baseline: pcl::KdTreeFLANN radius search per valid point (the same N_C, delta and graph).
void ComputeNeighboursPcl(const Frame& frame, const CropOptions& options, Features* features);
// Further noise filter: 3-D regions under min_region_points are invalidated.
void RemoveSparseRegions(const CropOptions& options, const Features& features, Frame* frame);
void ComputeGradients(const Frame& frame, Features* features);
void ComputeApi(const Frame& frame, Features* features);

// The SIMD kernels of the window search and of the across-frame projections: AVX2 where the CPU
// has it (kAuto), or the SSE2/scalar fallbacks (kBaseline) that a CPU without AVX2 runs. Both
// give the same labels (the same float operations); kBaseline lets a test on an AVX2 machine
// check that. Process-wide.
enum class CropSimd { kAuto, kBaseline };
void SetCropSimd(CropSimd simd);
bool CropUsesAvx2();  // the choice in force

// 8-connected components of a W x H mask as horizontal runs, in raster order. Ours instead of
// cv::connectedComponents(WithStats): the crop steps need per-component sums and tests, not a
// label image, and OpenCV's labelling with statistics of a 176x144 frame was ~0.1 ms a call
// (perf: 6-7 % of a green-bean frame for three calls). Components are numbered 1..count-1 by
// their first pixel in raster order (0 is the background, as OpenCV counts); a component's
// pixels in raster order are its runs in order, so per-component sums accumulate in the same
// order as a loop over the pixels.
struct Runs {
  std::vector<int32_t> begin, end;  // pixel indices [begin, end) of each run, in raster order
  std::vector<int32_t> label;       // each run's component, 1..count-1
  int count = 1;                    // components + 1
  size_t size() const { return begin.size(); }
};
void LabelRuns8(const uint8_t* mask, int w, int h, Runs* runs);

// Per-step times of one frame, milliseconds.
struct StepTimes {
  // curvature: heights above ground, the crop candidates and delta where a rule needs it (ours;
  // the PCL baseline computes delta with the neighbours).
  double read = 0, neighbours = 0, noise = 0, gradients = 0, api = 0, curvature = 0, segment = 0, total = 0;
};

// The crop mask (1 = crop) of a frame with its features; `height_mm` is each point's height
// above the ground (world z), used by the broccoli flood fill.
std::vector<uint8_t> SegmentGreenBean(const Frame& frame, const Features& f, const GreenBeanOptions& o);
std::vector<uint8_t> SegmentBroccoli(const Frame& frame, const Features& f, const std::vector<float>& height_mm,
                                     const BroccoliOptions& o);

// Everything for one frame: features, crop mask, then labels (6 crop, 5 weed, 3 soil, 0 invalid).
struct FrameResult {
  std::vector<uint8_t> labels;
  std::vector<float> height_m;   // above ground, NaN where invalid
  double focal_px = 0;
  StepTimes times;
};
FrameResult ProcessFrame(Frame frame, Crop crop, const Eigen::Matrix4d& world_from_camera,
                         const CropOptions& options, bool pcl_baseline = false);

// The `segment crop`, `segment crop-evaluate` and `segment crop-bench` commands; argv[1] is the
// subcommand word. Returns the exit code (RunTool's mapping).
int RunCropCommand(int argc, char** argv);

}  // namespace phenopod::crop
