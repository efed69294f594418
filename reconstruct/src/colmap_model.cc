#include "phenopod/reconstruct/colmap_model.h"

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <set>
#include <string_view>
#include <utility>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/geometry.h"
#include "phenopod/core/scan.h"

namespace phenopod {
namespace fs = std::filesystem;

namespace {

constexpr CameraModel kAllModels[] = {CameraModel::kSimplePinhole, CameraModel::kPinhole,
                                      CameraModel::kSimpleRadial, CameraModel::kRadial,
                                      CameraModel::kOpenCV};
// Digits COLMAP writes (file.precision(17)): enough to round-trip every double.
constexpr int kDoubleDigits = 17;
// Longest token quoted back in an error message.
constexpr size_t kMaxQuotedToken = 40;

// ---------------------------------------------------------------------------------------------
// Text helpers

bool IsSpace(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}

std::string_view Trim(std::string_view s) {
  while (!s.empty() && IsSpace(s.front())) s.remove_prefix(1);
  while (!s.empty() && IsSpace(s.back())) s.remove_suffix(1);
  return s;
}

std::vector<std::string_view> Tokens(std::string_view s) {
  std::vector<std::string_view> tokens;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && IsSpace(s[i])) ++i;
    const size_t start = i;
    while (i < s.size() && !IsSpace(s[i])) ++i;
    if (i > start) tokens.push_back(s.substr(start, i - start));
  }
  return tokens;
}

// The token in quotes for a message, cut to kMaxQuotedToken, control bytes shown as '?'.
std::string Quote(std::string_view token) {
  std::string q = "'";
  for (size_t i = 0; i < token.size() && i < kMaxQuotedToken; ++i)
    q += static_cast<unsigned char>(token[i]) < 0x20 || token[i] == 0x7f ? '?' : token[i];
  if (token.size() > kMaxQuotedToken) q += "...";
  return q + "'";
}

// %.17g in the C locale, as COLMAP's ostream with precision(17) writes it.
std::string FormatDouble(double value) {
  char buffer[64];
  const auto result = std::to_chars(buffer, buffer + sizeof(buffer), value,
                                    std::chars_format::general, kDoubleDigits);
  return std::string(buffer, result.ptr);
}

bool ParseDouble(std::string_view token, double* value) {
  if (token.size() > 1 && token[0] == '+' && token[1] != '-' && token[1] != '+')
    token.remove_prefix(1);  // COLMAP's std::stold accepts a leading '+'
  const char* end = token.data() + token.size();
  const auto result = std::from_chars(token.data(), end, *value, std::chars_format::general);
  return result.ec == std::errc() && result.ptr == end && std::isfinite(*value);
}

bool ParseInt64(std::string_view token, int64_t* value) {
  const char* end = token.data() + token.size();
  const auto result = std::from_chars(token.data(), end, *value, 10);
  return result.ec == std::errc() && result.ptr == end;
}

// The lines of one text file, with COLMAP's skipping of comments and blank lines.
class TextFile {
 public:
  explicit TextFile(const fs::path& path) : path_(path), content_(ReadFile(path)) {}

  const fs::path& path() const { return path_; }

  // The next physical line, trimmed; false at the end of the file.
  bool NextLine(std::string_view* line) {
    if (position_ >= content_.size()) return false;
    const size_t newline = content_.find('\n', position_);
    const size_t end = newline == std::string::npos ? content_.size() : newline;
    *line = Trim(std::string_view(content_).substr(position_, end - position_));
    position_ = newline == std::string::npos ? content_.size() : newline + 1;
    ++line_number_;
    return true;
  }

  // The next line that is neither empty nor a '#' comment.
  bool NextDataLine(std::string_view* line) {
    while (NextLine(line))
      if (!line->empty() && line->front() != '#') return true;
    return false;
  }

  size_t line_number() const { return line_number_; }

  [[noreturn]] void Fail(size_t line, const std::string& why) const {
    throw InputError(path_, "line " + std::to_string(line) + ": " + why);
  }
  [[noreturn]] void Fail(const std::string& why) const { Fail(line_number_, why); }

  double Number(std::string_view token, const std::string& what) const {
    double value = 0;
    if (!ParseDouble(token, &value)) Fail(what + " must be a finite number, found " + Quote(token));
    return value;
  }

  int64_t Integer(std::string_view token, const std::string& what, int64_t min, int64_t max) const {
    int64_t value = 0;
    if (!ParseInt64(token, &value) || value < min || value > max)
      Fail(what + " must be an integer in [" + std::to_string(min) + ", " + std::to_string(max) +
           "], found " + Quote(token));
    return value;
  }

  int Id(std::string_view token, const std::string& what) const {
    return static_cast<int>(Integer(token, what, 0, INT_MAX));
  }

 private:
  fs::path path_;
  std::string content_;
  size_t position_ = 0;
  size_t line_number_ = 0;
};

std::string ModelNames() {
  std::string names;
  for (CameraModel m : kAllModels)
    names += std::string(names.empty() ? "" : ", ") + CameraModelName(m);
  return names;
}

bool ModelFromName(std::string_view name, CameraModel* model) {
  for (CameraModel m : kAllModels) {
    if (name == CameraModelName(m)) {
      *model = m;
      return true;
    }
  }
  return false;
}

// ---------------------------------------------------------------------------------------------
// Readers

void ReadCameras(const fs::path& path, SparseModel* model) {
  TextFile file(path);
  std::map<int, size_t> first_line;
  std::string_view line;
  while (file.NextDataLine(&line)) {
    const std::vector<std::string_view> t = Tokens(line);
    if (t.size() < 4)
      file.Fail("expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[], found " +
                std::to_string(t.size()) + " fields");
    SparseCamera camera;
    camera.camera_id = file.Id(t[0], "CAMERA_ID");
    if (!ModelFromName(t[1], &camera.intrinsics.model))
      file.Fail("unsupported camera model " + Quote(t[1]) + " (phenopod reads " + ModelNames() +
                ")");
    camera.intrinsics.width = static_cast<int>(file.Integer(t[2], "WIDTH", 1, INT_MAX));
    camera.intrinsics.height = static_cast<int>(file.Integer(t[3], "HEIGHT", 1, INT_MAX));
    const size_t expected = static_cast<size_t>(CameraModelParamCount(camera.intrinsics.model));
    if (t.size() - 4 != expected)
      file.Fail(std::string("camera model ") + CameraModelName(camera.intrinsics.model) +
                " takes " + std::to_string(expected) + " parameters, found " +
                std::to_string(t.size() - 4));
    for (size_t i = 4; i < t.size(); ++i)
      camera.intrinsics.params.push_back(
          file.Number(t[i], "PARAMS[" + std::to_string(i - 4) + "]"));
    const auto [it, inserted] = first_line.emplace(camera.camera_id, file.line_number());
    if (!inserted)
      file.Fail("duplicate CAMERA_ID " + std::to_string(camera.camera_id) + " (first on line " +
                std::to_string(it->second) + ")");
    model->cameras.emplace(camera.camera_id, std::move(camera));
  }
}

// Returns the line of each image's first line, for errors found later.
std::map<int, size_t> ReadImages(const fs::path& path, SparseModel* model) {
  TextFile file(path);
  std::map<int, size_t> first_line;
  std::map<std::string, size_t> name_line;
  std::string_view line;
  while (file.NextDataLine(&line)) {
    const std::vector<std::string_view> t = Tokens(line);
    if (t.size() != 10)
      file.Fail("expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME (10 fields), found " +
                std::to_string(t.size()) + " fields" +
                (t.size() > 10 ? " (COLMAP image names cannot contain spaces)" : ""));
    SparseImage image;
    const size_t line_number = file.line_number();
    image.image_id = file.Id(t[0], "IMAGE_ID");
    const double qw = file.Number(t[1], "QW"), qx = file.Number(t[2], "QX"),
                 qy = file.Number(t[3], "QY"), qz = file.Number(t[4], "QZ");
    const double norm = std::sqrt(qw * qw + qx * qx + qy * qy + qz * qz);
    if (!(std::abs(norm - 1.0) <= kColmapQuaternionNormTolerance))
      file.Fail("the quaternion (QW QX QY QZ) has norm " + FormatDouble(norm) +
                "; expected a unit quaternion (within " +
                FormatDouble(kColmapQuaternionNormTolerance) + ")");
    image.camera_from_world_rotation =
        Eigen::Quaterniond(qw / norm, qx / norm, qy / norm, qz / norm);
    image.camera_from_world_translation =
        Eigen::Vector3d(file.Number(t[5], "TX"), file.Number(t[6], "TY"), file.Number(t[7], "TZ"));
    image.camera_id = file.Id(t[8], "CAMERA_ID");
    if (model->cameras.count(image.camera_id) == 0)
      file.Fail("CAMERA_ID " + std::to_string(image.camera_id) + " is not in cameras.txt");
    image.name = std::string(t[9]);
    const auto [it, inserted] = first_line.emplace(image.image_id, line_number);
    if (!inserted)
      file.Fail("duplicate IMAGE_ID " + std::to_string(image.image_id) + " (first on line " +
                std::to_string(it->second) + ")");
    const auto [name_it, name_inserted] = name_line.emplace(image.name, line_number);
    if (!name_inserted)
      file.Fail("duplicate image NAME " + Quote(image.name) + " (first on line " +
                std::to_string(name_it->second) + ")");

    // The POINTS2D line is the very next line, even when empty (as in COLMAP's reader).
    std::string_view points_line;
    if (!file.NextLine(&points_line))
      file.Fail(line_number, "image " + std::to_string(image.image_id) +
                                 " has no second line (POINTS2D[] as X Y POINT3D_ID, possibly "
                                 "empty); COLMAP needs two lines per image");
    const std::vector<std::string_view> p = Tokens(points_line);
    if (p.size() % 3 != 0)
      file.Fail("expected POINTS2D[] as X Y POINT3D_ID triples, found " + std::to_string(p.size()) +
                " fields");
    for (size_t i = 0; i < p.size(); i += 3) {
      const std::string index = "point " + std::to_string(i / 3);
      const double x = file.Number(p[i], index + " X");
      const double y = file.Number(p[i + 1], index + " Y");
      image.points2d.emplace_back(x, y);
      image.point3d_ids.push_back(
          file.Integer(p[i + 2], index + " POINT3D_ID (-1 for none)", -1, INT64_MAX));
    }
    model->images.emplace(image.image_id, std::move(image));
  }
  return first_line;
}

void ReadPoints(const fs::path& path, const std::map<int, size_t>& image_lines,
                const fs::path& images_path, SparseModel* model) {
  TextFile file(path);
  std::map<int64_t, size_t> first_line;
  std::set<std::pair<int, int>> in_tracks;  // (image id, point2d index) of every track element
  std::string_view line;
  while (file.NextDataLine(&line)) {
    const std::vector<std::string_view> t = Tokens(line);
    if (t.size() < 8 || (t.size() - 8) % 2 != 0)
      file.Fail(
          "expected POINT3D_ID X Y Z R G B ERROR TRACK[] as IMAGE_ID POINT2D_IDX pairs, found " +
          std::to_string(t.size()) + " fields");
    SparsePoint point;
    point.point3d_id = file.Integer(t[0], "POINT3D_ID", 0, INT64_MAX);
    point.xyz =
        Eigen::Vector3d(file.Number(t[1], "X"), file.Number(t[2], "Y"), file.Number(t[3], "Z"));
    point.r = static_cast<uint8_t>(file.Integer(t[4], "R", 0, 255));
    point.g = static_cast<uint8_t>(file.Integer(t[5], "G", 0, 255));
    point.b = static_cast<uint8_t>(file.Integer(t[6], "B", 0, 255));
    point.error = file.Number(t[7], "ERROR");
    const auto [it, inserted] = first_line.emplace(point.point3d_id, file.line_number());
    if (!inserted)
      file.Fail("duplicate POINT3D_ID " + std::to_string(point.point3d_id) + " (first on line " +
                std::to_string(it->second) + ")");
    for (size_t i = 8; i < t.size(); i += 2) {
      const std::string element = "track element " + std::to_string((i - 8) / 2);
      TrackElement e;
      e.image_id = file.Id(t[i], element + " IMAGE_ID");
      e.point2d_index = file.Id(t[i + 1], element + " POINT2D_IDX");
      const auto image = model->images.find(e.image_id);
      if (image == model->images.end())
        file.Fail(element + " refers to IMAGE_ID " + std::to_string(e.image_id) +
                  ", which is not in images.txt");
      const auto& ids = image->second.point3d_ids;
      if (static_cast<size_t>(e.point2d_index) >= ids.size())
        file.Fail(element + " refers to POINT2D_IDX " + std::to_string(e.point2d_index) +
                  " of image " + std::to_string(e.image_id) + ", which has " +
                  std::to_string(ids.size()) + " 2-D points");
      const int64_t observed = ids[static_cast<size_t>(e.point2d_index)];
      if (observed != point.point3d_id)
        file.Fail(element + " (image " + std::to_string(e.image_id) + ", point " +
                  std::to_string(e.point2d_index) + "): images.txt gives that 2-D point " +
                  (observed < 0 ? std::string("no 3-D point")
                                : "POINT3D_ID " + std::to_string(observed)) +
                  ", not " + std::to_string(point.point3d_id));
      if (!in_tracks.emplace(e.image_id, e.point2d_index).second)
        file.Fail(element + " (image " + std::to_string(e.image_id) + ", point " +
                  std::to_string(e.point2d_index) + ") is listed twice in this track");
      point.track.push_back(e);
    }
    model->points.emplace(point.point3d_id, std::move(point));
  }

  // Every 2-D point that names a 3-D point must be in that point's track.
  for (const auto& [image_id, image] : model->images) {
    for (size_t i = 0; i < image.point3d_ids.size(); ++i) {
      const int64_t id = image.point3d_ids[i];
      if (id < 0 || in_tracks.count({image_id, static_cast<int>(i)}) != 0) continue;
      const std::string why =
          model->points.count(id) == 0
              ? ", which is not in points3D.txt"
              : ", but that point's track in points3D.txt does not list this observation";
      throw InputError(images_path, "line " + std::to_string(image_lines.at(image_id) + 1) +
                                        ": point " + std::to_string(i) + " of image " +
                                        std::to_string(image_id) + " observes POINT3D_ID " +
                                        std::to_string(id) + why);
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Writer checks

[[noreturn]] void WriteFail(const fs::path& folder, const std::string& why) {
  throw InternalError("WriteSparseModelText(" + folder.string() + "): " + why);
}

bool ValidName(const std::string& name) {
  if (name.empty()) return false;
  return std::none_of(name.begin(), name.end(),
                      [](char c) { return IsSpace(c) || c == '\n' || c == '\0'; });
}

void CheckWritable(const fs::path& folder, const SparseModel& model) {
  for (const auto& [id, camera] : model.cameras) {
    const std::string where = "camera " + std::to_string(id);
    const CameraIntrinsics& in = camera.intrinsics;
    if (camera.camera_id != id)
      WriteFail(folder, where + " has camera_id " + std::to_string(camera.camera_id));
    if (id < 0) WriteFail(folder, where + ": ids must not be negative");
    if (std::find(std::begin(kAllModels), std::end(kAllModels), in.model) == std::end(kAllModels))
      WriteFail(folder, where + " has an unknown camera model");
    if (in.width <= 0 || in.height <= 0) WriteFail(folder, where + " has a non-positive size");
    if (static_cast<int>(in.params.size()) != CameraModelParamCount(in.model))
      WriteFail(folder, where + ": model " + CameraModelName(in.model) + " takes " +
                            std::to_string(CameraModelParamCount(in.model)) + " parameters, got " +
                            std::to_string(in.params.size()));
    for (double p : in.params)
      if (!std::isfinite(p)) WriteFail(folder, where + " has a non-finite parameter");
  }
  std::set<std::string> names;
  for (const auto& [id, image] : model.images) {
    const std::string where = "image " + std::to_string(id);
    if (image.image_id != id)
      WriteFail(folder, where + " has image_id " + std::to_string(image.image_id));
    if (id < 0) WriteFail(folder, where + ": ids must not be negative");
    if (model.cameras.count(image.camera_id) == 0)
      WriteFail(folder, where + " uses camera " + std::to_string(image.camera_id) +
                            ", which the model lacks");
    if (!ValidName(image.name))
      WriteFail(folder, where + " has name '" + image.name +
                            "': COLMAP's text format needs a non-empty name without whitespace");
    if (!names.insert(image.name).second)
      WriteFail(folder, where + ": duplicate name '" + image.name + "'");
    const double norm = image.camera_from_world_rotation.norm();
    if (!std::isfinite(norm) || norm == 0.0)
      WriteFail(folder, where + " has a zero or non-finite quaternion");
    if (!image.camera_from_world_translation.allFinite())
      WriteFail(folder, where + " has a non-finite translation");
    if (image.points2d.size() != image.point3d_ids.size())
      WriteFail(folder, where + " has " + std::to_string(image.points2d.size()) + " points2d but " +
                            std::to_string(image.point3d_ids.size()) + " point3d_ids");
    for (size_t i = 0; i < image.points2d.size(); ++i) {
      if (!image.points2d[i].allFinite()) WriteFail(folder, where + " has a non-finite 2-D point");
      if (image.point3d_ids[i] < -1) WriteFail(folder, where + " has a point3d_id below -1");
    }
  }
  std::set<std::pair<int, int>> in_tracks;
  for (const auto& [id, point] : model.points) {
    const std::string where = "point " + std::to_string(id);
    if (point.point3d_id != id)
      WriteFail(folder, where + " has point3d_id " + std::to_string(point.point3d_id));
    if (id < 0) WriteFail(folder, where + ": ids must not be negative");
    if (!point.xyz.allFinite() || !std::isfinite(point.error))
      WriteFail(folder, where + " has a non-finite coordinate or error");
    for (const TrackElement& e : point.track) {
      const auto image = model.images.find(e.image_id);
      if (image == model.images.end())
        WriteFail(folder, where + "'s track refers to image " + std::to_string(e.image_id) +
                              ", which the model lacks");
      if (e.point2d_index < 0 ||
          static_cast<size_t>(e.point2d_index) >= image->second.point3d_ids.size() ||
          image->second.point3d_ids[static_cast<size_t>(e.point2d_index)] != id)
        WriteFail(folder, where + "'s track element (image " + std::to_string(e.image_id) +
                              ", point " + std::to_string(e.point2d_index) +
                              ") is not a 2-D point of that image observing this point");
      if (!in_tracks.emplace(e.image_id, e.point2d_index).second)
        WriteFail(folder, where + "'s track lists (image " + std::to_string(e.image_id) +
                              ", point " + std::to_string(e.point2d_index) + ") twice");
    }
  }
  for (const auto& [id, image] : model.images)
    for (size_t i = 0; i < image.point3d_ids.size(); ++i)
      if (image.point3d_ids[i] >= 0 && in_tracks.count({id, static_cast<int>(i)}) == 0)
        WriteFail(folder, "image " + std::to_string(id) + "'s point " + std::to_string(i) +
                              " observes point " + std::to_string(image.point3d_ids[i]) +
                              ", whose track does not list it");
}

size_t NumObservations(const SparseModel& model) {
  size_t n = 0;
  for (const auto& entry : model.images)
    for (int64_t id : entry.second.point3d_ids)
      if (id >= 0) ++n;
  return n;
}

std::string CamerasText(const SparseModel& model) {
  std::string out =
      "# Camera list with one line of data per camera:\n"
      "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
      "# Number of cameras: " +
      std::to_string(model.cameras.size()) + "\n";
  for (const auto& [id, camera] : model.cameras) {
    out += std::to_string(id) + " " + CameraModelName(camera.intrinsics.model) + " " +
           std::to_string(camera.intrinsics.width) + " " + std::to_string(camera.intrinsics.height);
    for (double p : camera.intrinsics.params) out += " " + FormatDouble(p);
    out += "\n";
  }
  return out;
}

std::string ImagesText(const SparseModel& model) {
  const double mean_observations =
      model.images.empty()
          ? 0.0
          : static_cast<double>(NumObservations(model)) / static_cast<double>(model.images.size());
  std::string out =
      "# Image list with two lines of data per image:\n"
      "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
      "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
      "# Number of images: " +
      std::to_string(model.images.size()) +
      ", mean observations per image: " + FormatDouble(mean_observations) + "\n";
  for (const auto& [id, image] : model.images) {
    const Eigen::Quaterniond q = image.camera_from_world_rotation.normalized();
    const Eigen::Vector3d& t = image.camera_from_world_translation;
    out += std::to_string(id);
    for (double v : {q.w(), q.x(), q.y(), q.z(), t.x(), t.y(), t.z()}) out += " " + FormatDouble(v);
    out += " " + std::to_string(image.camera_id) + " " + image.name + "\n";
    for (size_t i = 0; i < image.points2d.size(); ++i) {
      if (i > 0) out += " ";
      out += FormatDouble(image.points2d[i].x()) + " " + FormatDouble(image.points2d[i].y()) + " " +
             std::to_string(image.point3d_ids[i]);
    }
    out += "\n";
  }
  return out;
}

std::string PointsText(const SparseModel& model) {
  const double mean_track_length =
      model.points.empty()
          ? 0.0
          : static_cast<double>(NumObservations(model)) / static_cast<double>(model.points.size());
  std::string out =
      "# 3D point list with one line of data per point:\n"
      "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
      "# Number of points: " +
      std::to_string(model.points.size()) +
      ", mean track length: " + FormatDouble(mean_track_length) + "\n";
  for (const auto& [id, point] : model.points) {
    out += std::to_string(id);
    for (double v : {point.xyz.x(), point.xyz.y(), point.xyz.z()}) out += " " + FormatDouble(v);
    out += " " + std::to_string(point.r) + " " + std::to_string(point.g) + " " +
           std::to_string(point.b) + " " + FormatDouble(point.error) + " ";
    // COLMAP writes "ERROR " and then the track without its last space: an empty track leaves a
    // trailing space.
    for (size_t i = 0; i < point.track.size(); ++i) {
      if (i > 0) out += " ";
      out += std::to_string(point.track[i].image_id) + " " +
             std::to_string(point.track[i].point2d_index);
    }
    out += "\n";
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Dense maps

constexpr bool kHostIsLittleEndian = __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__;
// A header is three numbers of at most 10 digits (each <= INT_MAX), each followed by '&'.
constexpr size_t kMaxDenseHeaderBytes = 3 * 11;

uint32_t SwapBytes(uint32_t v) {
  return (v >> 24) | ((v >> 8) & 0x0000FF00u) | ((v << 8) & 0x00FF0000u) | (v << 24);
}

std::string ByteDescription(unsigned char c) {
  char buffer[32];
  if (c >= 0x20 && c < 0x7f)
    std::snprintf(buffer, sizeof(buffer), "'%c' (0x%02X)", c, c);
  else
    std::snprintf(buffer, sizeof(buffer), "0x%02X", c);
  return buffer;
}

}  // namespace

// ---------------------------------------------------------------------------------------------

Eigen::Matrix4d SparseImage::WorldFromCamera() const {
  const Eigen::Matrix3d camera_from_world =
      camera_from_world_rotation.normalized().toRotationMatrix();
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = camera_from_world.transpose();
  m.topRightCorner<3, 1>() = -(camera_from_world.transpose() * camera_from_world_translation);
  return m;
}

void SparseImage::SetWorldFromCamera(const Eigen::Matrix4d& world_from_camera) {
  const std::string why = WhyNotRigid(world_from_camera);
  if (!why.empty())
    throw InternalError("SparseImage::SetWorldFromCamera (image " + std::to_string(image_id) +
                        "): world_from_camera is not rigid: " + why);
  const Eigen::Matrix3d camera_from_world = world_from_camera.topLeftCorner<3, 3>().transpose();
  camera_from_world_rotation = Eigen::Quaterniond(camera_from_world).normalized();
  camera_from_world_translation = -(camera_from_world * world_from_camera.topRightCorner<3, 1>());
}

SparseModel ReadSparseModelText(const fs::path& folder) {
  SparseModel model;
  ReadCameras(folder / "cameras.txt", &model);
  const std::map<int, size_t> image_lines = ReadImages(folder / "images.txt", &model);
  ReadPoints(folder / "points3D.txt", image_lines, folder / "images.txt", &model);
  return model;
}

void WriteSparseModelText(const fs::path& folder, const SparseModel& model) {
  CheckWritable(folder, model);
  const std::string cameras = CamerasText(model);
  const std::string images = ImagesText(model);
  const std::string points = PointsText(model);
  WriteFileAtomic(folder / "cameras.txt", cameras);
  WriteFileAtomic(folder / "images.txt", images);
  WriteFileAtomic(folder / "points3D.txt", points);
}

DenseMap ReadDenseMap(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, std::string("cannot open: ") + std::strerror(errno));
  std::error_code ec;
  const uintmax_t file_size = fs::file_size(path, ec);
  if (ec) throw InputError(path, "cannot read its size: " + ec.message());

  char header[kMaxDenseHeaderBytes];
  in.read(header, static_cast<std::streamsize>(std::min<uintmax_t>(file_size, sizeof(header))));
  const size_t header_available = static_cast<size_t>(in.gcount());
  in.clear();

  static const char* const kFieldNames[] = {"width", "height", "channels"};
  uint64_t dims[3] = {0, 0, 0};
  size_t pos = 0;
  for (int field = 0; field < 3; ++field) {
    const size_t start = pos;
    uint64_t value = 0;
    while (pos < header_available && header[pos] >= '0' && header[pos] <= '9') {
      value = value * 10 + static_cast<uint64_t>(header[pos] - '0');
      ++pos;
      if (pos - start > 10 || value > static_cast<uint64_t>(INT_MAX))
        throw InputError(path, "byte offset " + std::to_string(start) + ": the " +
                                   kFieldNames[field] +
                                   " in the header has more than 10 digits "
                                   "or exceeds " +
                                   std::to_string(INT_MAX));
    }
    if (pos >= header_available)
      throw InputError(path, "byte offset " + std::to_string(pos) +
                                 ": the file ends inside its header; expected "
                                 "'<width>&<height>&<channels>&' followed by float32 data");
    if (pos == start || header[pos] != '&')
      throw InputError(path, "byte offset " + std::to_string(pos) + ": bad header: expected " +
                                 (pos == start ? std::string("a digit of the ") + kFieldNames[field]
                                               : std::string("a digit or '&'")) +
                                 ", found " +
                                 ByteDescription(static_cast<unsigned char>(header[pos])));
    if (value == 0)
      throw InputError(path, "byte offset " + std::to_string(start) + ": the " +
                                 kFieldNames[field] +
                                 " in the header is 0; COLMAP requires it to be positive");
    dims[field] = value;
    ++pos;  // the '&'
  }
  const size_t data_offset = pos;

  // Each dimension is below 2^31, so the product of two fits in 62 bits; check the third.
  const uint64_t plane = dims[0] * dims[1];
  const uint64_t max_values = std::numeric_limits<uint64_t>::max() / sizeof(float);
  const bool overflows = dims[2] > max_values / plane;
  const uint64_t available = file_size - data_offset;
  const std::string declared = std::to_string(dims[0]) + " x " + std::to_string(dims[1]) + " x " +
                               std::to_string(dims[2]) + " float32 values";
  if (overflows || plane * dims[2] * sizeof(float) > available) {
    const std::string needed = overflows
                                   ? std::string("more bytes than any file holds")
                                   : std::to_string(plane * dims[2] * sizeof(float)) + " bytes";
    throw InputError(path, "byte offset " + std::to_string(data_offset) + ": the header declares " +
                               declared + " (" + needed + " from byte offset " +
                               std::to_string(data_offset) + "), but the file has only " +
                               std::to_string(available) +
                               " bytes after the header (truncated, or "
                               "dimensions too large; it ends at byte offset " +
                               std::to_string(file_size) + ")");
  }
  const uint64_t count = plane * dims[2];
  const uint64_t data_bytes = count * sizeof(float);
  if (data_bytes < available)
    throw InputError(path, "byte offset " + std::to_string(data_offset + data_bytes) + ": " +
                               std::to_string(available - data_bytes) +
                               " unexpected bytes after the " + declared);
  if (count > std::numeric_limits<size_t>::max() / sizeof(float))
    throw InputError(path, "the header declares " + declared + ", too many for this machine");

  DenseMap map;
  map.width = static_cast<int>(dims[0]);
  map.height = static_cast<int>(dims[1]);
  map.channels = static_cast<int>(dims[2]);
  map.values.resize(static_cast<size_t>(count));
  in.seekg(static_cast<std::streamoff>(data_offset));
  in.read(reinterpret_cast<char*>(map.values.data()), static_cast<std::streamsize>(data_bytes));
  const uint64_t got = static_cast<uint64_t>(in.gcount());
  if (got != data_bytes)
    throw InputError(path, "byte offset " + std::to_string(data_offset + got) +
                               ": truncated while reading (the file changed size?); expected " +
                               std::to_string(data_bytes) + " data bytes from byte offset " +
                               std::to_string(data_offset));
  if (!kHostIsLittleEndian) {
    for (float& v : map.values) {
      uint32_t bits;
      std::memcpy(&bits, &v, sizeof(bits));
      bits = SwapBytes(bits);
      std::memcpy(&v, &bits, sizeof(bits));
    }
  }
  return map;
}

void WriteDenseMap(const fs::path& path, const DenseMap& map) {
  if (map.width <= 0 || map.height <= 0 || map.channels <= 0)
    throw InternalError("WriteDenseMap(" + path.string() + "): dimensions " +
                        std::to_string(map.width) + " x " + std::to_string(map.height) + " x " +
                        std::to_string(map.channels) + " must all be positive");
  const uint64_t count = static_cast<uint64_t>(map.width) * static_cast<uint64_t>(map.height) *
                         static_cast<uint64_t>(map.channels);
  if (map.values.size() != count)
    throw InternalError("WriteDenseMap(" + path.string() +
                        "): " + std::to_string(map.values.size()) + " values for " +
                        std::to_string(map.width) + " x " + std::to_string(map.height) + " x " +
                        std::to_string(map.channels));
  std::string bytes = std::to_string(map.width) + "&" + std::to_string(map.height) + "&" +
                      std::to_string(map.channels) + "&";
  const size_t data_offset = bytes.size();
  bytes.resize(data_offset + map.values.size() * sizeof(float));
  char* out = bytes.data() + data_offset;
  for (float v : map.values) {
    uint32_t bits;
    std::memcpy(&bits, &v, sizeof(bits));
    if (!kHostIsLittleEndian) bits = SwapBytes(bits);
    std::memcpy(out, &bits, sizeof(bits));
    out += sizeof(bits);
  }
  WriteFileAtomic(path, bytes);
}

}  // namespace phenopod
