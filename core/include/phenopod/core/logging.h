#pragma once
// Logging through spdlog: a console sink on stderr and, once a stage starts, a log file in its
// output folder. Progress reporting for long loops.

#include <chrono>
#include <cstddef>
#include <filesystem>
#include <string>

#include <spdlog/spdlog.h>

namespace phenopod {

// Parses "trace|debug|info|warn|error|off"; throws UsageError otherwise.
spdlog::level::level_enum ParseLogLevel(const std::string& name);

// Installs the default logger ("<tool>") writing to stderr at `level`.
void SetupLogging(const std::string& tool, spdlog::level::level_enum level);

// Adds a file sink (all levels from debug) to the default logger. Returns the path.
void AddLogFile(const std::filesystem::path& file);

// A progress reporter for loops with a known count. On a TTY it redraws one line with a bar and
// an ETA; otherwise (batch jobs, Slurm logs) it logs a plain line every `interval` seconds or
// 10 % of the work, whichever comes later, so logs stay short. Tick() is cheap and thread-safe.
class Progress {
 public:
  Progress(std::string what, size_t total, double interval_seconds = 10.0);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  void Tick(size_t n = 1);
  void Finish();

  // Exposed for tests: the line that would be shown for `done` items after `elapsed` seconds.
  static std::string Format(const std::string& what, size_t done, size_t total, double elapsed,
                            bool bar);

 private:
  void Report(bool final);
  std::string what_;
  size_t total_;
  double interval_;
  bool tty_;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_report_;
  size_t last_reported_ = 0;
  size_t done_ = 0;
  bool finished_ = false;
};

}  // namespace phenopod
