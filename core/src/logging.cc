#include "phenopod/core/logging.h"

#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <mutex>

#include "phenopod/core/error.h"

namespace phenopod {

namespace {
std::mutex& ProgressMutex() {
  static std::mutex m;
  return m;
}
}  // namespace

spdlog::level::level_enum ParseLogLevel(const std::string& name) {
  for (const char* level : {"trace", "debug", "info", "warn", "error", "off"})
    if (name == level) return spdlog::level::from_str(name);
  throw UsageError("--log-level '" + name + "': expected trace, debug, info, warn, error or off");
}

void SetupLogging(const std::string& tool, spdlog::level::level_enum level) {
  auto console = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
  console->set_level(level);
  console->set_pattern("%^%l%$ %v");
  auto logger = std::make_shared<spdlog::logger>(tool, console);
  logger->set_level(spdlog::level::trace);
  logger->flush_on(spdlog::level::warn);
  spdlog::set_default_logger(logger);
}

void AddLogFile(const std::filesystem::path& file) {
  auto sink = std::make_shared<spdlog::sinks::basic_file_sink_mt>(file.string(), /*truncate=*/true);
  sink->set_level(spdlog::level::debug);
  sink->set_pattern("%Y-%m-%dT%H:%M:%S.%e %l %v");
  spdlog::default_logger()->sinks().push_back(sink);
  spdlog::default_logger()->flush_on(spdlog::level::info);
}

Progress::Progress(std::string what, size_t total, double interval_seconds)
    : what_(std::move(what)),
      total_(total),
      interval_(interval_seconds),
      tty_(::isatty(STDERR_FILENO) == 1),
      start_(std::chrono::steady_clock::now()),
      last_report_(start_) {}

Progress::~Progress() {
  if (!finished_ && done_ > 0) Finish();
}

std::string Progress::Format(const std::string& what, size_t done, size_t total, double elapsed,
                             bool bar) {
  const double fraction = total == 0 ? 1.0 : std::min(1.0, static_cast<double>(done) / total);
  char eta[32] = "--";
  if (done > 0 && fraction < 1.0) {
    const double remaining = elapsed * (1.0 - fraction) / fraction;
    std::snprintf(eta, sizeof eta, "%d:%02d", static_cast<int>(remaining) / 60, static_cast<int>(remaining) % 60);
  } else if (fraction >= 1.0) {
    std::snprintf(eta, sizeof eta, "done in %.1fs", elapsed);
  }
  char line[256];
  if (bar) {
    constexpr int kWidth = 30;
    const int filled = static_cast<int>(std::round(fraction * kWidth));
    std::string b(static_cast<size_t>(filled), '#');
    b += std::string(static_cast<size_t>(kWidth - filled), '.');
    std::snprintf(line, sizeof line, "%s [%s] %3.0f%% %zu/%zu ETA %s", what.c_str(), b.c_str(), 100 * fraction, done, total, eta);
  } else {
    std::snprintf(line, sizeof line, "%s: %zu/%zu (%.0f%%), ETA %s", what.c_str(), done, total, 100 * fraction, eta);
  }
  return line;
}

void Progress::Tick(size_t n) {
  std::lock_guard<std::mutex> lock(ProgressMutex());
  done_ += n;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_report_).count();
  if (tty_) {
    if (since >= 0.2) {
      last_report_ = now;
      Report(false);
    }
    return;
  }
  const bool enough_work = total_ == 0 || (done_ - last_reported_) * 10 >= total_;
  if (since >= interval_ && enough_work) {
    last_report_ = now;
    last_reported_ = done_;
    Report(false);
  }
}

void Progress::Finish() {
  std::lock_guard<std::mutex> lock(ProgressMutex());
  if (finished_) return;
  finished_ = true;
  Report(true);
}

void Progress::Report(bool final) {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  if (tty_) {
    std::fprintf(stderr, "\r%s\033[K%s", Format(what_, done_, total_, elapsed, true).c_str(), final ? "\n" : "");
    std::fflush(stderr);
  } else {
    spdlog::info("{}", Format(what_, done_, total_, elapsed, false));
  }
}

}  // namespace phenopod
