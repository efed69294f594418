#include "phenopod/simulate/scan_folder.h"

#include <unistd.h>

#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"

namespace phenopod::sim {
namespace fs = std::filesystem;

ScanFolder::ScanFolder(const fs::path& out, bool replace) : out_(fs::absolute(out)), replace_(replace) {
  std::error_code ec;
  if (fs::exists(out_, ec) && !replace_)
    throw UsageError(out_.string() + " already exists; pass --force to replace it");
  staging_ = out_.parent_path() / (out_.filename().string() + ".partial-" + std::to_string(::getpid()));
  fs::remove_all(staging_, ec);
  fs::create_directories(staging_ / "gt");
}

ScanFolder::~ScanFolder() {
  std::error_code ec;
  if (!finished_) fs::remove_all(staging_, ec);
}

fs::path ScanFolder::Finish() {
  std::error_code ec;
  if (replace_) fs::remove_all(out_, ec);
  fs::rename(staging_, out_, ec);
  if (ec) throw InternalError(out_.string() + ": cannot move the finished scan into place: " + ec.message());
  finished_ = true;
  return out_;
}

void WritePng(const fs::path& path, const cv::Mat& image) {
  std::vector<uchar> bytes;
  if (!cv::imencode(".png", image, bytes, {cv::IMWRITE_PNG_COMPRESSION, 6}))
    throw InternalError(path.string() + ": PNG encoding failed");
  fs::create_directories(path.parent_path());
  WriteFileAtomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace phenopod::sim
