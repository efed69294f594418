#pragma once
// `reconstruct evaluate`: ETH3D-style accuracy and completeness of WORK/reconstruct/cloud.ply
// against SCAN/gt/points.ply, and the camera pose error against SCAN/gt/cameras.json.
//
// Distances are to the ground-truth *surface*: the distance to the nearest ground-truth sample
// along its normal (point-to-plane), because the samples are a few millimetres apart and the
// plain distance to the nearest sample would overstate every error by up to half that spacing.
// Where the nearest sample is farther away sideways than the sampling spacing, the plain
// distance is used, so a point beside a leaf edge is not credited with the leaf's plane.
//
// That rule caps what a perfect cloud can score when the samples are sparse against the
// tolerance. The simulator samples the surface as a Poisson process, for which the distance from
// a surface point to its nearest sample follows P(D > r) = exp(-ln 2 (r / s)^2), s being the
// median neighbour distance of the samples (what `gt_spacing_m` estimates). A point exactly on
// the surface fails tolerance tau when D > max(s, tau), so its expected accuracy is
// 1 - exp(-ln 2 max(1, tau / s)^2): 0.54 at tau 2 mm on the default 4 mm sampling (s ~1.9 mm),
// 0.96 / 1.00 at 1 / 2 mm on a 1 mm sampling. Each figure reports it as `perfect_accuracy`, and
// a warning names the tolerances where it is under 0.9: accuracy there measures mostly the
// sampling, and the scan wants a denser ground truth (`simulate ... --set
// gt.point_spacing_m=0.001`). It is a flat-surface figure: on curved parts (stems) nearby samples
// around the curve help, and real clouds can score a few points above it (the pod sample: 0.56
// at 2 mm against 0.50).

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

// The expected accuracy of a cloud exactly on a Poisson-sampled flat surface (header comment);
// 1 when the spacing is unknown (<= 0).
double PerfectCloudAccuracy(double tolerance_m, double gt_spacing_m);

// `gt_spacing_m` is the ground truth's sampling spacing (see the header comment).
std::vector<AccuracyCompleteness> EvaluateCloud(const PlyCloud& cloud, const PlyCloud& gt,
                                                const std::vector<double>& tolerances_m,
                                                double gt_spacing_m);

// Evaluates WORK/reconstruct against SCAN/gt; the JSON names every figure.
Json EvaluateReconstruction(const std::filesystem::path& work, const std::filesystem::path& gt_folder);

}  // namespace phenopod
