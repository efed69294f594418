#include "phenopod/reconstruct/pod.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "phenopod/core/camera_model.h"
#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/parallel.h"
#include "phenopod/core/ply.h"
#include "phenopod/reconstruct/metric_alignment.h"

namespace phenopod {
namespace fs = std::filesystem;

void PodOptions::Declare(OptionSet& s) {
  sfm.Declare(s);
  s.Add("pod.max_image_size", &max_image_size, "depth maps are computed at this longer image side, px (images are undistorted and scaled down)", InRange(64, 8192));
  s.Add("pod.max_image_scale", &max_image_scale, "depth maps are computed at most at this fraction of the camera's image size (the smaller of this and max_image_size applies)", InRange(0.05, 1.0));
  s.Add("pod.depth_cameras", &depth_cameras, "rig cameras that get a depth map, comma-separated, or 'all'", NonEmpty());
  s.Add("pod.sources", &sources, "source views per depth map (sharing >= 10 sparse points; ranked by triangulation angle)", InRange(1, 32));
  s.Add("pod.source_angle_deg", &source_angle_deg, "source views whose triangulation angle at the reference's median sparse depth is nearest to this come first, deg", InRange(0.0, 45.0));
  mvs.Declare(s);
  fusion.Declare(s);
}

void PodOptions::Check() const {
  CheckDeclared(*this);
  sfm.Check();
  mvs.Check();
  fusion.Check();
}

namespace {

// Nothing nearer than this to a pod camera can be in focus or matched.
constexpr double kMinSearchDepth = 0.03;

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;
// Source views: the largest angle between the optical axes of reference and source.
constexpr double kMaxAxisAngleDeg = 60.0;

// The median depth of an image's sparse points, rounded to 5 cm so that COLMAP's run-to-run
// variation of the points (a few mm) does not change the ranking of the sources; 0.5 m without
// points. (Candidate angles differ by >= 0.5 deg on the pod rig, so 2.5 cm of rounding keeps
// the order that was measured.)
double TypicalDepth(const SparseModel& model, int image_id, const Eigen::Matrix4d& world_from_camera) {
  const Eigen::Matrix4d camera_from_world = world_from_camera.inverse();
  std::vector<double> depths;
  const auto it = model.images.find(image_id);
  if (it != model.images.end())
    for (int64_t id : it->second.point3d_ids) {
      if (id < 0 || !model.points.count(id)) continue;
      const double z = (camera_from_world.topLeftCorner<3, 3>() * model.points.at(id).xyz + camera_from_world.topRightCorner<3, 1>()).z();
      if (z > 0) depths.push_back(z);
    }
  if (depths.empty()) return 0.5;
  std::nth_element(depths.begin(), depths.begin() + depths.size() / 2, depths.end());
  return std::max(0.05, std::round(depths[depths.size() / 2] * 20.0) / 20.0);
}

double Since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

fs::path CommonFolder(const std::vector<fs::path>& files) {
  fs::path common = files.front().parent_path();
  for (const auto& f : files) {
    while (!common.empty()) {
      const auto rel = fs::relative(f, common);
      if (!rel.empty() && *rel.begin() != "..") break;
      common = common.parent_path();
    }
  }
  return common;
}

std::set<std::string> CameraList(const std::string& text) {
  std::set<std::string> out;
  std::stringstream s(text);
  for (std::string item; std::getline(s, item, ',');) {
    item.erase(0, item.find_first_not_of(" \t"));
    item.erase(item.find_last_not_of(" \t") + 1);
    if (!item.empty()) out.insert(item);
  }
  return out;
}

// The image undistorted to PINHOLE at `scale`, grey float. The source is low-passed first when
// scaling down, so the bilinear remap does not alias.
MvsView Undistort(const cv::Mat& grey8, const CameraIntrinsics& camera, double scale) {
  cv::Mat source;
  grey8.convertTo(source, CV_32F);
  if (scale < 0.99) {
    const double sigma = 0.5 * std::sqrt(1.0 / (scale * scale) - 1.0);
    cv::GaussianBlur(source, source, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
  }
  MvsView v;
  const int w = static_cast<int>(std::lround(camera.width * scale)), h = static_cast<int>(std::lround(camera.height * scale));
  v.fx = camera.fx() * scale;
  v.fy = camera.fy() * scale;
  v.cx = camera.cx() * scale;
  v.cy = camera.cy() * scale;
  cv::Mat map_x(h, w, CV_32F), map_y(h, w, CV_32F);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const Eigen::Vector2d normalized((x + 0.5 - v.cx) / v.fx, (y + 0.5 - v.cy) / v.fy);
      const Eigen::Vector2d d = Distort(camera, normalized);
      // COLMAP pixel centres are at +0.5, OpenCV's at integers.
      map_x.at<float>(y, x) = static_cast<float>(camera.fx() * d.x() + camera.cx() - 0.5);
      map_y.at<float>(y, x) = static_cast<float>(camera.fy() * d.y() + camera.cy() - 0.5);
    }
  }
  cv::remap(source, v.grey, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  return v;
}

}  // namespace

void CheckPodScan(const Scan& scan) {
  const bool calibrated = scan.rig->calibrated();
  if (!calibrated) {
    // Known before any work: without a rig baseline and without arm motion nothing can make the
    // mapper's reconstruction metric (metric_alignment.h).
    const bool baseline = std::count_if(scan.rig->cameras.begin(), scan.rig->cameras.end(),
                                        [](const RigCamera& c) { return c.pod_from_camera.has_value(); }) >= 2;
    std::vector<Eigen::Vector3d> positions;
    for (const auto& capture : scan.captures)
      if (const auto pod = CaptureWorldFromPod(capture)) positions.push_back(pod->topRightCorner<3, 1>());
    bool motion = false;
    for (const auto& p : positions) motion = motion || (p - positions.front()).norm() > 1e-4;
    if (!baseline && !motion)
      throw InputError(scan.file, "scan '" + scan.scan_id + "': no cue can fix the metric scale of the uncalibrated reconstruction: " +
                                      scan.rig->file.filename().string() + " has no pod_from_camera (no known baseline) and the " +
                                      std::to_string(scan.captures.size()) + " capture(s) are at one arm position (no arm motion); "
                                      "a cloud of unknown scale is not written. Give the rig's pod_from_camera, or scan at two or more arm heights");
  }
  for (const auto& capture : scan.captures) {
    if (!capture.world_from_pod && !capture.arm_height_m)
      throw InputError(scan.file, "capture '" + capture.id + "' has neither world_from_pod nor arm_height_m: " +
                                      (calibrated ? std::string("the calibrated pod mode needs one of them to place the rig in the world")
                                                  : scan.rig->file.filename().string() +
                                                        " is uncalibrated, and the uncalibrated mode needs one of them on every capture to fix "
                                                        "gravity and the ground (z = 0) of the mapper's reconstruction"));
    for (const auto& [camera_name, file] : capture.images) {
      const RigCamera* camera = scan.rig->Find(camera_name);
      const cv::Mat image = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
      if (image.empty()) throw InputError(file, "cannot be decoded as an image (corrupt, truncated, or not PNG/JPEG)");
      if (image.cols != camera->width || image.rows != camera->height)
        throw InputError(file, "is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) + " but " +
                                   scan.rig->file.filename().string() + " says camera '" + camera_name + "' is " +
                                   std::to_string(camera->width) + "x" + std::to_string(camera->height));
      if (image.depth() != CV_8U) throw InputError(file, "is not an 8-bit image (the pod's images are 8-bit grey or RGB)");
    }
  }
}

void RunPod(const Scan& scan, StageRun& run, const PodOptions& o, const std::string& colmap) {
  const auto start = std::chrono::steady_clock::now();
  Json warnings = Json::array();
  std::vector<fs::path> files;
  for (const auto& c : scan.captures)
    for (const auto& [name, file] : c.images) files.push_back(file);
  // Image names relative to the scan folder when the images are inside it (as `reconstruct
  // evaluate` expects), else relative to their common folder.
  bool inside = true;
  for (const auto& f : files) {
    const auto rel = fs::relative(f, scan.folder);
    inside = inside && !rel.empty() && *rel.begin() != "..";
  }
  const fs::path image_root = inside ? scan.folder : CommonFolder(files);

  // 1. SfM: with the known rig, or (no params or no pod_from_camera) COLMAP's mapper made metric
  // from the scan's cues; the dense stage then uses the mapper's aligned poses and intrinsics.
  SfmResult sfm = scan.rig->calibrated() ? CalibratedSfm(scan, image_root, run.Output("sfm"), colmap, o.sfm)
                                         : UncalibratedSfm(scan, image_root, run.Output("sfm"), colmap, o.sfm);
  const bool refined_poses = o.sfm.refine_poses || sfm.uncalibrated;
  for (const auto& image : sfm.images)
    if (!image.registered) spdlog::warn("image {} not registered: {}", image.name, image.reason);

  // Heights with fewer than two usable images are skipped.
  std::map<std::string, int> registered_per_capture;
  for (const auto& image : sfm.images) registered_per_capture[image.capture] += image.registered ? 1 : 0;
  Json heights = Json::array();
  std::set<std::string> usable_captures;
  for (const auto& capture : scan.captures) {
    const int n = registered_per_capture[capture.id];
    Json h = {{"capture", capture.id}, {"registered", n}, {"images", capture.images.size()}};
    if (n < 2) {
      const std::string w = "height " + capture.id + ": only " + std::to_string(n) + " registered image(s); skipped (two views are needed)";
      spdlog::warn("{}", w);
      warnings.push_back(w);
      h["skipped"] = true;
    } else {
      usable_captures.insert(capture.id);
      h["skipped"] = false;
    }
    heights.push_back(h);
  }
  if (usable_captures.empty())
    throw InputError(scan.file, "no arm height has two registered images (" + std::to_string(sfm.model.points.size()) +
                                    " points triangulated from " + std::to_string(sfm.verified_pairs) +
                                    " verified image pairs): the images do not overlap, or carry too little texture; nothing was reconstructed");
  // sparse/ holds the cameras the cloud was made with: the adjusted model, or the rig's poses
  // with the points triangulated from them.
  WriteSparseModelText(run.Output("sparse"), refined_poses ? sfm.model : sfm.rig_model);

  // 2. Views for MVS: undistorted, scaled, with a depth range from the sparse points.
  const auto t_views = std::chrono::steady_clock::now();
  const std::set<std::string> depth_cameras = CameraList(o.depth_cameras);
  const bool all_cameras = depth_cameras.count("all") > 0;
  std::map<std::string, size_t> capture_index;
  for (size_t k = 0; k < scan.captures.size(); ++k) capture_index[scan.captures[k].id] = k;
  std::map<int, size_t> by_id;
  for (size_t k = 0; k < sfm.images.size(); ++k) by_id[sfm.images[k].image_id] = k;

  const size_t n = sfm.images.size();
  std::vector<MvsView> views(n);
  std::vector<bool> usable(n, false), reference(n, false);
  for (size_t k = 0; k < n; ++k) {
    const SfmImage& image = sfm.images[k];
    usable[k] = image.registered && usable_captures.count(image.capture);
    reference[k] = usable[k] && (all_cameras || depth_cameras.count(image.camera));
  }
  // Shared sparse points between images rank the source views.
  std::vector<std::map<size_t, int>> shared(n);
  for (const auto& [id, point] : sfm.model.points) {
    std::vector<size_t> seen;
    for (const auto& e : point.track)
      if (by_id.count(e.image_id)) seen.push_back(by_id[e.image_id]);
    std::sort(seen.begin(), seen.end());
    seen.erase(std::unique(seen.begin(), seen.end()), seen.end());
    for (size_t a : seen)
      for (size_t b : seen)
        if (a != b) ++shared[a][b];
  }
  std::vector<std::vector<int>> sources(n);
  std::vector<bool> needed(n, false);
  for (size_t k = 0; k < n; ++k) {
    if (!reference[k]) continue;
    // Ranked by the triangulation angle they give at the reference's typical depth, nearest to
    // `source_angle_deg` first. Not by the shared-point count itself: COLMAP's multi-threaded SIFT
    // and matching vary that count from run to run, which changed the chosen sources and made the
    // cloud differ between runs (plant accuracy 0.508 vs 0.501). The count only gates overlap.
    const Eigen::Matrix4d pose_k = o.sfm.refine_poses ? sfm.images[k].refined_world_from_camera : sfm.images[k].nominal_world_from_camera;
    const double typical_depth = TypicalDepth(sfm.model, sfm.images[k].image_id, pose_k);
    std::vector<std::pair<double, size_t>> ranked;
    for (const auto& [other, count] : shared[k]) {
      if (!usable[other] || count < 10) continue;
      const auto gap = std::abs(static_cast<long>(capture_index[sfm.images[k].capture]) - static_cast<long>(capture_index[sfm.images[other].capture]));
      if (gap > 1) continue;
      const Eigen::Matrix4d pose_o = o.sfm.refine_poses ? sfm.images[other].refined_world_from_camera : sfm.images[other].nominal_world_from_camera;
      const Eigen::Vector3d axis_k = pose_k.block<3, 1>(0, 2), axis_o = pose_o.block<3, 1>(0, 2);
      if (axis_k.dot(axis_o) < std::cos(kMaxAxisAngleDeg * kDegToRad)) continue;
      const Eigen::Vector3d point = pose_k.block<3, 1>(0, 3) + typical_depth * axis_k;
      const Eigen::Vector3d ray_k = (pose_k.block<3, 1>(0, 3) - point).normalized(), ray_o = (pose_o.block<3, 1>(0, 3) - point).normalized();
      const double angle = std::acos(std::clamp(ray_k.dot(ray_o), -1.0, 1.0)) / kDegToRad;
      ranked.push_back({std::abs(angle - o.source_angle_deg), other});
    }
    std::sort(ranked.begin(), ranked.end());
    for (size_t r = 0; r < ranked.size() && static_cast<int>(r) < o.sources; ++r) sources[k].push_back(static_cast<int>(ranked[r].second));
    if (sources[k].empty()) {
      const std::string w = "image " + sfm.images[k].name + ": no source view shares 10 sparse points; no depth map";
      spdlog::warn("{}", w);
      warnings.push_back(w);
      reference[k] = false;
      continue;
    }
    needed[k] = true;
    for (int s : sources[k]) needed[static_cast<size_t>(s)] = true;
  }
  std::map<int, CameraIntrinsics> cameras;
  for (const auto& [id, c] : sfm.model.cameras) cameras[id] = c.intrinsics;
  int depth_width = 0, depth_height = 0;
  ParallelFor(static_cast<int>(n), [&](int k) {
    if (!needed[static_cast<size_t>(k)]) return;
    const SfmImage& image = sfm.images[static_cast<size_t>(k)];
    const SparseImage& s = sfm.model.images.at(image.image_id);
    const CameraIntrinsics& camera = cameras.at(s.camera_id);
    const double scale = std::min(o.max_image_scale, static_cast<double>(o.max_image_size) / std::max(camera.width, camera.height));
    const cv::Mat grey = cv::imread(image.file.string(), cv::IMREAD_GRAYSCALE);
    if (grey.empty()) throw InputError(image.file, "cannot be decoded as an image");
    MvsView v = Undistort(grey, camera, scale);
    const Eigen::Matrix4d world_from_camera = refined_poses ? image.refined_world_from_camera : image.nominal_world_from_camera;
    const Eigen::Matrix4d camera_from_world = world_from_camera.inverse();
    v.camera_from_world_r = camera_from_world.topLeftCorner<3, 3>();
    v.camera_from_world_t = camera_from_world.topRightCorner<3, 1>();
    std::vector<double> depths;
    for (size_t p = 0; p < s.point3d_ids.size(); ++p) {
      if (s.point3d_ids[p] < 0) continue;
      const Eigen::Vector3d x = v.camera_from_world_r * sfm.model.points.at(s.point3d_ids[p]).xyz + v.camera_from_world_t;
      if (x.z() > 0) depths.push_back(x.z());
    }
    // The search range: the workspace box as this camera sees it (the cloud is cropped to it
    // anyway), else the sparse points' depths with a wide margin: leaves near the pod carry few
    // SIFT features, so the sparse range alone misses them (measured: most of the plant lost).
    if (scan.workspace) {
      double lo = 1e9, hi = 0;
      for (int corner = 0; corner < 8; ++corner) {
        const Eigen::Vector3d w((corner & 1) ? scan.workspace->max.x() : scan.workspace->min.x(),
                                (corner & 2) ? scan.workspace->max.y() : scan.workspace->min.y(),
                                (corner & 4) ? scan.workspace->max.z() : scan.workspace->min.z());
        const double z = (v.camera_from_world_r * w + v.camera_from_world_t).z();
        lo = std::min(lo, z);
        hi = std::max(hi, z);
      }
      v.min_depth = std::max(kMinSearchDepth, lo);
      v.max_depth = std::max(v.min_depth * 1.5, hi);
    } else if (depths.size() >= 10) {
      std::sort(depths.begin(), depths.end());
      v.min_depth = std::max(kMinSearchDepth, 0.5 * depths[depths.size() / 50]);
      v.max_depth = 1.5 * depths[depths.size() - 1 - depths.size() / 50];
    }
    views[static_cast<size_t>(k)] = std::move(v);
  });
  for (size_t k = 0; k < n; ++k)
    if (needed[k]) {
      depth_width = views[k].grey.cols;
      depth_height = views[k].grey.rows;
    }
  const double views_seconds = Since(t_views);

  // 3. PatchMatch: photometric pass for every reference, then the geometric pass.
  std::vector<int> refs;
  for (size_t k = 0; k < n; ++k)
    if (reference[k]) refs.push_back(static_cast<int>(k));
  MvsMaps mvs = MultiViewStereo(views, refs, sources, o.mvs);
  const std::vector<DepthNormalMap>& photometric = mvs.photometric;
  const std::vector<DepthNormalMap>& geometric = mvs.geometric;
  const double photo_seconds = mvs.photometric_seconds, geo_seconds = mvs.geometric_seconds;
  // Where completeness is lost: pixels with a depth after each pass (fusion adds its own counts).
  size_t photometric_pixels = 0, geometric_pixels = 0;
  for (int r : refs) {
    for (float d : photometric[static_cast<size_t>(r)].depth.values) photometric_pixels += d > 0;
    for (float d : geometric[static_cast<size_t>(r)].depth.values) geometric_pixels += d > 0;
  }
  spdlog::info("pod: depth pixels {} photometric, {} geometric of {} ({} maps)", photometric_pixels, geometric_pixels,
               refs.size() * static_cast<size_t>(depth_width) * depth_height, refs.size());
  for (int r : refs) {
    const std::string name = sfm.images[static_cast<size_t>(r)].name;
    WriteDenseMap(run.Output("stereo/depth_maps/" + name + ".geometric.bin"), geometric[static_cast<size_t>(r)].depth);
    WriteDenseMap(run.Output("stereo/normal_maps/" + name + ".geometric.bin"), geometric[static_cast<size_t>(r)].normal);
    // COLMAP's workspace keeps the photometric maps beside the geometric ones, so do we.
    WriteDenseMap(run.Output("stereo/depth_maps/" + name + ".photometric.bin"), photometric[static_cast<size_t>(r)].depth);
    WriteDenseMap(run.Output("stereo/normal_maps/" + name + ".photometric.bin"), photometric[static_cast<size_t>(r)].normal);
  }

  // 4. Fusion and cleanup.
  const auto t_fusion = std::chrono::steady_clock::now();
  FusionReport fusion;
  const PlyCloud cloud = FuseDepthMaps(views, geometric, scan.workspace, o.fusion, &fusion);
  const double fusion_seconds = Since(t_fusion);
  if (cloud.empty())
    throw InputError(scan.file, "no depth pixel was confirmed by " + std::to_string(o.fusion.min_views) + " depth maps (" +
                                    std::to_string(fusion.candidates) + " depth pixels from " + std::to_string(refs.size()) +
                                    " maps): the views do not overlap enough; no cloud written");
  WritePly(run.Output("cloud.ply"), cloud);
  spdlog::info("pod: {} points from {} depth maps ({}x{})", cloud.size(), refs.size(), depth_width, depth_height);

  Json figures = {{"method", sfm.uncalibrated ? "pod_uncalibrated_colmap_mapper_patchmatch" : "pod_calibrated_colmap_patchmatch"},
                  {"points", cloud.size()},
                  {"sfm", sfm.Figures()},
                  {"heights", heights},
                  {"depth_maps", refs.size()},
                  {"depth_map_size", {depth_width, depth_height}},
                  {"poses_used", sfm.uncalibrated ? "mapper_aligned" : o.sfm.refine_poses ? "bundle_adjusted" : "rig"},
                  {"depth_pixels", {{"photometric", photometric_pixels}, {"geometric", geometric_pixels},
                                    {"total", refs.size() * static_cast<size_t>(depth_width) * depth_height}}},
                  {"fusion", {{"candidates", fusion.candidates}, {"consistent", fusion.consistent}, {"after_voxel", fusion.after_voxel},
                              {"after_workspace", fusion.after_workspace}, {"points", fusion.points}}},
                  {"seconds", {{"sift", sfm.seconds["sift"]}, {"matching", sfm.seconds["matching"]},
                               {"triangulation", sfm.seconds["triangulation"]}, {"bundle_adjustment", sfm.seconds["bundle_adjustment"]},
                               {"undistort", views_seconds}, {"patch_match_photometric", photo_seconds},
                               {"patch_match_geometric", geo_seconds},
                               {"patch_match_per_image", refs.empty() ? 0.0 : (photo_seconds + geo_seconds) / refs.size()},
                               {"fusion", fusion_seconds}, {"total", Since(start)}}},
                  {"warnings", warnings}};
  if (sfm.uncalibrated) {
    figures["seconds"]["mapper"] = sfm.seconds["mapper"];
    figures["seconds"]["alignment"] = sfm.seconds["alignment"];
    // Said once at the top level, so a reader of reconstruct.json sees how the cloud became metric.
    figures["metric_cues"] = {{"scale", sfm.alignment.ToJson()["scale"]}, {"gravity", sfm.alignment.ToJson()["gravity"]},
                              {"origin", sfm.alignment.ToJson()["origin"]}};
  }
  run.Complete(figures);
}

}  // namespace phenopod
