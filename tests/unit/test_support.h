#pragma once
// Helpers every test file needs: a temporary folder that cleans up after itself, and whole-file
// byte reads and writes for building malformed inputs.

#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <new>
#include <typeinfo>
#include <vector>
#include <iterator>
#include <stdexcept>
#include <string>

#include "phenopod/core/error.h"

namespace phenopod::test {

// A fresh folder under the system temp folder, removed with everything in it on destruction.
class TempDir {
 public:
  TempDir() {
    std::string pattern = (std::filesystem::temp_directory_path() / "phenopod-test-XXXXXX").string();
    if (::mkdtemp(pattern.data()) == nullptr) throw std::runtime_error("mkdtemp failed");
    path_ = pattern;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

inline void WriteBytes(const std::filesystem::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(out.good()) << path;
}

inline std::string ReadBytes(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// A fresh folder, for tests that manage its lifetime themselves (fixtures with SetUp/TearDown).
inline std::filesystem::path MakeTempDir() {
  std::string pattern = (std::filesystem::temp_directory_path() / "phenopod-test-XXXXXX").string();
  if (::mkdtemp(pattern.data()) == nullptr) throw std::runtime_error("mkdtemp failed");
  return pattern;
}

// A fixture owning a fresh folder per test.
class TempDirTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = MakeTempDir(); }
  void TearDown() override {
    std::error_code ignored;
    std::filesystem::remove_all(dir_, ignored);
  }
  std::filesystem::path Path(const std::string& name) const { return dir_ / name; }

  std::filesystem::path dir_;
};

// Writes text, creating the parent folders.
inline void WriteText(const std::filesystem::path& path, const std::string& text) {
  std::filesystem::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary);
  out << text;
}

// Passes when `read` throws an InputError for `path` (exit code 3) whose message starts with the
// file and contains every one of `reasons`.
inline ::testing::AssertionResult FailsWithInputError(const std::function<void()>& read,
                                                      const std::filesystem::path& path,
                                                      const std::vector<std::string>& reasons) {
  try {
    read();
  } catch (const InputError& e) {
    const std::string message = e.what();
    if (e.file() != path) return ::testing::AssertionFailure() << "InputError names " << e.file() << ": " << message;
    if (e.code() != ExitCode::kBadInput) return ::testing::AssertionFailure() << "wrong exit code: " << message;
    if (message.rfind(path.string() + ": ", 0) != 0)
      return ::testing::AssertionFailure() << "message does not start with the file: " << message;
    for (const auto& reason : reasons)
      if (message.find(reason) == std::string::npos)
        return ::testing::AssertionFailure() << "message lacks '" << reason << "': " << message;
    return ::testing::AssertionSuccess() << message;
  } catch (const std::exception& e) {
    return ::testing::AssertionFailure() << "expected InputError, got " << typeid(e).name() << ": " << e.what();
  }
  return ::testing::AssertionFailure() << "expected InputError, the reader returned";
}

// Room for the reader's own allocations (the file, the header, the exception) on top of what
// the process already maps. A reader that allocates for a declared size before checking it
// against the file needs gigabytes and gets std::bad_alloc instead.
constexpr uint64_t kAddressSpaceHeadroom = 512ull << 20;

// Runs `read` with the address space capped at its current size plus kAddressSpaceHeadroom and
// exits 3 on InputError, 4 on std::bad_alloc, 5 on any other exception and 0 on success. Only
// ever called inside EXPECT_EXIT, i.e. in a child process, which re-ran the test's SetUp and
// never reaches TearDown: it removes its own folder `dir` before exiting.
[[noreturn]] inline void ReadUnderAddressSpaceCap(const std::function<void()>& read,
                                                  const std::filesystem::path& dir) {
  std::ifstream statm("/proc/self/statm");
  uint64_t pages = 0;
  statm >> pages;
  const uint64_t limit = pages * static_cast<uint64_t>(::sysconf(_SC_PAGESIZE)) + kAddressSpaceHeadroom;
  const rlimit cap{limit, limit};
  int code = 0;
  if (::setrlimit(RLIMIT_AS, &cap) != 0) {
    code = 6;
  } else {
    try {
      read();
    } catch (const InputError&) {
      code = 3;
    } catch (const std::bad_alloc&) {
      code = 4;
    } catch (...) {
      code = 5;
    }
  }
  std::error_code ignored;
  std::filesystem::remove_all(dir, ignored);
  std::_Exit(code);
}

}  // namespace phenopod::test
