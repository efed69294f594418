#pragma once
// The reconstruct stage: a scan folder in, WORK/reconstruct/ out (FORMATS.md).
// Methods by scan kind: turntable (ICP fusion of RGB-D frames into cloud.ply), tof and rgbd
// (ingest into organized frames/*.pcd), pod (COLMAP SfM with the calibrated rig, our CPU
// PatchMatch MVS and fusion into cloud.ply; pod.h).

#include <filesystem>
#include <string>
#include <vector>

#include "phenopod/core/config.h"
#include "phenopod/core/json_io.h"
#include "phenopod/core/scan.h"
#include "phenopod/reconstruct/ingest.h"
#include "phenopod/reconstruct/pod.h"
#include "phenopod/reconstruct/turntable.h"

namespace phenopod {

struct ReconstructOptions {
  static constexpr const char* kSection = "reconstruct";

  std::string colmap_binary = "colmap";  // the COLMAP executable; checked at run time (>= 3.8)
  TurntableOptions turntable;
  IngestOptions ingest;
  PodOptions pod;

  void Declare(OptionSet& s) {
    s.Add("colmap.binary", &colmap_binary, "COLMAP executable (checked to be >= 3.8 before use)",
          NonEmpty());
    turntable.Declare(s);
    ingest.Declare(s);
    pod.Declare(s);
  }
  void Check() const {
    CheckDeclared(*this);
    turntable.Check();
    ingest.Check();
    pod.Check();
  }
};

struct ReconstructRequest {
  std::filesystem::path scan;  // scan folder or its scan.json
  std::filesystem::path work;  // WORK; output goes to WORK/reconstruct
  ReconstructOptions options;
  std::vector<std::string> command_line;
  bool force = false;
};

// Runs the stage. Throws InputError for a bad scan, UsageError for a bad request.
void RunReconstruct(const ReconstructRequest& request);

// The StereoSGBM two-view baseline (sgbm_baseline.h) as a reconstruct stage in WORK, so
// `reconstruct evaluate` scores it like the real method. For benchmarks.
void RunSgbmBaseline(const ReconstructRequest& request);

// One line describing a validated scan, as `reconstruct validate` prints it.
std::string DescribeScan(const Scan& scan);

}  // namespace phenopod
