// `phenotype`: thin command line over the phenotype library.
#include "phenopod/core/cli.h"
#include "phenopod/core/logging.h"
#include "phenopod/phenotype/phenotype.h"

int main(int argc, char** argv) {
  using namespace phenopod;
  return RunTool("phenotype", [&](CLI::App& app) {
    app.description("WORK/segment/labels.ply -> phytomers, traits and tables in WORK/phenotype/ (FORMATS.md).");
    CommonOptions common;
    std::string work;
    app.add_option("--in", work, "work folder holding a completed segment/ stage");
    AddCommonOptions(app, common);
    app.footer("Config keys (YAML section 'phenotype', or --set KEY=VALUE), with defaults:\n" +
               OptionsHelp<PhenotypeOptions>() +
               "\nExit codes: 0 ok, 1 internal error, 2 usage or config error, 3 bad input data.");
    app.parse(argc, argv);
    SetupLogging("phenotype", ParseLogLevel(common.log_level));
    PhenotypeRequest request;
    request.work = work;
    request.options = LoadOptions<PhenotypeOptions>(common.config_file, common.sets);
    request.command_line = CommandLine(argc, argv);
    request.force = common.force;
    RunPhenotype(request);
    return 0;
  });
}
