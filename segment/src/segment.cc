#include "phenopod/segment/segment.h"

#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/stage.h"

namespace phenopod {

void RunSegment(const SegmentRequest& request) {
  if (request.work.empty()) throw UsageError("--in is required");
  RequireCompleteStage(request.work, "reconstruct");
  const auto cloud_path = request.work / "reconstruct" / "cloud.ply";
  const PlyCloud cloud = ReadPly(cloud_path, {.non_finite = NonFinitePolicy::kReject});
  RequireColumns(cloud, cloud_path, {"nx", "ny", "nz"});
  spdlog::info("{}: {} points", cloud_path.string(), cloud.size());
  throw InternalError("segment: stem/leaf classification is not implemented yet (issue #5); the input cloud is valid");
}

}  // namespace phenopod
