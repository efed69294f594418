#pragma once
// Errors carry the exit code the executables return, so a library function that fails deep inside
// a stage still ends the process with the documented code (README "Exit codes").

#include <filesystem>
#include <stdexcept>
#include <string>

namespace phenopod {

enum class ExitCode : int {
  kOk = 0,
  kInternal = 1,  // a bug or an environment failure (disk full, missing tool)
  kUsage = 2,     // bad command line or configuration
  kBadInput = 3,  // input data that is missing, incomplete or malformed
};

class Error : public std::runtime_error {
 public:
  Error(ExitCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ExitCode code() const { return code_; }

 private:
  ExitCode code_;
};

// The command line or a config value is wrong: exit 2.
class UsageError : public Error {
 public:
  explicit UsageError(const std::string& message) : Error(ExitCode::kUsage, message) {}
};

// Input data is wrong. The message always starts with the file, so that one line says where.
class InputError : public Error {
 public:
  InputError(const std::filesystem::path& file, const std::string& reason)
      : Error(ExitCode::kBadInput, file.string() + ": " + reason), file_(file) {}
  const std::filesystem::path& file() const { return file_; }

 private:
  std::filesystem::path file_;
};

// Something that should not happen, or the environment failed us: exit 1.
class InternalError : public Error {
 public:
  explicit InternalError(const std::string& message) : Error(ExitCode::kInternal, message) {}
};

}  // namespace phenopod
