#pragma once
// What every phenopod executable shares on its command line: --config, --set, --force,
// --log-level, and the mapping from exceptions to exit codes.

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "phenopod/core/config.h"
#include "phenopod/core/logging.h"

namespace phenopod {

struct CommonOptions {
  std::string config_file;         // --config: YAML file; empty = built-in defaults
  std::vector<std::string> sets;   // --set key=value, repeatable
  bool force = false;              // --force: redo even when up to date
  std::string log_level = "info";  // --log-level
};

// Adds the common options to a (sub)command.
void AddCommonOptions(CLI::App& app, CommonOptions& options);

// The command line as a vector, for provenance.
std::vector<std::string> CommandLine(int argc, char** argv);

// Runs `body` and turns every failure into one line on stderr and the documented exit code:
// 0 ok, 2 usage or config, 3 bad input data, 1 internal. CLI11 parse errors count as usage.
int RunTool(const std::string& tool,
            const std::function<int(CLI::App&)>& configure_and_run);

// The --help footer of a tool: its config keys with their defaults, and the exit codes.
std::string ToolFooter(const std::string& section, const std::string& keys_help);

template <class Options>
std::string ConfigFooter() {
  return ToolFooter(Options::kSection, OptionsHelp<Options>());
}

// A stage's own subcommands (`segment train`, `phenotype evaluate`): declared on the app before
// parsing; the returned runner is called after parsing and logging set-up, and returns the exit
// code of the subcommand that was given, or nullopt to run the stage itself.
using SubcommandRunner = std::function<std::optional<int>()>;
using StageSubcommands = std::function<SubcommandRunner(CLI::App& app, const CommonOptions& common)>;

// The whole main of a stage that reads and writes a work folder (`segment --in WORK`,
// `phenotype --in WORK`): parse, load config, then run(request). Request has the fields
// work, options, command_line and force.
template <class Options, class Request>
int RunWorkStage(const std::string& tool, const std::string& description, int argc, char** argv,
                 void (*run)(const Request&), const StageSubcommands& subcommands = {}) {
  return RunTool(tool, [&](CLI::App& app) {
    app.description(description);
    CommonOptions common;
    std::string work;
    app.add_option("--in", work, "work folder holding the completed upstream stage");
    AddCommonOptions(app, common);
    app.footer(ConfigFooter<Options>());
    const SubcommandRunner run_subcommand = subcommands ? subcommands(app, common) : SubcommandRunner();
    app.parse(argc, argv);
    SetupLogging(tool, ParseLogLevel(common.log_level));
    if (run_subcommand)
      if (const std::optional<int> code = run_subcommand()) return *code;
    Request request;
    request.work = work;
    request.options = LoadOptions<Options>(common.config_file, common.sets);
    request.command_line = CommandLine(argc, argv);
    request.force = common.force;
    run(request);
    return 0;
  });
}

}  // namespace phenopod
