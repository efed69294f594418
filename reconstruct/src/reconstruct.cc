#include "phenopod/reconstruct/reconstruct.h"

#include <Eigen/Geometry>
#include <chrono>
#include <sstream>

#include "phenopod/core/colmap_tool.h"
#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/stage.h"
#include "phenopod/reconstruct/colmap_model.h"
#include "phenopod/reconstruct/sgbm_baseline.h"

namespace phenopod {
namespace fs = std::filesystem;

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

namespace {

// The refined frame poses as a COLMAP sparse model (no 3-D points): one camera, one image per
// frame, so COLMAP's tools can open the turntable result like any other.
SparseModel TurntableSparseModel(const Scan& scan, const TurntableResult& result) {
  SparseModel model;
  const RigCamera& rig_camera = scan.rig->cameras.front();
  model.cameras[1] = SparseCamera{1, IntrinsicsOf(rig_camera)};
  for (size_t k = 0; k < scan.captures.size(); ++k) {
    if (!result.frames[k].registered) continue;
    SparseImage image;
    image.image_id = static_cast<int>(k) + 1;
    image.camera_id = 1;
    image.name = fs::relative(scan.captures[k].color, scan.folder).generic_string();
    image.SetWorldFromCamera(result.world_from_camera[k]);
    model.images[image.image_id] = image;
  }
  return model;
}

void RunTurntable(const Scan& scan, StageRun& run, const ReconstructOptions& options) {
  const TurntableResult result = FuseTurntable(scan, options.turntable);
  WritePly(run.Output("cloud.ply"), result.cloud);
  WriteSparseModelText(run.Output("sparse"), TurntableSparseModel(scan, result));
  spdlog::info("turntable: fused {} points from {} frames", result.cloud.size(), scan.captures.size());
  run.Complete(result.Figures());
}

void RunIngest(const Scan& scan, StageRun& run, const ReconstructOptions& options) {
  Json frames = Json::array();
  for (const auto& capture : scan.captures) {
    const PcdCloud cloud = scan.kind == ScanKind::kTof ? IngestTofFrame(capture, options.ingest)
                                                       : IngestRgbdFrame(capture, scan, options.ingest);
    const auto& valid = cloud.Field("valid");
    const size_t count = static_cast<size_t>(std::count(valid.begin(), valid.end(), 1.0));
    WritePcd(run.Output("frames/" + capture.id + ".pcd"), cloud, PcdEncoding::kBinary);
    frames.push_back({{"capture", capture.id}, {"width", cloud.width}, {"height", cloud.height}, {"valid_pixels", count}});
  }
  run.Complete({{"method", std::string(ScanKindName(scan.kind)) + "_ingest"}, {"frames", frames}});
}

}  // namespace

void RunReconstruct(const ReconstructRequest& request) {
  if (request.scan.empty()) throw UsageError("--scan is required");
  if (request.work.empty()) throw UsageError("--out is required");
  const Scan scan = LoadScan(request.scan);
  spdlog::info("{}", DescribeScan(scan));

  StageSpec spec;
  spec.name = "reconstruct";
  spec.out_dir = request.work / "reconstruct";
  spec.inputs = scan.ReferencedFiles();
  spec.config = OptionsJson(request.options);
  spec.command_line = request.command_line;
  spec.force = request.force;
  switch (scan.kind) {
    case ScanKind::kPod:
      // Fail before touching WORK, so nothing there looks complete.
      CheckPodScan(scan);
      RequireColmap(request.options.colmap_binary);
      spec.outputs = {"cloud.ply", "sparse/cameras.txt", "sparse/images.txt", "sparse/points3D.txt"};
      break;
    case ScanKind::kStemVideo:
      throw UsageError("stem_video scans are not reconstructed; run `phenotype stem-width --scan " + request.scan.string() + "`");
    case ScanKind::kTurntable:
      spec.outputs = {"cloud.ply", "sparse/cameras.txt", "sparse/images.txt", "sparse/points3D.txt"};
      break;
    case ScanKind::kTof:
    case ScanKind::kRgbd:
      for (const auto& c : scan.captures) spec.outputs.push_back("frames/" + c.id + ".pcd");
      break;
  }
  StageRun run(spec);
  if (!run.Prepare()) return;
  if (scan.kind == ScanKind::kPod) RunPod(scan, run, request.options.pod, request.options.colmap_binary);
  else if (scan.kind == ScanKind::kTurntable) RunTurntable(scan, run, request.options);
  else RunIngest(scan, run, request.options);
}

void RunSgbmBaseline(const ReconstructRequest& request) {
  if (request.scan.empty()) throw UsageError("--scan is required");
  if (request.work.empty()) throw UsageError("--out is required");
  const Scan scan = LoadScan(request.scan);
  if (scan.kind != ScanKind::kPod) throw UsageError("the SGBM baseline is for pod scans; " + scan.file.string() + " is " + ScanKindName(scan.kind));
  CheckPodScan(scan);
  if (!scan.rig->calibrated())
    throw InputError(scan.rig->file, "the SGBM baseline rectifies a calibrated stereo pair; this rig lacks params or pod_from_camera");
  StageSpec spec;
  spec.name = "reconstruct";
  spec.out_dir = request.work / "reconstruct";
  spec.inputs = scan.ReferencedFiles();
  spec.config = OptionsJson(request.options);
  spec.config["sgbm_baseline"] = true;  // never mistaken for the real method's output
  spec.command_line = request.command_line;
  spec.force = request.force;
  spec.outputs = {"cloud.ply"};
  StageRun run(spec);
  if (!run.Prepare()) return;
  const auto start = std::chrono::steady_clock::now();
  SgbmOptions options;
  options.fusion = request.options.pod.fusion;
  FusionReport report;
  const PlyCloud cloud = SgbmBaseline(scan, options, &report);
  if (cloud.empty()) throw InputError(scan.file, "StereoSGBM gave no points inside the workspace");
  WritePly(run.Output("cloud.ply"), cloud);
  run.Complete({{"method", "sgbm_baseline"}, {"pair", {options.left, options.right}}, {"points", cloud.size()},
                {"seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()}});
}

}  // namespace phenopod
