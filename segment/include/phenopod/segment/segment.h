#pragma once
// The segment stage (paper 003, sections III-C and III-D): WORK/reconstruct/cloud.ply in,
// WORK/segment/labels.ply and segment.json out (FORMATS.md). docs/segment.md describes the
// method, the options, the model file and the measured figures.
//
//   1. foreground: a RANSAC ground plane near z = 0 (label ground; points below it structure),
//      sparse noise (label unlabeled), plants of the neighbouring rows (label other plant);
//      every point stays in the output;
//   2. local features of the plant points: PCA normals and curvature (k_N), FPFH (k_H or radius);
//   3. the global feature: xy distance to the KDE mode (whole plant, or per height slice);
//   4. RBF SVM (libsvm model, [-1, 1] scaling stored in it) -> prob_stem, label_svm;
//   5. dense CRF (mean field on a permutohedral lattice) -> label.

#include <filesystem>
#include <string>
#include <vector>

#include "phenopod/core/config.h"
#include "phenopod/core/ply.h"
#include "phenopod/segment/crf.h"
#include "phenopod/segment/features.h"
#include "phenopod/segment/global_feature.h"
#include "phenopod/segment/svm.h"

namespace phenopod {

struct SegmentOptions {
  static constexpr const char* kSection = "segment";

  // The model file. "auto" picks models/<environment>.model for the scan's environment (read
  // from the scan.json that the reconstruct marker names; greenhouse when unknown). A relative
  // path is searched in the current folder, then in the configs/ folders beside the executable
  // (<bin>/../configs, <bin>/../../configs) and of the source tree it was built from.
  std::string model = "auto";

  int k_normals = 15;          // neighbours for PCA normals and curvature (k_N)
  int k_fpfh = 125;            // neighbours for FPFH (k_H); used when fpfh_radius_m is 0
  double fpfh_radius_m = 0.0;  // > 0: FPFH over this radius instead of k_H neighbours
  // > 0: the local features (normals, curvature, FPFH) are computed on the centroids of a voxel
  // grid of this cell size and each point takes its cell's. Keeps k_H neighbours at the same
  // physical scale on clouds of very different density: a fused pod cloud (0.4-0.5 mm spacing)
  // puts 125 neighbours within 4-8 mm, flat on a 1 cm stem and on a leaf alike, where a 2 m
  // turntable cloud (3-4 mm spacing) reaches 17-22 mm. Offered, not the default: measured
  // better for the SVM but worse after the CRF on held-out pod plants (docs/segment.md).
  double voxel_m = 0.0;
  bool curvature = true;       // add PCA curvature to the feature vector
  bool normal_z = true;        // add |n_z| (stems have horizontal normals) to the feature vector
  GlobalFeatureMode global = GlobalFeatureMode::kWhole;  // the KDE-mode distance feature
  double slice_height_m = 0.10;  // height of a slice when global = slices
  int slice_min_points = 200;    // fewer points: the slice takes the mode of the slice below

  bool ground_enabled = true;
  double ground_search_z_m = 0.06;   // plane candidates: points below this height
  double ground_distance_m = 0.01;   // points within this of the plane (or below) are ground
  double ground_max_tilt_deg = 10;   // the plane's normal within this of z
  int ground_min_inliers = 200;      // fewer inliers: no ground plane
  double ground_max_offset_m = 0.05; // the plane must pass within this of z = 0
  double structure_below_m = 0.02;   // points this far below the plane are structure (pot, bench)

  double noise_radius_m = 0.012;  // sparse noise: fewer than noise_min_neighbours within this
  int noise_min_neighbours = 5;
  double plant_radius_m = 0.9;    // xy distance from the plant's mode beyond which points are
                                  // another plant (sorghum leaves reach 0.75 m and more, so
                                  // this is the plant's reach, not half the row spacing)
  double cluster_tolerance_m = 0.02;  // connected components for other plants
  double core_radius_m = 0.0;         // > 0: a component with no point this close to the mode
                                      // in xy is another plant (off by default: sparse
                                      // reconstructions split leaves off their stem)

  bool crf_enabled = true;
  CrfOptions crf;

  int min_stem_points_warn = 50;  // warn when fewer points come out as stem

  void Declare(OptionSet& s) {
    s.Add("model", &model, "model file (auto = models/<environment>.model from configs/)", NonEmpty());
    s.Add("features.k_normals", &k_normals, "neighbours for PCA normals and curvature (k_N)", AtLeast(3));
    s.Add("features.k_fpfh", &k_fpfh, "neighbours for FPFH (k_H), when features.fpfh_radius_m is 0", AtLeast(5));
    s.Add("features.fpfh_radius_m", &fpfh_radius_m, "FPFH over this radius instead of k_H neighbours (0 = k_H)", AtLeast(0.0));
    s.Add("features.voxel_m", &voxel_m, "local features on voxel-grid centroids of this size (0 = on every point)", AtLeast(0.0));
    s.Add("features.curvature", &curvature, "add PCA curvature to the feature vector");
    s.Add("features.normal_z", &normal_z, "add |n_z| of the PCA normal to the feature vector");
    s.AddChoice("features.global", &global,
                {{"none", GlobalFeatureMode::kNone}, {"whole", GlobalFeatureMode::kWhole}, {"slices", GlobalFeatureMode::kSlices}},
                "KDE-mode distance feature: none, one mode for the plant, or one per height slice");
    s.Add("features.slice_height_m", &slice_height_m, "height slice for features.global = slices", GreaterThan(0.0));
    s.Add("features.slice_min_points", &slice_min_points, "a slice with fewer points reuses the slice below", AtLeast(10));
    s.Add("ground.enabled", &ground_enabled, "fit a RANSAC ground plane near z = 0 and label it");
    s.Add("ground.search_z_m", &ground_search_z_m, "plane candidates lie below this height", GreaterThan(0.0));
    s.Add("ground.distance_m", &ground_distance_m, "points within this of the plane (or below) are ground", GreaterThan(0.0));
    s.Add("ground.max_tilt_deg", &ground_max_tilt_deg, "largest angle between the plane normal and z", InRange(0.0, 45.0));
    s.Add("ground.min_inliers", &ground_min_inliers, "fewer inliers: no ground plane", AtLeast(3));
    s.Add("ground.max_offset_m", &ground_max_offset_m, "the plane must pass within this of z = 0", GreaterThan(0.0));
    s.Add("ground.structure_below_m", &structure_below_m, "points this far below the plane are structure", GreaterThan(0.0));
    s.Add("foreground.noise_radius_m", &noise_radius_m, "sparse-noise radius", GreaterThan(0.0));
    s.Add("foreground.noise_min_neighbours", &noise_min_neighbours, "fewer neighbours within the radius: noise", AtLeast(1));
    s.Add("foreground.plant_radius_m", &plant_radius_m, "beyond this xy distance from the mode: other plant", GreaterThan(0.0));
    s.Add("foreground.cluster_tolerance_m", &cluster_tolerance_m, "connected-component gap for other plants", GreaterThan(0.0));
    s.Add("foreground.core_radius_m", &core_radius_m, "components with no point this close to the mode are other plants (0 = off)", AtLeast(0.0));
    s.Add("crf.enabled", &crf_enabled, "smooth the SVM labels with the dense CRF");
    s.Add("crf.iterations", &crf.iterations, "mean-field iterations", AtLeast(0));
    s.Add("crf.w_smooth", &crf.w_smooth, "weight of the smoothness kernel", AtLeast(0.0));
    s.Add("crf.theta_p_m", &crf.theta_p, "smoothness kernel width (position)", GreaterThan(0.0));
    s.Add("crf.w_surface", &crf.w_surface, "weight of the surface kernel", AtLeast(0.0));
    s.Add("crf.theta_pn_m", &crf.theta_pn, "surface kernel width (position)", GreaterThan(0.0));
    s.Add("crf.theta_n", &crf.theta_n, "surface kernel width (unit normal difference)", GreaterThan(0.0));
    s.Add("warn_min_stem_points", &min_stem_points_warn, "warn when fewer points are labelled stem", AtLeast(0));
  }
  void Check() const { CheckDeclared(*this); }

  // The canonical feature layout string the model must carry, e.g.
  // "fpfh33[k=125]+curvature[k=15]+normal_z[k=15]+mode_distance[whole]".
  std::string Layout() const;
  std::vector<std::string> FeatureNames() const;
};

// A cloud made ready for classification: foreground labels and the plant points' features.
struct PreparedCloud {
  PlyCloud cloud;                 // the input (non-finite rows dropped), normals added if absent
  size_t non_finite_dropped = 0;
  Points3f points;                // all points
  std::vector<uint8_t> label;     // foreground label of each point; kStem placeholder for plant
  std::vector<uint32_t> plant;    // indices of the plant points
  Points3f plant_points, plant_normals;
  FeatureMatrix features;         // one row per plant point, SegmentOptions::Layout()
  GlobalFeatureResult global;
  Json figures;                   // counts and timings
};

// Reads nothing: prepares an in-memory cloud. `source` names it in messages.
PreparedCloud PrepareCloud(PlyCloud cloud, size_t non_finite_dropped, const SegmentOptions& options,
                           const std::filesystem::path& source);

struct Segmentation {
  std::vector<uint8_t> label, label_svm;  // every point
  std::vector<float> prob_stem;           // every point (0 off the plant)
  Json figures;
};

Segmentation Classify(const PreparedCloud& prepared, const SvmModel& model, const SegmentOptions& options);

// Resolves segment.model as documented above; `work` locates the scan's environment for "auto".
std::filesystem::path ResolveModelPath(const std::string& model, const std::filesystem::path& work);

struct SegmentRequest {
  std::filesystem::path work;
  SegmentOptions options;
  std::vector<std::string> command_line;
  bool force = false;
};

void RunSegment(const SegmentRequest& request);

}  // namespace phenopod
