#pragma once
// `reconstruct evaluate`: ETH3D-style accuracy and completeness of WORK/reconstruct/cloud.ply
// against SCAN/gt/points.ply, and the camera pose error against SCAN/gt/cameras.json.
//
// Distances are to the ground-truth *surface*: the distance to the nearest ground-truth sample
// along its normal (point-to-plane), because the samples are a few millimetres apart and the
// plain distance to the nearest sample would overstate every error by up to half that spacing.
// Where the nearest sample is farther away sideways than the sampling spacing, the plain
// distance is used, so a point beside a leaf edge is not credited with the leaf's plane.

#include <filesystem>
#include <vector>

#include "phenopod/core/json_io.h"
#include "phenopod/core/ply.h"

namespace phenopod {

struct AccuracyCompleteness {
  double tolerance_m = 0;
  double accuracy = 0;          // share of cloud points within tolerance of the gt surface
  double completeness = 0;      // share of gt points within tolerance of the cloud
  double plant_accuracy = 0;    // the same, for cloud points nearest to stem/leaf gt points
  double plant_completeness = 0;  // and for stem/leaf gt points only
};

// `gt_spacing_m` is the ground truth's sampling spacing (see the header comment).
std::vector<AccuracyCompleteness> EvaluateCloud(const PlyCloud& cloud, const PlyCloud& gt,
                                                const std::vector<double>& tolerances_m,
                                                double gt_spacing_m);

// Evaluates WORK/reconstruct against SCAN/gt; the JSON names every figure.
Json EvaluateReconstruction(const std::filesystem::path& work, const std::filesystem::path& gt_folder);

}  // namespace phenopod
