#include "phenopod/core/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "phenopod/core/error.h"

namespace phenopod {
namespace fs = std::filesystem;

namespace {

std::string Errno() { return std::strerror(errno); }

fs::path TemporaryNameFor(const fs::path& path) {
  static std::atomic<unsigned> counter{0};
  std::ostringstream name;
  name << path.filename().string() << ".tmp." << ::getpid() << "." << counter++;
  return path.parent_path() / name.str();
}

// fsync the folder so the rename itself survives a crash.
void SyncDirectory(const fs::path& dir) {
  int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

}  // namespace

AtomicOutputFile::AtomicOutputFile(const fs::path& path)
    : path_(path), temporary_(TemporaryNameFor(path)) {
  std::error_code ec;
  if (!path.parent_path().empty()) fs::create_directories(path.parent_path(), ec);
  file_ = std::fopen(temporary_.c_str(), "wb");
  if (file_ == nullptr)
    throw InternalError(temporary_.string() + ": cannot create temporary file: " + Errno());
}

AtomicOutputFile::~AtomicOutputFile() {
  if (file_ != nullptr) std::fclose(file_);
  if (!committed_) {
    std::error_code ec;
    fs::remove(temporary_, ec);
  }
}

void AtomicOutputFile::Write(const void* data, size_t size) {
  if (size != 0 && std::fwrite(data, 1, size, file_) != size)
    throw InternalError(temporary_.string() + ": write failed: " + Errno());
}

void AtomicOutputFile::Commit() {
  if (std::fflush(file_) != 0 || ::fsync(::fileno(file_)) != 0)
    throw InternalError(temporary_.string() + ": flush failed: " + Errno());
  if (std::fclose(file_) != 0) {
    file_ = nullptr;
    throw InternalError(temporary_.string() + ": close failed: " + Errno());
  }
  file_ = nullptr;
  if (std::rename(temporary_.c_str(), path_.c_str()) != 0)
    throw InternalError(path_.string() + ": cannot rename temporary into place: " + Errno());
  committed_ = true;
  SyncDirectory(path_.parent_path());
}

void WriteFileAtomic(const fs::path& path, std::string_view bytes) {
  AtomicOutputFile out(path);
  out.Write(bytes);
  out.Commit();
}

bool IsTemporaryArtefactName(const fs::path& path) {
  return path.filename().string().find(".tmp.") != std::string::npos;
}

std::string ReadFile(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw InputError(path, "file does not exist");
  if (fs::is_directory(path, ec)) throw InputError(path, "is a folder, expected a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "cannot open for reading");
  std::ostringstream s;
  s << in.rdbuf();
  if (in.bad()) throw InputError(path, "read failed");
  return s.str();
}

}  // namespace phenopod
