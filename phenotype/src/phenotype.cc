#include "phenopod/phenotype/phenotype.h"

#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/stage.h"

namespace phenopod {

void RunPhenotype(const PhenotypeRequest& request) {
  if (request.work.empty()) throw UsageError("--in is required");
  RequireCompleteStage(request.work, "segment");
  const auto labels_path = request.work / "segment" / "labels.ply";
  const PlyCloud cloud = ReadPly(labels_path, {.non_finite = NonFinitePolicy::kReject});
  RequireColumns(cloud, labels_path, {"label", "prob_stem"});
  spdlog::info("{}: {} points", labels_path.string(), cloud.size());
  throw InternalError("phenotype: stem, node and leaf traits are not implemented yet (issue #6); the input cloud is valid");
}

}  // namespace phenopod
