#pragma once
// `segment train` (paper 003, section IV): features of labelled clouds exactly as the stage
// computes them, 1000 stem + 1000 leaf points sampled per plant, 30 % held out for testing,
// 3-fold cross-validation over a (gamma, C) grid scored by the area under the precision-recall
// curve (stem positive), a final model with Platt probabilities on the 70 %, and a report with
// PR curves for local-only and local+global features (both with the chosen (gamma, C), as in the
// paper's Fig. 11).

#include <filesystem>
#include <string>
#include <vector>

#include "phenopod/core/json_io.h"
#include "phenopod/segment/segment.h"

namespace phenopod {

struct TrainSource {
  std::filesystem::path cloud;  // a PLY: WORK/reconstruct/cloud.ply, or a labelled PLY
  std::filesystem::path gt;     // SCAN/gt to transfer labels from; empty = the PLY's own `label`
};

struct TrainOptions {
  int samples_per_class = 1000;       // per plant, as the paper
  double test_fraction = 0.3;
  int folds = 3;
  std::vector<double> gammas = {0.03, 0.1, 0.3, 1.0};
  std::vector<double> costs = {1, 10, 100, 1000};
  unsigned seed = 1;
  double gt_tolerance_m = 0.006;      // label transfer from gt/points.ply
  void Check() const;
};

struct TrainRequest {
  std::vector<TrainSource> sources;
  SegmentOptions segment;   // the stage's options: the features must be the stage's
  TrainOptions train;
  std::filesystem::path model_out;
  std::filesystem::path report_out;   // JSON
  std::filesystem::path svg_out;      // PR curves; empty = none
};

// Returns the report (also written to report_out).
Json RunTrain(const TrainRequest& request);

// The PR-curve plot as a standalone SVG document.
std::string PrCurveSvg(const std::vector<std::pair<std::string, std::vector<std::pair<double, double>>>>& curves,
                       const std::string& title);

}  // namespace phenopod
