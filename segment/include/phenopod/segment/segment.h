#pragma once
// The segment stage: WORK/reconstruct/cloud.ply in, WORK/segment/labels.ply out (FORMATS.md).
// The classifier lands with issue #5; until then the stage checks its inputs completely (the
// upstream marker, then the cloud) and says that the method is missing, writing nothing.

#include <filesystem>
#include <string>
#include <vector>

#include "phenopod/core/config.h"

namespace phenopod {

struct SegmentOptions {
  static constexpr const char* kSection = "segment";

  int k_normals = 15;  // neighbours for PCA normals and curvature (the paper's k_N)

  void Declare(OptionSet& s) {
    s.Add("features.k_normals", &k_normals, "neighbours for PCA normals and curvature (k_N)",
          AtLeast(3));
  }
  void Check() const { CheckDeclared(*this); }
};

struct SegmentRequest {
  std::filesystem::path work;
  SegmentOptions options;
  std::vector<std::string> command_line;
  bool force = false;
};

void RunSegment(const SegmentRequest& request);

}  // namespace phenopod
