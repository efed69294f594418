#include "phenopod/reconstruct/reconstruct.h"

#include <sstream>

#include "phenopod/core/colmap_tool.h"
#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"

namespace phenopod {

std::string DescribeScan(const Scan& scan) {
  std::ostringstream s;
  s << scan.scan_id << ": kind " << ScanKindName(scan.kind) << ", "
    << EnvironmentName(scan.environment) << ", " << scan.captures.size() << " capture(s)";
  if (scan.rig) {
    s << ", rig of " << scan.rig->cameras.size() << " camera(s), "
      << (scan.rig->calibrated() ? "calibrated" : "uncalibrated");
  }
  if (scan.kind == ScanKind::kPod) {
    size_t images = 0, posed = 0;
    for (const auto& c : scan.captures) {
      images += c.images.size();
      posed += c.world_from_pod ? 1 : 0;
    }
    s << ", " << images << " image(s), " << posed << "/" << scan.captures.size()
      << " capture(s) with world_from_pod";
  }
  return s.str();
}

void RunReconstruct(const ReconstructRequest& request) {
  if (request.scan.empty()) throw UsageError("--scan is required");
  if (request.work.empty()) throw UsageError("--out is required");
  const Scan scan = LoadScan(request.scan);
  spdlog::info("{}", DescribeScan(scan));
  if (scan.kind == ScanKind::kPod) RequireColmap(request.options.colmap_binary);
  // No method is wired in yet: fail before touching WORK, so nothing there looks complete.
  throw InternalError(std::string("reconstruct: the ") + ScanKindName(scan.kind) +
                      " method is not implemented yet (issue #4); the scan itself is valid");
}

}  // namespace phenopod
