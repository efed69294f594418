// `phenotype`: thin command line over the phenotype library.
#include "phenopod/core/cli.h"
#include "phenopod/phenotype/phenotype.h"
#include "phenopod/phenotype/stem_width.h"

#include <cstring>

int main(int argc, char** argv) {
  // Stem width from video is its own command (issue #10), dispatched before the stage's parser.
  if (argc > 1 && std::strcmp(argv[1], "stem-width") == 0) return phenopod::StemWidthMain(argc - 1, argv + 1);
  if (argc > 1 && std::strcmp(argv[1], "stem-width-evaluate") == 0)
    return phenopod::StemWidthEvaluateMain(argc - 1, argv + 1);
  return phenopod::RunWorkStage<phenopod::PhenotypeOptions, phenopod::PhenotypeRequest>(
      "phenotype",
      "WORK/segment/labels.ply -> phytomers, traits and tables in WORK/phenotype/ (FORMATS.md).",
      argc, argv, phenopod::RunPhenotype);
}
