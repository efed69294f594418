#include "phenopod/simulate/scan_writer.h"

#include "phenopod/simulate/scan_folder.h"

#include <unistd.h>

#include <Eigen/Geometry>
#include <chrono>
#include <cmath>
#include <opencv2/imgcodecs.hpp>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/geometry.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/parallel.h"
#include "phenopod/core/ply.h"
#include "phenopod/simulate/random.h"
#include "phenopod/simulate/render.h"
#include "phenopod/simulate/scene.h"
#include "phenopod/simulate/sensors.h"

namespace phenopod::sim {
namespace fs = std::filesystem;

namespace {

constexpr double kWorkspaceMarginM = 0.05;

Json Matrix(const Eigen::Matrix4d& m) { return RowMajorFromMatrix(m); }

Json RigJson(const std::vector<RigCamera>& cameras, bool calibrated) {
  Json list = Json::array();
  for (const auto& c : cameras) {
    Json j = {{"name", c.name}, {"model", CameraModelName(c.model)}, {"width", c.width}, {"height", c.height}};
    if (calibrated && c.params) j["params"] = *c.params;
    if (calibrated && c.pod_from_camera) j["pod_from_camera"] = Matrix(*c.pod_from_camera);
    list.push_back(j);
  }
  return {{"format", "phenopod.rig"}, {"version", 1}, {"cameras", list}};
}

Json ScanHeader(const ScanIdentity& id, const std::string& environment, const std::string& kind) {
  return {{"format", "phenopod.scan"}, {"version", 1}, {"scan_id", id.scan_id}, {"plot", id.plot},
          {"plant", id.plant}, {"date", id.date}, {"crop", "sorghum"}, {"environment", environment},
          {"kind", kind}};
}


Json CameraTruth(const std::string& capture, const std::string& camera, const std::string& image,
                 const RigCamera& rig_camera, const Eigen::Matrix4d& world_from_camera) {
  return {{"capture", capture}, {"camera", camera}, {"image", image},
          {"model", CameraModelName(rig_camera.model)}, {"width", rig_camera.width},
          {"height", rig_camera.height}, {"params", *rig_camera.params},
          {"world_from_camera", Matrix(world_from_camera)}};
}

void WriteTruth(const fs::path& folder, const ScanIdentity& id, uint64_t seed, const Plant& plant,
                const Mesh& scene, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi,
                const SimulateOptions& o, const Json& cameras, SimulatedScanSummary* summary) {
  Json truth = plant.TruthJson();
  truth["format"] = "phenopod.gt_plant";
  truth["version"] = 1;
  truth["scan_id"] = id.scan_id;
  truth["seed"] = seed;
  truth["preset"] = id.preset;
  WriteJsonAtomic(folder / "gt" / "plant.json", truth);
  WriteJsonAtomic(folder / "gt" / "cameras.json",
                  {{"format", "phenopod.gt_cameras"}, {"version", 1}, {"images", cameras}});
  const PlyCloud points = SampleSurface(scene, o.gt_point_spacing_m, seed ^ 0x5eedULL, lo, hi);
  WritePly(folder / "gt" / "points.ply", points);
  summary->gt_points = static_cast<int>(points.size());
  summary->plant_height_m = plant.plant_height_m;
  summary->phytomers = static_cast<int>(plant.leaves.size());
}

// The workspace: the scanned plant's bounding box with a margin, from the ground up.
void PlantBox(const Plant& plant, Eigen::Vector3d* lo, Eigen::Vector3d* hi) {
  *lo = Eigen::Vector3d::Constant(1e9);
  *hi = Eigen::Vector3d::Constant(-1e9);
  for (const auto& p : plant.mesh.positions) {
    *lo = lo->cwiseMin(p.cast<double>());
    *hi = hi->cwiseMax(p.cast<double>());
  }
  *lo -= Eigen::Vector3d::Constant(kWorkspaceMarginM);
  *hi += Eigen::Vector3d::Constant(kWorkspaceMarginM);
  lo->z() = std::min(lo->z(), -0.01);
}

Json WorkspaceJson(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  auto round = [](double v) { return std::round(v * 1000.0) / 1000.0; };
  return {{"min", {round(lo.x()), round(lo.y()), round(lo.z())}},
          {"max", {round(hi.x()), round(hi.y()), round(hi.z())}}};
}

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

uint64_t CampaignSeed(uint64_t campaign_seed, int plot, int plant) {
  Rng rng(campaign_seed * 1000003ULL + static_cast<uint64_t>(plot) * 1009ULL + static_cast<uint64_t>(plant));
  return rng.Next() >> 16;  // keep it small enough to print and type
}

SimulatedScanSummary WritePodScan(const SimulateOptions& o, uint64_t seed, int heights,
                                  const ScanIdentity& id, const fs::path& out, bool replace) {
  if (heights < 1) throw UsageError("--heights must be at least 1, got " + std::to_string(heights));
  ScanFolder folder(out, replace);
  SimulatedScanSummary summary;
  const FieldScene scene = BuildFieldScene(o, seed);
  Rng rng(seed ^ 0x706f64ULL);  // "pod"
  const double distance = rng.Uniform(o.pod.plant_distance_m.min, o.pod.plant_distance_m.max);
  const std::vector<RigCamera> rig = PodRig(o.pod);
  RenderSettings settings;
  settings.supersample = o.supersample;
  settings.appearance.seed = static_cast<uint32_t>(seed);
  Rng sun = rng.Fork(7);
  const double sun_azimuth = sun.Uniform(0, 6.283185307179586), sun_elevation = sun.Uniform(0.6, 1.2);
  settings.light.direction_to_light = Eigen::Vector3f(std::cos(sun_azimuth) * std::cos(sun_elevation),
                                                      std::sin(sun_azimuth) * std::cos(sun_elevation),
                                                      std::sin(sun_elevation));

  Json captures = Json::array(), cameras_truth = Json::array();
  const auto start = std::chrono::steady_clock::now();
  Progress progress("rendering pod images", static_cast<size_t>(heights) * rig.size());
  for (int h = 0; h < heights; ++h) {
    const std::string capture = "h" + std::string(h < 10 ? "0" : "") + std::to_string(h);
    const double height = o.pod.first_height_m + h * o.pod.height_step_m;
    const Eigen::Matrix4d world_from_pod = WorldFromPod(distance, height);
    Rng height_rng = rng.Fork(100 + static_cast<uint64_t>(h));
    const double gain = 1.0 + o.pod.exposure_jitter * (2 * height_rng.Uniform() - 1);
    Mesh mesh = o.pod.wind_deg > 0 ? WithWind(scene.plant, o.pod.wind_deg, height_rng) : scene.plant.mesh;
    mesh.Append(scene.surroundings);
    std::vector<cv::Mat> images(rig.size()), labels(rig.size());
    // Cameras render in parallel; each image's noise has its own stream, so the bytes do not
    // depend on the thread count.
    ParallelFor(static_cast<int>(rig.size()), [&](int c) {
      const Eigen::Matrix4d world_from_camera = world_from_pod * *rig[c].pod_from_camera;
      const RenderResult render = Render(mesh, IntrinsicsOf(rig[c]), world_from_camera, settings);
      Rng noise = height_rng.Fork(1000 + static_cast<uint64_t>(c));
      images[c] = PodImage(render, gain, o.pod, noise);
      labels[c] = render.label;
      progress.Tick();
    });
    Json images_json = Json::object();
    for (size_t c = 0; c < rig.size(); ++c) {
      const std::string image = "images/" + capture + "/" + rig[c].name + ".png";
      WritePng(folder.path() / image, images[c]);
      WritePng(folder.path() / "gt" / (capture + "." + rig[c].name + ".labels.png"), labels[c]);
      images_json[rig[c].name] = image;
      cameras_truth.push_back(CameraTruth(capture, rig[c].name, "../" + image, rig[c], world_from_pod * *rig[c].pod_from_camera));
      ++summary.images;
    }
    captures.push_back({{"id", capture}, {"arm_height_m", height}, {"world_from_pod", Matrix(world_from_pod)},
                        {"images", images_json}});
  }
  progress.Finish();
  summary.render_seconds = Seconds(start);

  Eigen::Vector3d lo, hi;
  PlantBox(scene.plant, &lo, &hi);
  Json scan = ScanHeader(id, "field", "pod");
  scan["rig"] = "rig.json";
  scan["captures"] = captures;
  scan["workspace"] = WorkspaceJson(lo, hi);
  WriteJsonAtomic(folder.path() / "rig.json", RigJson(rig, true));
  WriteJsonAtomic(folder.path() / "scan.json", scan);
  // Variants for the uncalibrated paths of reconstruct: no rig calibration, and no arm poses.
  WriteJsonAtomic(folder.path() / "rig_uncalibrated.json", RigJson(rig, false));
  Json uncalibrated = scan;
  uncalibrated["rig"] = "rig_uncalibrated.json";
  WriteJsonAtomic(folder.path() / "scan_uncalibrated.json", uncalibrated);
  Json unposed = scan;
  for (auto& c : unposed["captures"]) c.erase("world_from_pod");
  WriteJsonAtomic(folder.path() / "scan_unposed.json", unposed);

  Mesh everything = scene.plant.mesh;
  everything.Append(scene.surroundings);
  WriteTruth(folder.path(), id, seed, scene.plant, everything, lo, hi, o, cameras_truth, &summary);
  summary.folder = folder.Finish();
  return summary;
}

SimulatedScanSummary WriteTurntableScan(const SimulateOptions& o, uint64_t seed, const ScanIdentity& id,
                                        const fs::path& out, bool replace) {
  ScanFolder folder(out, replace);
  SimulatedScanSummary summary;
  const GreenhouseScene scene = BuildGreenhouseScene(o, seed);
  RigCamera camera = TurntableCamera(o.turntable);
  // A turntable rig's frame is the turntable's: z along its axis, origin on the axis at the
  // plant's ground level. The calibration gives the camera's pose in it at angle 0.
  camera.pod_from_camera = TurntableWorldFromCamera(o.turntable, 0.0);
  const CameraIntrinsics intrinsics = IntrinsicsOf(camera);
  RenderSettings settings;
  settings.supersample = o.supersample;
  settings.appearance.seed = static_cast<uint32_t>(seed);
  settings.background_top = settings.background_bottom = Eigen::Vector3f(0.35f, 0.36f, 0.38f);
  Rng rng(seed ^ 0x7475726eULL);  // "turn"
  const int frames = static_cast<int>(std::floor(360.0 / o.turntable.step_deg + 1e-9));
  Mesh plant_frame = scene.plant.mesh;
  plant_frame.Append(scene.rotating);
  Json captures = Json::array(), cameras_truth = Json::array();
  const auto start = std::chrono::steady_clock::now();
  std::vector<cv::Mat> colours(frames), depths(frames), labels(frames);
  std::vector<Eigen::Matrix4d> poses(frames);
  // The table stops a little off its nominal angle, as real ones do; scan.json gets the nominal
  // angle, gt/cameras.json the true pose, and reconstruct's ICP has to find the difference.
  std::vector<double> true_degrees(frames);
  Rng jitter = rng.Fork(5);
  for (int f = 0; f < frames; ++f)
    true_degrees[f] = f * o.turntable.step_deg + (f == 0 ? 0.0 : jitter.Normal(0, o.turntable.angle_jitter_deg));
  Progress progress("rendering turntable frames", static_cast<size_t>(frames));
  ParallelFor(frames, [&](int f) {
    const double degrees = true_degrees[f];
    // Render in the plant's frame: the room (bench, backdrop, lamp) turns the other way.
    Mesh mesh = plant_frame;
    mesh.Append(RotatedAboutZ(scene.fixed, -degrees));
    RenderSettings frame_settings = settings;
    const Eigen::Vector3f lamp(0.4f, -0.8f, 1.2f);  // room frame, above and beside the camera
    frame_settings.light.point_light = true;
    frame_settings.light.position =
        Eigen::AngleAxisf(static_cast<float>(-degrees * M_PI / 180.0), Eigen::Vector3f::UnitZ()) * lamp;
    frame_settings.light.reference_distance = 1.2f;
    poses[f] = TurntableWorldFromCamera(o.turntable, degrees);
    const RenderResult render = Render(mesh, intrinsics, poses[f], frame_settings);
    Rng noise = rng.Fork(1000 + static_cast<uint64_t>(f));
    colours[f] = ColourImage(render, o.turntable.noise_sigma_dn, noise);
    depths[f] = KinectDepth(render, o.turntable, intrinsics, noise);
    labels[f] = render.label;
    progress.Tick();
  });
  progress.Finish();
  summary.render_seconds = Seconds(start);
  for (int f = 0; f < frames; ++f) {
    const int degrees = static_cast<int>(std::lround(f * o.turntable.step_deg));
    char name[16];
    std::snprintf(name, sizeof name, "t%03d", degrees);
    const std::string colour = std::string("color/") + name + ".png", depth = std::string("depth/") + name + ".png";
    WritePng(folder.path() / colour, colours[f]);
    WritePng(folder.path() / depth, depths[f]);
    WritePng(folder.path() / "gt" / (std::string(name) + ".labels.png"), labels[f]);
    captures.push_back({{"id", name}, {"turntable_deg", f * o.turntable.step_deg}, {"color", colour},
                        {"depth", depth}, {"depth_scale", 0.001}});
    cameras_truth.push_back(CameraTruth(name, camera.name, "../" + colour, camera, poses[f]));
    summary.images += 2;
  }
  Eigen::Vector3d lo, hi;
  PlantBox(scene.plant, &lo, &hi);
  Json scan = ScanHeader(id, "greenhouse", "turntable");
  scan["rig"] = "rig.json";
  scan["captures"] = captures;
  scan["workspace"] = WorkspaceJson(lo, hi);
  WriteJsonAtomic(folder.path() / "rig.json", RigJson({camera}, true));
  WriteJsonAtomic(folder.path() / "scan.json", scan);
  Mesh everything = plant_frame;
  everything.Append(scene.fixed);
  WriteTruth(folder.path(), id, seed, scene.plant, everything, lo, hi, o, cameras_truth, &summary);
  summary.folder = folder.Finish();
  return summary;
}

}  // namespace phenopod::sim
