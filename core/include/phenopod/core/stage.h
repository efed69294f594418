#pragma once
// The stage framework. A stage (or subcommand) declares its inputs, outputs and effective config,
// checks its inputs before any work, skips the work when its marker says nothing changed, and
// writes its marker `<stage>.json` last: the marker is what makes the stage complete.
//
//   StageRun run({.name = "segment", .out_dir = work / "segment", ...});
//   if (!run.Prepare()) return 0;   // hashed inputs, decided; false = up to date, says so
//   ... write outputs with the atomic writers ...
//   run.Complete(figures);
//
// Marker contents (docs/artefacts.md): tool version, commit and binary hash; command line;
// effective config and its hash; the content hash of each input; outputs; times; host; figures.

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "phenopod/core/json_io.h"

namespace phenopod {

constexpr int kStageMarkerVersion = 1;

struct StageSpec {
  std::string name;                           // "reconstruct"; the marker is <name>.json
  std::filesystem::path out_dir;              // where outputs, the log and the marker go
  std::vector<std::filesystem::path> inputs;  // files whose content decides reruns
  std::vector<std::string> outputs;           // relative to out_dir; must exist to skip
  Json config;                                // the effective config of this stage
  std::vector<std::string> command_line;
  bool force = false;
};

// The identity that decides a rerun: tool binary, config hash and input hashes.
struct StageFingerprint {
  std::string binary_sha256;
  std::string config_sha256;
  Json config;  // not part of the identity beyond its hash; kept to say what changed
  Json inputs;  // {"<path relative to out_dir>": "<sha256>"}
};

// The marker format name for a stage: "phenopod.<name>".
std::string StageMarkerFormat(const std::string& name);
std::filesystem::path StageMarkerPath(const std::filesystem::path& out_dir,
                                      const std::string& name);

// Hash of a config as the marker records it (canonical JSON dump).
std::string ConfigSha256(const Json& config);
// Hash of the running executable, so a rebuilt tool reruns its stage.
std::string CurrentBinarySha256();

// Why the stage must run, or nullopt when `marker_file` proves the outputs current.
// Pure decision logic; StageRun::Prepare calls it.
std::optional<std::string> WhyStale(const std::filesystem::path& marker_file,
                                    const std::string& name, const StageFingerprint& now,
                                    const std::filesystem::path& out_dir,
                                    const std::vector<std::string>& outputs);

class StageRun {
 public:
  explicit StageRun(StageSpec spec);

  // Checks and hashes the inputs (InputError for a missing one), decides. Returns false when
  // the stage is up to date (and logs so); true when the work must run, in which case the old
  // marker has been removed and the log file opened.
  bool Prepare();

  // Writes the marker atomically, last. `figures` are the stage's own numbers.
  void Complete(const Json& figures);

  const StageSpec& spec() const { return spec_; }
  const std::filesystem::path& out_dir() const { return spec_.out_dir; }
  std::filesystem::path Output(const std::string& name) const { return spec_.out_dir / name; }

 private:
  StageSpec spec_;
  StageFingerprint fingerprint_;
  std::chrono::system_clock::time_point started_;
  bool prepared_ = false;
};

// Reads the marker of an upstream stage in `work`; InputError (exit 3) naming the file when it is
// missing (stage not run or killed before completing) or malformed.
Json RequireCompleteStage(const std::filesystem::path& work, const std::string& name);

// ISO 8601 UTC, "2026-12-13T14:05:00Z".
std::string IsoTimeUtc(std::chrono::system_clock::time_point t);

}  // namespace phenopod
