#include "phenopod/core/json_io.h"

#include <climits>
#include <cmath>
#include <cstdint>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/geometry.h"

namespace phenopod {
namespace fs = std::filesystem;

std::string DescribeJson(const Json& value) {
  switch (value.type()) {
    case Json::value_t::null: return "null";
    case Json::value_t::object: return "an object";
    case Json::value_t::array: return "a list of " + std::to_string(value.size());
    case Json::value_t::string: {
      std::string s = value.get<std::string>();
      if (s.size() > 60) s = s.substr(0, 57) + "...";
      return "\"" + s + "\"";
    }
    default: return value.dump();
  }
}

Json ReadJsonFile(const fs::path& path) {
  const std::string text = ReadFile(path);
  try {
    return Json::parse(text);
  } catch (const Json::parse_error& e) {
    // e.byte is the 1-based offset of the failure; say it as a byte offset and a line.
    size_t line = 1;
    for (size_t i = 0; i + 1 < e.byte && i < text.size(); ++i) line += text[i] == '\n';
    throw InputError(path, "line " + std::to_string(line) + " (byte " + std::to_string(e.byte) +
                               "): invalid JSON");
  } catch (const Json::exception& e) {
    // Not a syntax error but still bad input, e.g. "number overflow parsing '1e999'".
    std::string what = e.what();
    const size_t bracket = what.find("] ");
    if (what.rfind("[json.exception.", 0) == 0 && bracket != std::string::npos) what = what.substr(bracket + 2);
    throw InputError(path, "invalid JSON: " + what);
  }
}

namespace {
// An integer JSON value that fits an int (get<int>() would silently wrap 2^32 + 1 to 1).
bool IsInt(const Json& v) {
  if (v.is_number_unsigned()) return v.get<uint64_t>() <= static_cast<uint64_t>(INT_MAX);
  if (v.is_number_integer()) {
    const int64_t i = v.get<int64_t>();
    return i >= INT_MIN && i <= INT_MAX;
  }
  return false;
}
}  // namespace

void CheckFormatVersion(const Json& doc, const fs::path& path, const std::string& format,
                        int version) {
  if (!doc.is_object()) throw InputError(path, "expected a JSON object, found " + DescribeJson(doc));
  if (!doc.contains("format"))
    throw InputError(path, "field 'format': missing, expected \"" + format + "\"");
  if (!doc["format"].is_string() || doc["format"].get<std::string>() != format)
    throw InputError(path, "field 'format': expected \"" + format + "\", found " +
                               DescribeJson(doc["format"]));
  if (!doc.contains("version"))
    throw InputError(path, "field 'version': missing, expected " + std::to_string(version));
  if (!IsInt(doc["version"]) || doc["version"].get<int>() != version)
    throw InputError(path, "field 'version': expected " + std::to_string(version) + " (format " +
                               format + "), found " + DescribeJson(doc["version"]));
}

Json ReadJsonArtefact(const fs::path& path, const std::string& format, int version) {
  Json doc = ReadJsonFile(path);
  CheckFormatVersion(doc, path, format, version);
  return doc;
}

void WriteJsonAtomic(const fs::path& path, const Json& doc) {
  // Strings from the OS (paths, argv) need not be UTF-8: replace bad bytes, never throw.
  WriteFileAtomic(path, doc.dump(2, ' ', false, Json::error_handler_t::replace) + "\n");
}

JsonReader::JsonReader(const Json& object, fs::path file, std::string where)
    : object_(object), file_(std::move(file)), where_(std::move(where)) {}

std::string JsonReader::PathOf(const std::string& key) const {
  if (key.empty()) return where_;  // the object itself
  return where_.empty() ? key : where_ + "." + key;
}

void JsonReader::Fail(const std::string& key, const std::string& expected,
                      const std::string& found) const {
  throw InputError(file_, "field '" + PathOf(key) + "': expected " + expected + ", found " + found);
}

bool JsonReader::Has(const std::string& key) const {
  return object_.is_object() && object_.contains(key) && !object_[key].is_null();
}

const Json& JsonReader::Raw(const std::string& key) const {
  if (!Has(key)) Fail(key, "a value", "nothing (the field is missing)");
  return object_[key];
}

std::string JsonReader::String(const std::string& key) const {
  const Json& v = Raw(key);
  if (!v.is_string()) Fail(key, "a string", DescribeJson(v));
  return v.get<std::string>();
}

std::optional<std::string> JsonReader::OptionalString(const std::string& key) const {
  if (!Has(key)) return std::nullopt;
  return String(key);
}

double JsonReader::Number(const std::string& key) const {
  const Json& v = Raw(key);
  if (!v.is_number()) Fail(key, "a number", DescribeJson(v));
  const double d = v.get<double>();
  if (!std::isfinite(d)) Fail(key, "a finite number", DescribeJson(v));
  return d;
}

std::optional<double> JsonReader::OptionalNumber(const std::string& key) const {
  if (!Has(key)) return std::nullopt;
  return Number(key);
}

int JsonReader::Integer(const std::string& key) const {
  const Json& v = Raw(key);
  if (!v.is_number_integer()) Fail(key, "an integer", DescribeJson(v));
  if (!IsInt(v)) Fail(key, "an integer in [" + std::to_string(INT_MIN) + ", " + std::to_string(INT_MAX) + "]", DescribeJson(v));
  return v.get<int>();
}

std::vector<double> JsonReader::Numbers(const std::string& key, int expected) const {
  const Json& v = Raw(key);
  const std::string want =
      expected < 0 ? "a list of numbers" : "a list of " + std::to_string(expected) + " numbers";
  if (!v.is_array()) Fail(key, want, DescribeJson(v));
  if (expected >= 0 && v.size() != static_cast<size_t>(expected)) Fail(key, want, DescribeJson(v));
  std::vector<double> out;
  out.reserve(v.size());
  for (size_t i = 0; i < v.size(); ++i) {
    if (!v[i].is_number() || !std::isfinite(v[i].get<double>()))
      Fail(key + "[" + std::to_string(i) + "]", "a finite number", DescribeJson(v[i]));
    out.push_back(v[i].get<double>());
  }
  return out;
}

Eigen::Matrix4d JsonReader::RigidTransform(const std::string& key) const {
  const Eigen::Matrix4d m = MatrixFromRowMajor(Numbers(key, 16));
  const std::string why = WhyNotRigid(m);
  if (!why.empty()) Fail(key, "a rigid transform (16 row-major numbers)", "a matrix where " + why);
  return m;
}

std::optional<Eigen::Matrix4d> JsonReader::OptionalRigidTransform(const std::string& key) const {
  if (!Has(key)) return std::nullopt;
  return RigidTransform(key);
}

JsonReader JsonReader::Object(const std::string& key) const {
  const Json& v = Raw(key);
  if (!v.is_object()) Fail(key, "an object", DescribeJson(v));
  return JsonReader(v, file_, PathOf(key));
}

size_t JsonReader::ArraySize(const std::string& key) const {
  const Json& v = Raw(key);
  if (!v.is_array()) Fail(key, "a list", DescribeJson(v));
  return v.size();
}

JsonReader JsonReader::Element(const std::string& key, size_t i) const {
  const Json& v = Raw(key);
  if (!v.is_array() || i >= v.size()) Fail(key, "a list with element " + std::to_string(i), DescribeJson(v));
  const std::string where = PathOf(key) + "[" + std::to_string(i) + "]";
  if (!v[i].is_object()) throw InputError(file_, "field '" + where + "': expected an object, found " + DescribeJson(v[i]));
  return JsonReader(v[i], file_, where);
}

}  // namespace phenopod
