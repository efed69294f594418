#pragma once
// Fusion of PatchMatch depth maps into one world-frame cloud: every depth pixel is checked
// against the other maps (reprojection, relative depth and normal agreement, as COLMAP's
// stereo_fusion does); pixels seen consistently by enough views become points, averaged over
// the agreeing views, then de-duplicated on a fine voxel grid, cropped to the workspace, cleaned
// by statistical outlier removal (PCL), with normals oriented towards the cameras that saw them.

#include <optional>
#include <vector>

#include "phenopod/core/config.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/scan.h"
#include "phenopod/reconstruct/patch_match.h"

namespace phenopod {

struct FusionOptions {
  static constexpr const char* kSection = "reconstruct";  // keys under reconstruct.pod.fusion

  int min_views = 3;             // a point needs this many agreeing depth maps (its own included)
  double max_reproj_px = 1.5;    // forward-backward reprojection error between maps, px
  double max_depth_diff = 0.005; // relative depth disagreement
  double max_normal_deg = 15.0;  // normal disagreement
  double voxel_m = 0.0005;       // points closer than this are merged (0 = keep all)
  int outlier_neighbours = 16;   // statistical outlier removal: k
  double outlier_sigma = 2.0;    //   and the threshold in standard deviations (0 = off)

  void Declare(OptionSet& s);
  void Check() const;
};

struct FusionReport {
  size_t candidates = 0;       // depth pixels considered
  size_t consistent = 0;       // pixels that passed the view checks
  size_t after_voxel = 0;
  size_t after_workspace = 0;
  size_t points = 0;           // after outlier removal
};

// One fused point before cleanup.
struct FusedPointCloudRow {
  Eigen::Vector3f position, normal;  // world frame
  float intensity = 0;
  int views = 1;
  float confidence = 1;
};

// The cleanup shared by every dense method: voxel merge, workspace crop, statistical outlier
// removal, and the cloud.ply columns.
PlyCloud CleanFusedPoints(std::vector<FusedPointCloudRow> points, const std::optional<Workspace>& workspace,
                          const FusionOptions& options, FusionReport* report);

// `maps[k]` belongs to views[k]; an empty map (width 0) is skipped. Returns x y z nx ny nz
// red green blue intensity views confidence, world frame.
PlyCloud FuseDepthMaps(const std::vector<MvsView>& views, const std::vector<DepthNormalMap>& maps,
                       const std::optional<Workspace>& workspace, const FusionOptions& options,
                       FusionReport* report);

}  // namespace phenopod
