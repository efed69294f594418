#pragma once
// What every scan writer of the simulator shares: the folder a scan is built in, and PNG output.

#include <filesystem>

#include <opencv2/core.hpp>

namespace phenopod::sim {

// The folder a scan is built in: `<out>.partial-<pid>` beside the target (with `gt/`), renamed
// to `out` by Finish(), removed if Finish() is never reached. So a killed or failed run never
// leaves a complete-looking scan. Refuses an existing `out` unless `replace`.
class ScanFolder {
 public:
  ScanFolder(const std::filesystem::path& out, bool replace);
  ~ScanFolder();
  ScanFolder(const ScanFolder&) = delete;
  ScanFolder& operator=(const ScanFolder&) = delete;
  const std::filesystem::path& path() const { return staging_; }
  const std::filesystem::path& target() const { return out_; }
  std::filesystem::path Finish();

 private:
  std::filesystem::path out_, staging_;
  bool replace_;
  bool finished_ = false;
};

// PNG through memory and the atomic writer, compression level fixed so the bytes are stable.
void WritePng(const std::filesystem::path& path, const cv::Mat& image);

}  // namespace phenopod::sim
