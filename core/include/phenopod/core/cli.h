#pragma once
// What every phenopod executable shares on its command line: --config, --set, --force,
// --log-level, and the mapping from exceptions to exit codes.

#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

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

}  // namespace phenopod
