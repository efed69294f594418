#include "phenopod/core/scan.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <regex>
#include <set>
#include <string_view>

#include "phenopod/core/error.h"

namespace phenopod {
namespace fs = std::filesystem;

namespace {

struct KindName {
  ScanKind kind;
  const char* name;
};
constexpr KindName kKinds[] = {{ScanKind::kPod, "pod"},
                               {ScanKind::kTurntable, "turntable"},
                               {ScanKind::kTof, "tof"},
                               {ScanKind::kRgbd, "rgbd"},
                               {ScanKind::kStemVideo, "stem_video"}};

struct ModelName {
  CameraModel model;
  const char* name;
  int params;
};
constexpr ModelName kModels[] = {{CameraModel::kSimplePinhole, "SIMPLE_PINHOLE", 3},
                                 {CameraModel::kPinhole, "PINHOLE", 4},
                                 {CameraModel::kSimpleRadial, "SIMPLE_RADIAL", 4},
                                 {CameraModel::kRadial, "RADIAL", 5},
                                 {CameraModel::kOpenCV, "OPENCV", 8}};

std::string Choices(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ", ") + ("\"" + n + "\"");
  return "one of " + out;
}

// A path field: relative to the JSON file's folder, and the file must exist.
fs::path ExistingFile(const JsonReader& r, const std::string& key) {
  const std::string value = r.String(key);
  if (value.empty()) r.Fail(key, "a file path", "an empty string");
  const fs::path resolved = (r.file().parent_path() / value).lexically_normal();
  std::error_code ec;
  if (!fs::exists(resolved, ec))
    r.Fail(key, "an existing file", "\"" + value + "\", which does not exist (looked for " + resolved.string() + ")");
  if (!fs::is_regular_file(resolved, ec)) r.Fail(key, "a file", "\"" + value + "\", which is not a regular file");
  return fs::absolute(resolved);
}

double PositiveNumber(const JsonReader& r, const std::string& key) {
  const double v = r.Number(key);
  if (!(v > 0)) r.Fail(key, "a positive number", std::to_string(v));
  return v;
}

// True when `pattern` is safe to hand to printf with one int: exactly one integer conversion
// (%d, %05d, %i, ...) and otherwise only literal text and "%%". Anything else ("%s", "%n", two
// conversions, a lone '%') would be undefined behaviour, or never advance.
bool IsFramePattern(const std::string& pattern) {
  int conversions = 0;
  for (size_t i = 0; i < pattern.size(); ++i) {
    if (pattern[i] != '%') continue;
    if (++i < pattern.size() && pattern[i] == '%') continue;
    while (i < pattern.size() && std::string_view("-+ 0#").find(pattern[i]) != std::string_view::npos) ++i;
    while (i < pattern.size() && std::isdigit(static_cast<unsigned char>(pattern[i]))) ++i;
    if (i < pattern.size() && pattern[i] == '.') {
      ++i;
      while (i < pattern.size() && std::isdigit(static_cast<unsigned char>(pattern[i]))) ++i;
    }
    if (i >= pattern.size() || (pattern[i] != 'd' && pattern[i] != 'i')) return false;
    ++conversions;
  }
  return conversions == 1;
}

// A path as literal text inside a printf pattern.
std::string EscapePercent(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '%') out += '%';
    out += c;
  }
  return out;
}

// A calendar date "YYYY-MM-DD".
bool IsDate(const std::string& text) {
  static const std::regex kDate("([0-9]{4})-([0-9]{2})-([0-9]{2})");
  std::smatch m;
  if (!std::regex_match(text, m, kDate)) return false;
  const int year = std::stoi(m[1]), month = std::stoi(m[2]), day = std::stoi(m[3]);
  if (month < 1 || month > 12 || day < 1) return false;
  static const int kDays[] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
  const bool leap = (year % 4 == 0 && year % 100 != 0) || year % 400 == 0;
  return day <= kDays[month - 1] + (month == 2 && leap ? 1 : 0);
}

// Frame files of a printf pattern ("frames/%05d.png"), from index 0 or 1 up to the first gap.
// The pattern must have passed IsFramePattern.
std::vector<fs::path> PatternFrames(const std::string& pattern) {
  std::vector<fs::path> frames;
  char name[4096];
  for (int start : {0, 1}) {
    for (int i = start;; ++i) {
      std::snprintf(name, sizeof name, pattern.c_str(), i);
      std::error_code ec;
      if (!fs::is_regular_file(name, ec)) break;
      frames.emplace_back(name);
    }
    if (!frames.empty()) break;
  }
  return frames;
}

void RequireKeyAbsent(const JsonReader& r, const std::string& key, const std::string& kind) {
  if (r.Has(key)) r.Fail(key, "no such field for kind \"" + kind + "\"", DescribeJson(r.Raw(key)));
}

}  // namespace

const char* ScanKindName(ScanKind kind) {
  for (const auto& k : kKinds)
    if (k.kind == kind) return k.name;
  return "?";
}

const char* EnvironmentName(Environment environment) {
  return environment == Environment::kField ? "field" : "greenhouse";
}

const char* CameraModelName(CameraModel model) {
  for (const auto& m : kModels)
    if (m.model == model) return m.name;
  return "?";
}

int CameraModelParamCount(CameraModel model) {
  for (const auto& m : kModels)
    if (m.model == model) return m.params;
  return 0;
}

const RigCamera* Rig::Find(const std::string& name) const {
  for (const auto& c : cameras)
    if (c.name == name) return &c;
  return nullptr;
}

bool Rig::calibrated() const {
  return std::all_of(cameras.begin(), cameras.end(),
                     [](const RigCamera& c) { return c.params && c.pod_from_camera; });
}

Rig LoadRig(const fs::path& file) {
  const Json doc = ReadJsonArtefact(file, "phenopod.rig", 1);
  JsonReader r(doc, file);
  Rig rig;
  rig.file = fs::absolute(file);
  const size_t n = r.ArraySize("cameras");
  if (n == 0) r.Fail("cameras", "at least one camera", "an empty list");
  std::set<std::string> names;
  for (size_t i = 0; i < n; ++i) {
    const JsonReader c = r.Element("cameras", i);
    RigCamera cam;
    cam.name = c.String("name");
    if (cam.name.empty()) c.Fail("name", "a camera name", "an empty string");
    if (!names.insert(cam.name).second) c.Fail("name", "a name no other camera has", "\"" + cam.name + "\" again");
    const std::string model = c.String("model");
    bool known = false;
    std::vector<std::string> model_names;
    for (const auto& m : kModels) {
      model_names.push_back(m.name);
      if (model == m.name) {
        cam.model = m.model;
        known = true;
      }
    }
    if (!known) c.Fail("model", "a COLMAP camera model, " + Choices(model_names), "\"" + model + "\"");
    cam.width = c.Integer("width");
    cam.height = c.Integer("height");
    if (cam.width <= 0) c.Fail("width", "a positive image width", std::to_string(cam.width));
    if (cam.height <= 0) c.Fail("height", "a positive image height", std::to_string(cam.height));
    if (c.Has("params")) {
      cam.params = c.Numbers("params", CameraModelParamCount(cam.model));
      if (!((*cam.params)[0] > 0)) c.Fail("params[0]", "a positive focal length", std::to_string((*cam.params)[0]));
      // PINHOLE and OPENCV start fx fy; the other models have a single f.
      const bool two_focals = cam.model == CameraModel::kPinhole || cam.model == CameraModel::kOpenCV;
      if (two_focals && !((*cam.params)[1] > 0)) c.Fail("params[1]", "a positive focal length", std::to_string((*cam.params)[1]));
    }
    cam.pod_from_camera = c.OptionalRigidTransform("pod_from_camera");
    rig.cameras.push_back(std::move(cam));
  }
  return rig;
}

Scan LoadScan(const fs::path& folder_or_file) {
  std::error_code ec;
  const fs::path file = fs::is_directory(folder_or_file, ec) ? folder_or_file / "scan.json" : folder_or_file;
  if (!fs::exists(file, ec))
    throw InputError(file, "no scan.json here: not a scan folder");
  const Json doc = ReadJsonArtefact(file, "phenopod.scan", 1);
  JsonReader r(doc, file);
  Scan scan;
  scan.file = fs::absolute(file);
  scan.folder = scan.file.parent_path();
  scan.raw = doc;

  scan.scan_id = r.String("scan_id");
  static const std::regex kSafeId("[A-Za-z0-9][A-Za-z0-9._-]{0,127}");
  if (!std::regex_match(scan.scan_id, kSafeId))
    r.Fail("scan_id", "letters, digits, '.', '_' or '-' (it names files and table rows)", "\"" + scan.scan_id + "\"");
  scan.plot = r.String("plot");
  scan.plant = r.String("plant");
  scan.date = r.String("date");
  if (!IsDate(scan.date)) r.Fail("date", "a date YYYY-MM-DD", "\"" + scan.date + "\"");
  scan.crop = r.String("crop");

  const std::string environment = r.String("environment");
  if (environment == "field") scan.environment = Environment::kField;
  else if (environment == "greenhouse") scan.environment = Environment::kGreenhouse;
  else r.Fail("environment", "one of \"field\", \"greenhouse\"", "\"" + environment + "\"");

  const std::string kind = r.String("kind");
  bool known_kind = false;
  std::vector<std::string> kind_names;
  for (const auto& k : kKinds) {
    kind_names.push_back(k.name);
    if (kind == k.name) {
      scan.kind = k.kind;
      known_kind = true;
    }
  }
  if (!known_kind) r.Fail("kind", Choices(kind_names), "\"" + kind + "\"");

  const bool needs_rig = scan.kind == ScanKind::kPod || scan.kind == ScanKind::kTurntable ||
                         scan.kind == ScanKind::kStemVideo;
  if (needs_rig || r.Has("rig")) {
    if (!r.Has("rig")) r.Fail("rig", "a rig.json path (kind \"" + kind + "\" needs camera intrinsics)", "nothing (the field is missing)");
    scan.rig = LoadRig(ExistingFile(r, "rig"));
  }
  if (scan.kind == ScanKind::kTurntable && scan.rig->cameras.size() != 1)
    throw InputError(scan.rig->file, "field 'cameras': expected exactly one camera for a turntable scan, found " + std::to_string(scan.rig->cameras.size()));

  if (r.Has("workspace")) {
    const JsonReader w = r.Object("workspace");
    const auto lo = w.Numbers("min", 3);
    const auto hi = w.Numbers("max", 3);
    scan.workspace = Workspace{{lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]}};
    for (int a = 0; a < 3; ++a)
      if (!(lo[static_cast<size_t>(a)] < hi[static_cast<size_t>(a)]))
        w.Fail("max", "each coordinate above the one in 'min'", "max[" + std::to_string(a) + "] = " + std::to_string(hi[static_cast<size_t>(a)]) + " <= min " + std::to_string(lo[static_cast<size_t>(a)]));
  }

  if (scan.kind == ScanKind::kTof) {
    if (!r.Has("mount")) r.Fail("mount", "{\"height_m\", \"tilt_deg\"} for a tof scan", "nothing (the field is missing)");
    const JsonReader m = r.Object("mount");
    scan.mount = Mount{PositiveNumber(m, "height_m"), m.Number("tilt_deg")};
    if (std::abs(scan.mount->tilt_deg) > 90) m.Fail("tilt_deg", "an angle in [-90, 90]", std::to_string(scan.mount->tilt_deg));
  }

  const size_t n = r.ArraySize("captures");
  if (n == 0) r.Fail("captures", "at least one capture", "an empty list");
  std::set<std::string> ids;
  for (size_t i = 0; i < n; ++i) {
    const JsonReader c = r.Element("captures", i);
    Capture cap;
    cap.id = c.String("id");
    if (!std::regex_match(cap.id, kSafeId)) c.Fail("id", "letters, digits, '.', '_' or '-' (it names files)", "\"" + cap.id + "\"");
    if (!ids.insert(cap.id).second) c.Fail("id", "an id no other capture has", "\"" + cap.id + "\" again");
    switch (scan.kind) {
      case ScanKind::kPod: {
        cap.arm_height_m = c.OptionalNumber("arm_height_m");
        cap.world_from_pod = c.OptionalRigidTransform("world_from_pod");
        const JsonReader images = c.Object("images");
        if (images.json().empty()) images.Fail("", "at least one camera image", "an empty object");
        for (const auto& item : images.json().items()) {
          if (scan.rig->Find(item.key()) == nullptr)
            images.Fail(item.key(), "a camera named in " + scan.rig->file.filename().string(), "a camera that the rig does not have");
          cap.images[item.key()] = ExistingFile(images, item.key());
        }
        break;
      }
      case ScanKind::kTurntable:
        cap.turntable_deg = c.Number("turntable_deg");
        [[fallthrough]];
      case ScanKind::kRgbd:
        cap.color = ExistingFile(c, "color");
        cap.depth = ExistingFile(c, "depth");
        cap.depth_scale = PositiveNumber(c, "depth_scale");
        break;
      case ScanKind::kTof:
        cap.cloud = ExistingFile(c, "cloud");
        break;
      case ScanKind::kStemVideo: {
        const std::string video = c.String("video");
        if (video.find('%') != std::string::npos) {
          if (!IsFramePattern(video))
            c.Fail("video", "a video file or a frame pattern with one integer conversion such as %05d (a literal '%' written as %%)", "\"" + video + "\"");
          // The folder is literal text: escape any '%' in it before it joins the pattern.
          cap.video = (fs::path(EscapePercent(scan.folder.string())) / video).lexically_normal().string();
          if (PatternFrames(cap.video).empty())
            c.Fail("video", "a frame pattern matching files from index 0 or 1", "\"" + video + "\", which matches no file");
        } else {
          cap.video = ExistingFile(c, "video").string();
        }
        cap.fps = PositiveNumber(c, "fps");
        cap.encoder = ExistingFile(c, "encoder");
        cap.lidar = ExistingFile(c, "lidar");
        cap.camera_from_lidar_lateral_m = c.Number("camera_from_lidar_lateral_m");
        break;
      }
    }
    if (scan.kind != ScanKind::kPod) {
      RequireKeyAbsent(c, "images", kind);
    }
    scan.captures.push_back(std::move(cap));
  }
  return scan;
}

std::vector<fs::path> Scan::ReferencedFiles() const {
  std::vector<fs::path> files{file};
  if (rig) files.push_back(rig->file);
  for (const auto& c : captures) {
    for (const auto& image : c.images) files.push_back(image.second);
    for (const fs::path* p : {&c.color, &c.depth, &c.cloud, &c.encoder, &c.lidar})
      if (!p->empty()) files.push_back(*p);
    if (!c.video.empty()) {
      std::error_code ec;
      if (!fs::is_regular_file(c.video, ec) && IsFramePattern(c.video)) {  // a frame pattern
        for (const auto& f : PatternFrames(c.video)) files.push_back(fs::absolute(f));
      } else {
        files.emplace_back(c.video);
      }
    }
  }
  std::sort(files.begin(), files.end());
  files.erase(std::unique(files.begin(), files.end()), files.end());
  return files;
}

}  // namespace phenopod
