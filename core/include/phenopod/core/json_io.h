#pragma once
// JSON artefacts: every file carries "format" and "version" (FORMATS.md). Readers refuse any
// other, naming the file, what they expected and what they found.

#include <filesystem>
#include <optional>
#include <string>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

namespace phenopod {

using Json = nlohmann::json;

// Parses a JSON file. Throws InputError with the file and the parser's position on bad syntax.
Json ReadJsonFile(const std::filesystem::path& path);

// Parses a JSON file and checks its "format" and "version".
Json ReadJsonArtefact(const std::filesystem::path& path, const std::string& format, int version);

// Checks "format"/"version" of an already-parsed document.
void CheckFormatVersion(const Json& doc, const std::filesystem::path& path,
                        const std::string& format, int version);

// Writes a JSON document atomically, pretty-printed with a trailing newline.
void WriteJsonAtomic(const std::filesystem::path& path, const Json& doc);

// Typed field access that names the file and the JSON path in every failure. `where` is the
// dotted path of `object` inside the document, e.g. "captures[2]".
class JsonReader {
 public:
  JsonReader(const Json& object, std::filesystem::path file, std::string where = "");

  bool Has(const std::string& key) const;
  const Json& Raw(const std::string& key) const;  // required, any type
  std::string String(const std::string& key) const;
  std::optional<std::string> OptionalString(const std::string& key) const;
  double Number(const std::string& key) const;  // finite
  std::optional<double> OptionalNumber(const std::string& key) const;
  int Integer(const std::string& key) const;
  // A 4x4 matrix of 16 row-major numbers that is rigid (rotation + translation).
  Eigen::Matrix4d RigidTransform(const std::string& key) const;
  std::optional<Eigen::Matrix4d> OptionalRigidTransform(const std::string& key) const;
  // A list of numbers, with an expected count (or any count when expected < 0).
  std::vector<double> Numbers(const std::string& key, int expected = -1) const;
  JsonReader Object(const std::string& key) const;
  // Reader of array element i of `key`.
  JsonReader Element(const std::string& key, size_t i) const;
  size_t ArraySize(const std::string& key) const;

  // The dotted path of a key, e.g. "captures[2].images.cam00".
  std::string PathOf(const std::string& key) const;
  [[noreturn]] void Fail(const std::string& key, const std::string& expected,
                         const std::string& found) const;
  const std::filesystem::path& file() const { return file_; }
  const Json& json() const { return object_; }

 private:
  const Json& object_;
  std::filesystem::path file_;
  std::string where_;
};

// A short description of a JSON value for messages: `"abc"`, `12`, `an object`, ...
std::string DescribeJson(const Json& value);

}  // namespace phenopod
