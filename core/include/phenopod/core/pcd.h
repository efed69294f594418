#pragma once
// Organized PCD clouds (ToF frames, ingested RGB-D frames): FORMATS.md's `cloud` captures.
//
// Our own reader, not pcl::PCDReader. Measured against PCL 1.13's reader on hostile files: it
// does reject a truncated body and a corrupt LZF stream, but a binary_compressed header that
// declares a huge uncompressed size makes it allocate that size first (std::bad_alloc, a crash,
// under a 4 GB limit), and its errors go to its own log, not to an exception naming the file
// and offset. This reader checks every size against the file before allocating, decodes LZF
// with bounds checks, and names the file and byte offset in every error. Files written by PCL's
// own writer in all three encodings are read in the tests.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace phenopod {

enum class PcdEncoding { kAscii, kBinary, kBinaryCompressed };

// A PCD cloud keeping its pixel grid: point (row, col) is index row * width + col. Fields are
// converted to double; NaN marks an invalid pixel as in PCL.
struct PcdCloud {
  uint32_t width = 0;
  uint32_t height = 0;
  std::vector<std::string> field_names;
  std::vector<std::vector<double>> fields;  // fields[f][point]

  size_t size() const { return static_cast<size_t>(width) * height; }
  bool organized() const { return height > 1; }
  bool Has(const std::string& name) const;
  const std::vector<double>& Field(const std::string& name) const;  // InternalError if absent
};

struct PcdReadOptions {
  uint64_t max_points = 200'000'000;
  bool require_organized = false;
};

PcdCloud ReadPcd(const std::filesystem::path& path, const PcdReadOptions& options = {});

// Writes every field as float32 (uint8/uint32 types are not needed by any artefact yet).
void WritePcd(const std::filesystem::path& path, const PcdCloud& cloud,
              PcdEncoding encoding = PcdEncoding::kBinary);

}  // namespace phenopod
