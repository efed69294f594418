#pragma once
// The phenotype stage: WORK/segment/labels.ply in, WORK/phenotype/ traits and tables out
// (FORMATS.md). The method lands with issue #6; until then the stage checks its inputs
// completely and says that the method is missing, writing nothing.

#include <filesystem>
#include <string>
#include <vector>

#include "phenopod/core/config.h"

namespace phenopod {

struct PhenotypeOptions {
  static constexpr const char* kSection = "phenotype";

  double node_radius_expansion = 0.25;  // the paper's 25 % radius growth that finds leaf junctions

  void Declare(OptionSet& s) {
    s.Add("nodes.radius_expansion", &node_radius_expansion,
          "fraction by which a stem cylinder's radius grows to catch leaf junctions",
          InRange(0.0, 2.0));
  }
  void Check() const { CheckDeclared(*this); }
};

struct PhenotypeRequest {
  std::filesystem::path work;
  PhenotypeOptions options;
  std::vector<std::string> command_line;
  bool force = false;
};

void RunPhenotype(const PhenotypeRequest& request);

}  // namespace phenopod
