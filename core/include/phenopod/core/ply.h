#pragma once
// PLY point clouds and meshes: the artefact format of every stage (FORMATS.md).
//
// Written by hand rather than with PCL's reader because the contract needs a hostile-input
// reader whose every failure names the file and the byte offset or line, and arbitrary named
// scalar columns that survive a round trip. Measured: pcl::PLYReader does reject a truncated
// binary body, but reports it on its own log as "problem parsing header" with no offset, and
// returns fixed point types or PCLPointCloud2 blobs rather than named typed columns.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace phenopod {

enum class PlyType : uint8_t { kInt8, kUInt8, kInt16, kUInt16, kInt32, kUInt32, kFloat32, kFloat64 };

// Canonical PLY spelling ("float", "uchar", ...), which CloudCompare and MeshLab both read.
const char* PlyTypeName(PlyType type);
size_t PlyTypeSize(PlyType type);
// Accepts both the classic ("uchar") and the sized ("uint8") names.
std::optional<PlyType> PlyTypeFromName(const std::string& name);

// One named per-vertex scalar column. Values are held as double, which represents every PLY
// scalar type exactly; the declared type is what the writer uses.
struct PlyColumn {
  std::string name;
  PlyType type = PlyType::kFloat32;
  std::vector<double> values;
};

enum class PlyEncoding { kBinaryLittleEndian, kAscii };

// A vertex table plus optional faces (vertex index lists).
class PlyCloud {
 public:
  size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }

  // Adds a column, or replaces one of the same name. values.size() must equal size(), unless the
  // cloud has no columns yet, in which case it sets size().
  PlyColumn& SetColumn(const std::string& name, PlyType type, std::vector<double> values);
  bool Has(const std::string& name) const;
  const PlyColumn& Column(const std::string& name) const;  // throws InternalError if absent
  PlyColumn& Column(const std::string& name);
  const PlyColumn* Find(const std::string& name) const;
  const std::vector<PlyColumn>& columns() const { return columns_; }
  void RemoveColumn(const std::string& name);

  // Keeps the rows whose keep[i] is true in every column. Only valid without faces.
  void KeepRows(const std::vector<bool>& keep);

  std::vector<std::vector<uint32_t>> faces;
  std::vector<std::string> comments;

 private:
  size_t size_ = 0;
  std::vector<PlyColumn> columns_;
};

// What to do with vertices whose x, y or z is NaN or infinite. There is no silent default:
// every caller says which it wants.
enum class NonFinitePolicy {
  kReject,  // throw InputError naming the first such vertex
  kDrop,    // drop them (only without faces) and report how many in PlyReadReport
};

struct PlyReadOptions {
  NonFinitePolicy non_finite = NonFinitePolicy::kReject;
  // Hard cap on any element count, whatever the file size says (guards allocation).
  uint64_t max_elements = 1'000'000'000;
  // Require x, y and z vertex properties.
  bool require_xyz = true;
  // An empty cloud is an error unless the caller expects one.
  bool allow_empty = false;
};

struct PlyReadReport {
  PlyEncoding encoding = PlyEncoding::kBinaryLittleEndian;
  size_t non_finite_dropped = 0;
};

// Reads binary (little or big endian) or ASCII PLY. Elements other than vertex and face are
// parsed and skipped. Throws InputError("<file>: byte N: reason" or "line N: reason").
PlyCloud ReadPly(const std::filesystem::path& path, const PlyReadOptions& options = {},
                 PlyReadReport* report = nullptr);

// Throws InputError naming the file and the first of `names` that the cloud lacks.
void RequireColumns(const PlyCloud& cloud, const std::filesystem::path& path,
                    const std::vector<std::string>& names);

// Writes atomically (temporary + rename). Faces are written as "list uchar int vertex_indices".
void WritePly(const std::filesystem::path& path, const PlyCloud& cloud,
              PlyEncoding encoding = PlyEncoding::kBinaryLittleEndian);

}  // namespace phenopod
