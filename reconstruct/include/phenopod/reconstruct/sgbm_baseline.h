#pragma once
// The two-view baseline of issue #4: OpenCV StereoSGBM on one camera pair per height (the
// centre pair cam01/cam02 by default), cleaned like the PatchMatch cloud. For benchmarks only.

#include <string>

#include "phenopod/core/ply.h"
#include "phenopod/core/scan.h"
#include "phenopod/reconstruct/fusion.h"

namespace phenopod {

struct SgbmOptions {
  std::string left = "cam01", right = "cam02";
  double min_depth_m = 0.08;  // sets the disparity range: f * baseline / min_depth
  int block_size = 5;
  FusionOptions fusion;       // only the cleanup keys are used
};

PlyCloud SgbmBaseline(const Scan& scan, const SgbmOptions& options, FusionReport* report);

}  // namespace phenopod
