#pragma once
// Atomic artefact writing: write a temporary file in the destination folder, flush and fsync it,
// then rename it over the destination. A reader therefore sees the old file, or the complete new
// one, never a half-written one. Temporary names contain ".tmp." so that no reader mistakes them
// for artefacts (see IsTemporaryArtefactName).

#include <cstdio>
#include <filesystem>
#include <string>
#include <string_view>

namespace phenopod {

// Writes bytes to path atomically. Throws InternalError on any I/O failure; the destination is
// then left untouched and the temporary file is removed.
void WriteFileAtomic(const std::filesystem::path& path, std::string_view bytes);

// An atomic file written by a streaming writer (for large binary PLY bodies). Write through
// stream(), then Commit(). If Commit() is never reached, the destructor deletes the temporary.
class AtomicOutputFile {
 public:
  explicit AtomicOutputFile(const std::filesystem::path& path);
  ~AtomicOutputFile();
  AtomicOutputFile(const AtomicOutputFile&) = delete;
  AtomicOutputFile& operator=(const AtomicOutputFile&) = delete;

  std::FILE* file() { return file_; }
  const std::filesystem::path& temporary_path() const { return temporary_; }
  // Writes bytes, throwing InternalError on failure.
  void Write(const void* data, size_t size);
  void Write(std::string_view bytes) { Write(bytes.data(), bytes.size()); }
  // Flushes, fsyncs and renames. After this the destination holds the complete file.
  void Commit();

 private:
  std::filesystem::path path_;
  std::filesystem::path temporary_;
  std::FILE* file_ = nullptr;
  bool committed_ = false;
};

// True for names made by AtomicOutputFile, such as "cloud.ply.tmp.1234.0".
bool IsTemporaryArtefactName(const std::filesystem::path& path);

// Reads a whole file. Throws InputError naming the file when it cannot be opened or read.
std::string ReadFile(const std::filesystem::path& path);

}  // namespace phenopod
