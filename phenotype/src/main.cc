// `phenotype`: thin command line over the phenotype library.
#include "phenopod/core/cli.h"
#include "phenopod/phenotype/phenotype.h"

int main(int argc, char** argv) {
  return phenopod::RunWorkStage<phenopod::PhenotypeOptions, phenopod::PhenotypeRequest>(
      "phenotype",
      "WORK/segment/labels.ply -> phytomers, traits and tables in WORK/phenotype/ (FORMATS.md).",
      argc, argv, phenopod::RunPhenotype);
}
