// `segment`: thin command line over the segment library.
#include "phenopod/core/cli.h"
#include "phenopod/core/logging.h"
#include "phenopod/segment/segment.h"

int main(int argc, char** argv) {
  using namespace phenopod;
  return RunTool("segment", [&](CLI::App& app) {
    app.description("WORK/reconstruct/cloud.ply -> stem/leaf labels in WORK/segment/ (FORMATS.md).");
    CommonOptions common;
    std::string work;
    app.add_option("--in", work, "work folder holding a completed reconstruct/ stage");
    AddCommonOptions(app, common);
    app.footer("Config keys (YAML section 'segment', or --set KEY=VALUE), with defaults:\n" +
               OptionsHelp<SegmentOptions>() +
               "\nExit codes: 0 ok, 1 internal error, 2 usage or config error, 3 bad input data.");
    app.parse(argc, argv);
    SetupLogging("segment", ParseLogLevel(common.log_level));
    SegmentRequest request;
    request.work = work;
    request.options = LoadOptions<SegmentOptions>(common.config_file, common.sets);
    request.command_line = CommandLine(argc, argv);
    request.force = common.force;
    RunSegment(request);
    return 0;
  });
}
