// `segment`: thin command line over the segment library.
#include "phenopod/core/cli.h"
#include "phenopod/segment/crop.h"
#include "phenopod/segment/segment.h"

int main(int argc, char** argv) {
  // `segment crop|crop-evaluate|crop-bench ...`: ToF crop/weed recognition (issue #8).
  if (argc > 1 && (std::string(argv[1]) == "crop" || std::string(argv[1]) == "crop-evaluate" || std::string(argv[1]) == "crop-bench"))
    return phenopod::crop::RunCropCommand(argc, argv);
  return phenopod::RunWorkStage<phenopod::SegmentOptions, phenopod::SegmentRequest>(
      "segment", "WORK/reconstruct/cloud.ply -> stem/leaf labels in WORK/segment/ (FORMATS.md).",
      argc, argv, phenopod::RunSegment);
}
