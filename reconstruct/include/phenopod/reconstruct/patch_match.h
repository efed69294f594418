#pragma once
// CPU PatchMatch multi-view stereo, after Schönberger et al. 2016 (COLMAP) and Xu & Tao's ACMH:
// per-pixel plane hypotheses (depth + normal), bilateral-weighted NCC over a sparse window,
// per-pixel view selection, red/black checkerboard propagation (so every core works on one
// colour at a time), random refinement, a photometric pass and then a geometric-consistency pass.
//
// Written here because COLMAP's patch_match_stereo needs CUDA (the Debian build has none) and no
// packaged library offers CPU PatchMatch MVS (OpenMVS is not in Debian 12).
//
// Simplification, noted against the papers: view selection keeps, per pixel and hypothesis, the
// mean of the `top_k` best source costs (ACMH weights views by their costs at the checkerboard
// neighbours; COLMAP infers a per-pixel view distribution). Measured on simulated pod scans the
// top-k rule rejects occluded views well enough and costs nothing extra.

#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "phenopod/core/config.h"
#include "phenopod/reconstruct/colmap_model.h"

namespace phenopod {

struct PatchMatchOptions {
  static constexpr const char* kSection = "reconstruct";  // keys live under reconstruct.pod.mvs

  int window_radius = 5;         // the window spans 2r+1 pixels...
  int window_step = 2;           // ...sampled every `step` pixels (a sparse window, as ACMH)
  double sigma_color = 12.0;     // bilateral weight: grey-level difference scale (0..255 DN)
  double sigma_spatial = 3.0;    // bilateral weight: distance scale, pixels
  int top_k = 2;                 // view selection: cost = mean of the k best source views
  int iterations = 3;            // photometric checkerboard iterations (red + black each)
  int geometric_iterations = 1;  // further iterations with geometric consistency
  double geometric_weight = 0.2; // cost += weight * min(forward-backward error px, max)
  double geometric_max_px = 3.0;
  double max_cost = 0.5;         // pixels whose final cost (1 - NCC scale) exceeds this get depth 0
  double max_geometric_px = 1.0; // after the geometric pass, pixels whose mean forward-backward
                                 // error over their best views exceeds this get depth 0
  int seed = 1;                  // the random initialisation and refinement are deterministic
  int scales = 3;                // coarse-to-fine (ACMM): 2 = a photometric + geometric pass at
                                 // half resolution first, upsampled as the start of the full one;
                                 // 3 (a quarter first): at 560 px on the field scans, 0.78 of the
                                 // CPU of 2 scales at 480 px for more accuracy (docs/reconstruct-pod.md)
  int upsampled_iterations = 2;  // geometric iterations on the upsampled maps at each finer scale

  void Declare(OptionSet& s);
  void Check() const;
};

// One undistorted (PINHOLE) view at depth-map scale.
struct MvsView {
  double fx = 0, fy = 0, cx = 0, cy = 0;  // COLMAP convention: pixel centres at +0.5
  Eigen::Matrix3d camera_from_world_r = Eigen::Matrix3d::Identity();
  Eigen::Vector3d camera_from_world_t = Eigen::Vector3d::Zero();
  cv::Mat grey;                   // CV_32F, 0..255
  double min_depth = 0.05, max_depth = 5.0;  // search range, metres
};

// A depth/normal map pair in COLMAP's layout (normals in the camera frame, towards the camera);
// depth 0 marks pixels without an estimate. `cost` is our own (not written by COLMAP).
struct DepthNormalMap {
  DenseMap depth;    // 1 channel
  DenseMap normal;   // 3 channels
  std::vector<float> cost;
};

// Runs the photometric pass for `reference` against `sources` (indices into views). When
// `previous` is given (maps of every view, from the photometric pass, empty where none), the
// geometric-consistency pass starts from previous[reference] and uses the others.
DepthNormalMap PatchMatch(const std::vector<MvsView>& views, int reference,
                          const std::vector<int>& sources, const PatchMatchOptions& options,
                          const std::vector<DepthNormalMap>* previous = nullptr);

// Every reference's photometric and geometric maps (indexed like views; empty where no
// reference). With options.scales == 1 this is the photometric pass of every reference, then the
// geometric pass against those maps. With scales > 1 (after ACMM's multi-scale geometric
// consistency): the images are halved scales-1 times; the coarsest scale runs both passes; each
// finer scale starts from the coarser geometric maps, upsampled along their planes, and runs
// `upsampled_iterations` geometric iterations against them; the full scale ends with the usual
// geometric pass. Intermediate maps are not thresholded, so weakly textured pixels keep the
// planes propagated into them at the coarse scale. `photometric` is then the full-scale
// upsampled pass with the photometric threshold only.
struct MvsMaps {
  std::vector<DepthNormalMap> photometric, geometric;
  double photometric_seconds = 0, geometric_seconds = 0;
};
MvsMaps MultiViewStereo(const std::vector<MvsView>& views, const std::vector<int>& references,
                        const std::vector<std::vector<int>>& sources, const PatchMatchOptions& options);

// The view at half resolution (area-averaged; intrinsics scaled, COLMAP pixel centres kept).
MvsView HalveView(const MvsView& view);
// A map of `coarse` resampled onto `fine` (the same camera at a finer scale): each fine pixel
// takes the plane of the coarse pixel it lies in, intersected with its own ray.
DepthNormalMap UpsampleMap(const DepthNormalMap& map, const MvsView& coarse, const MvsView& fine);

}  // namespace phenopod
