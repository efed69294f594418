#pragma once
// `segment evaluate`: WORK/segment/labels.ply against SCAN/gt/points.ply. Ground-truth labels are
// moved onto the cloud by nearest neighbour within a tolerance; points with no ground truth that
// close are counted as unmatched, never dropped silently.
//
// Accuracy is over the matched points whose ground truth is stem or leaf (the classifier's task):
// a point counts as correct when its label equals the ground truth; a stem or leaf point that the
// foreground step called ground, noise or other plant counts as wrong. Per-class precision,
// recall and IoU are for stem and leaf over the same points; the full 8 x 8 confusion matrix
// (rows ground truth, columns prediction, the label enum of FORMATS.md) covers every matched point.

#include <filesystem>
#include <vector>

#include "phenopod/core/json_io.h"
#include "phenopod/segment/features.h"

namespace phenopod {

// For each point, the label of the nearest ground-truth sample within `tolerance`, or -1.
std::vector<int> TransferLabels(const Points3f& points, const Points3f& gt_points,
                                const std::vector<int>& gt_labels, double tolerance);

// Reads gt/points.ply (x y z label); InputError naming the file on any problem.
void ReadGroundTruth(const std::filesystem::path& gt_dir, Points3f& points, std::vector<int>& labels);

// Metrics of one labelling (`predicted`, the enum) against transferred truth (-1 = unmatched).
Json LabelMetrics(const std::vector<int>& truth, const std::vector<uint8_t>& predicted);

Json EvaluateSegmentation(const std::filesystem::path& work, const std::filesystem::path& gt_dir,
                          double tolerance);

}  // namespace phenopod
