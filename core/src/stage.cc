#include "phenopod/core/stage.h"

#include <unistd.h>

#include <ctime>
#include <set>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/build_info.h"
#include "phenopod/core/error.h"
#include "phenopod/core/hash.h"
#include "phenopod/core/logging.h"

namespace phenopod {
namespace fs = std::filesystem;

std::string StageMarkerFormat(const std::string& name) { return "phenopod." + name; }

fs::path StageMarkerPath(const fs::path& out_dir, const std::string& name) {
  return out_dir / (name + ".json");
}

std::string ConfigSha256(const Json& config) {
  return Sha256Hex(config.dump(-1, ' ', false, Json::error_handler_t::replace));
}

std::string CurrentBinarySha256() {
  static const std::string hash = [] {
    std::error_code ec;
    const fs::path self = fs::read_symlink("/proc/self/exe", ec);
    if (ec) throw InternalError("cannot locate the running executable to hash it");
    return Sha256File(self);
  }();
  return hash;
}

std::string IsoTimeUtc(std::chrono::system_clock::time_point t) {
  const std::time_t seconds = std::chrono::system_clock::to_time_t(t);
  std::tm utc{};
  gmtime_r(&seconds, &utc);
  char buffer[32];
  std::strftime(buffer, sizeof buffer, "%Y-%m-%dT%H:%M:%SZ", &utc);
  return buffer;
}

namespace {

// Dotted keys whose values differ between two configs, for a rerun message a person can act on.
void DiffConfig(const Json& a, const Json& b, const std::string& prefix, std::vector<std::string>* out) {
  if (a.is_object() && b.is_object()) {
    std::set<std::string> keys;
    for (const auto& item : a.items()) keys.insert(item.key());
    for (const auto& item : b.items()) keys.insert(item.key());
    for (const auto& k : keys) {
      const std::string path = prefix.empty() ? k : prefix + "." + k;
      if (!a.contains(k) || !b.contains(k)) out->push_back(path);
      else DiffConfig(a[k], b[k], path, out);
    }
    return;
  }
  const auto text = [](const Json& j) { return j.dump(-1, ' ', false, Json::error_handler_t::replace); };
  if (a != b) out->push_back(prefix + " (" + text(a) + " -> " + text(b) + ")");
}

std::string Hostname() {
  char name[256] = {0};
  if (::gethostname(name, sizeof name - 1) != 0) return "unknown";
  return name;
}

}  // namespace

std::optional<std::string> WhyStale(const fs::path& marker_file, const std::string& name,
                                    const StageFingerprint& now, const fs::path& out_dir,
                                    const std::vector<std::string>& outputs) {
  std::error_code ec;
  if (!fs::exists(marker_file, ec))
    return "no " + marker_file.filename().string() + " (first run, or the last run did not complete)";
  Json marker;
  try {
    marker = ReadJsonArtefact(marker_file, StageMarkerFormat(name), kStageMarkerVersion);
  } catch (const InputError& e) {
    return std::string("the marker is unreadable: ") + e.what();
  }
  // The marker parsed and has the right format, but it may still be damaged inside (a field of
  // the wrong type): that too means "run again", never a crash.
  try {
    const Json fingerprint = marker.value("fingerprint", Json::object());
    if (fingerprint.value("binary_sha256", "") != now.binary_sha256)
      return std::string("the ") + name + " tool was rebuilt since the last run";
    if (fingerprint.value("config_sha256", "") != now.config_sha256) {
      std::vector<std::string> changed;
      DiffConfig(marker.value("config", Json::object()), now.config, "", &changed);
      std::string list;
      for (const auto& c : changed) list += (list.empty() ? "" : ", ") + c;
      return "the config changed" + (list.empty() ? std::string() : ": " + list);
    }
    const Json old_inputs = fingerprint.value("inputs", Json::object());
    for (const auto& item : now.inputs.items()) {
      if (!old_inputs.contains(item.key())) return "new input " + item.key();
      if (old_inputs[item.key()] != item.value()) return "input " + item.key() + " changed";
    }
    for (const auto& item : old_inputs.items())
      if (!now.inputs.contains(item.key())) return "input " + item.key() + " is no longer used";
    for (const auto& output : outputs)
      if (!fs::exists(out_dir / output, ec)) return "output " + output + " is missing";
  } catch (const Json::exception& e) {
    return "the marker is unreadable: " + marker_file.string() + ": " + e.what();
  }
  return std::nullopt;
}

StageRun::StageRun(StageSpec spec) : spec_(std::move(spec)) {}

bool StageRun::Prepare() {
  started_ = std::chrono::system_clock::now();
  fingerprint_.binary_sha256 = CurrentBinarySha256();
  fingerprint_.config = spec_.config;
  fingerprint_.config_sha256 = ConfigSha256(spec_.config);
  fingerprint_.inputs = Json::object();
  std::error_code ec;
  for (const auto& input : spec_.inputs) {
    if (!fs::is_regular_file(input, ec)) throw InputError(input, "input file does not exist");
    const std::string key = fs::absolute(input).lexically_normal().lexically_relative(fs::absolute(spec_.out_dir).lexically_normal()).generic_string();
    fingerprint_.inputs[key] = Sha256File(input);
  }
  const fs::path marker = StageMarkerPath(spec_.out_dir, spec_.name);
  if (!spec_.force) {
    const auto why = WhyStale(marker, spec_.name, fingerprint_, spec_.out_dir, spec_.outputs);
    if (!why) {
      spdlog::info("{}: up to date in {} (inputs, config and tool unchanged); --force redoes it", spec_.name, spec_.out_dir.string());
      return false;
    }
    spdlog::info("{}: running because {}", spec_.name, *why);
  } else {
    spdlog::info("{}: running because --force was given", spec_.name);
  }
  // From here on the stage is incomplete until Complete(): remove the marker first, so that a
  // crash or a kill at any later moment leaves nothing that looks finished.
  fs::create_directories(spec_.out_dir, ec);
  if (ec) throw InternalError(spec_.out_dir.string() + ": cannot create the output folder: " + ec.message());
  fs::remove(marker, ec);
  if (ec) throw InternalError(marker.string() + ": cannot remove the old marker: " + ec.message());
  // Leftover temporaries of killed writers, in subfolders too (sparse/, stereo/depth_maps/, ...).
  std::vector<fs::path> leftovers;
  for (auto it = fs::recursive_directory_iterator(spec_.out_dir, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
    if (IsTemporaryArtefactName(it->path())) leftovers.push_back(it->path());
  for (const auto& leftover : leftovers) fs::remove_all(leftover, ec);
  AddLogFile(spec_.out_dir / (spec_.name + ".log"));
  spdlog::debug("{} {} ({}), config sha256 {}", spec_.name, ToolVersion(), GitCommit(), fingerprint_.config_sha256);
  prepared_ = true;
  return true;
}

void StageRun::Complete(const Json& figures) {
  if (!prepared_) throw InternalError("StageRun::Complete without a successful Prepare");
  for (const auto& output : spec_.outputs) {
    std::error_code ec;
    if (!fs::exists(spec_.out_dir / output, ec))
      throw InternalError(spec_.name + " finished without writing its output " + output);
  }
  const auto finished = std::chrono::system_clock::now();
  Json marker = {
      {"format", StageMarkerFormat(spec_.name)},
      {"version", kStageMarkerVersion},
      {"stage", spec_.name},
      {"tool", {{"name", spec_.name}, {"version", ToolVersion()}, {"commit", GitCommit()}}},
      {"command_line", spec_.command_line},
      {"config", spec_.config},
      {"fingerprint",
       {{"binary_sha256", fingerprint_.binary_sha256},
        {"config_sha256", fingerprint_.config_sha256},
        {"inputs", fingerprint_.inputs}}},
      {"outputs", spec_.outputs},
      {"started", IsoTimeUtc(started_)},
      {"finished", IsoTimeUtc(finished)},
      {"seconds", std::chrono::duration<double>(finished - started_).count()},
      {"host", Hostname()},
      {"figures", figures},
  };
  WriteJsonAtomic(StageMarkerPath(spec_.out_dir, spec_.name), marker);
  spdlog::info("{}: complete ({})", spec_.name, StageMarkerPath(spec_.out_dir, spec_.name).string());
}

Json RequireCompleteStage(const fs::path& work, const std::string& name) {
  const fs::path marker = StageMarkerPath(work / name, name);
  std::error_code ec;
  if (!fs::exists(marker, ec))
    throw InputError(marker, "missing: the " + name + " stage has not completed in " + work.string() +
                                 " (not run yet, or interrupted before it finished)");
  return ReadJsonArtefact(marker, StageMarkerFormat(name), kStageMarkerVersion);
}

}  // namespace phenopod
