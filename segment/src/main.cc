// `segment`: thin command line over the segment library.
#include "phenopod/core/cli.h"
#include "phenopod/segment/segment.h"

int main(int argc, char** argv) {
  return phenopod::RunWorkStage<phenopod::SegmentOptions, phenopod::SegmentRequest>(
      "segment", "WORK/reconstruct/cloud.ply -> stem/leaf labels in WORK/segment/ (FORMATS.md).",
      argc, argv, phenopod::RunSegment);
}
