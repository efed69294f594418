// `segment`: thin command line over the segment library.
#include <cstring>

#include "phenopod/core/cli.h"
#include "phenopod/segment/leaves.h"
#include "phenopod/segment/segment.h"

int main(int argc, char** argv) {
  // Subcommands with their own inputs and options; the default is the point-cloud stage.
  if (argc > 1 && std::strcmp(argv[1], "leaves") == 0) return phenopod::LeavesMain(argc - 1, argv + 1);
  if (argc > 1 && std::strcmp(argv[1], "leaves-evaluate") == 0) return phenopod::LeavesEvaluateMain(argc - 1, argv + 1);
  return phenopod::RunWorkStage<phenopod::SegmentOptions, phenopod::SegmentRequest>(
      "segment", "WORK/reconstruct/cloud.ply -> stem/leaf labels in WORK/segment/ (FORMATS.md).",
      argc, argv, phenopod::RunSegment);
}
