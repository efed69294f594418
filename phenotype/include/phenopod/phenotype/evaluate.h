#pragma once
// `phenotype evaluate`: WORK/phenotype against SCAN/gt/plant.json, and the development helper
// `phenotype labels-from-gt` that makes a WORK/segment from SCAN/gt/points.ply (docs/phenotype.md).

#include <cstdint>
#include <filesystem>
#include <vector>

#include "phenopod/core/json_io.h"

namespace phenopod {

// Minimum-cost assignment of rows to columns (Hungarian method); -1 where a row stays
// unassigned (more rows than columns). Written here: none of the dependencies exposes one, and
// the matrices are a few dozen nodes.
std::vector<int> HungarianAssign(const std::vector<std::vector<double>>& cost);

// Node matching by height (gate in metres) and every figure of the issue; the JSON names them.
Json EvaluatePhenotype(const std::filesystem::path& work, const std::filesystem::path& gt_folder, double gate_m = 0.03);

struct GtLabelsOptions {
  double noise_m = 0;           // Gaussian position noise (sd, metres)
  double flip_fraction = 0;     // fraction of stem/leaf points whose label is swapped
  double drop_fraction = 0;     // fraction of points removed
  uint64_t seed = 1;
};
// Writes WORK/segment/labels.ply (x y z nx ny nz label label_svm prob_stem) from gt/points.ply,
// and a segment marker, so phenotype can run on ground-truth labels.
void WriteLabelsFromGt(const std::filesystem::path& gt_folder, const std::filesystem::path& work,
                       const GtLabelsOptions& options, const std::vector<std::string>& command_line, bool force);

}  // namespace phenopod
