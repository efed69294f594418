#include "phenopod/core/cli.h"

#include <cstdio>
#include <string>

#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"

namespace phenopod {

void AddCommonOptions(CLI::App& app, CommonOptions& options) {
  app.add_option("--config", options.config_file, "YAML config file (configs/field.yaml, ...); built-in defaults when absent")
      ->check(CLI::ExistingFile);
  app.add_option("--set", options.sets, "override one config key, KEY=VALUE (repeatable; keys listed below)")
      ->type_name("KEY=VALUE");
  app.add_flag("--force", options.force, "redo the work even when the stage is up to date");
  app.add_option("--log-level", options.log_level, "trace, debug, info, warn, error or off")
      ->capture_default_str();
}

std::string ToolFooter(const std::string& section, const std::string& keys_help) {
  return "Config keys (YAML section '" + section + "', or --set KEY=VALUE), with defaults:\n" + keys_help +
         "\nExit codes: 0 ok, 1 internal error, 2 usage or config error, 3 bad input data.";
}

std::vector<std::string> CommandLine(int argc, char** argv) {
  return std::vector<std::string>(argv, argv + argc);
}

namespace {

// The message as one line, whatever it quotes: a value read from a file may hold line breaks or
// other control characters, which are written as escapes.
std::string OneLine(const std::string& text) {
  std::string out;
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (c == '\n') {
      out += "\\n";
    } else if (c == '\r') {
      out += "\\r";
    } else if ((c < 0x20 && c != '\t') || c == 0x7f) {
      char escaped[8];
      std::snprintf(escaped, sizeof escaped, "\\x%02x", c);
      out += escaped;
    } else {
      out += ch;
    }
  }
  return out;
}

}  // namespace

int RunTool(const std::string& tool,
            const std::function<int(CLI::App&)>& configure_and_run) {
  SetupLogging(tool, spdlog::level::info);
  CLI::App app;
  app.name(tool);
  // Options of the tool (--config, --set, ...) may also follow a subcommand.
  app.fallthrough();
  try {
    return configure_and_run(app);
  } catch (const CLI::ParseError& e) {
    // --help and --version are "errors" with exit code 0 in CLI11.
    const int code = app.exit(e);
    return code == 0 ? 0 : static_cast<int>(ExitCode::kUsage);
  } catch (const Error& e) {
    std::fprintf(stderr, "%s: error: %s\n", tool.c_str(), OneLine(e.what()).c_str());
    return static_cast<int>(e.code());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: internal error: %s\n", tool.c_str(), OneLine(e.what()).c_str());
    return static_cast<int>(ExitCode::kInternal);
  }
}

}  // namespace phenopod
