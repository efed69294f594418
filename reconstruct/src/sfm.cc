#include "phenopod/reconstruct/sfm.h"

#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <chrono>
#include <cmath>
#include <fcntl.h>
#include <fstream>
#include <optional>
#include <regex>
#include <set>
#include <sstream>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/camera_model.h"
#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"
#include "phenopod/reconstruct/metric_alignment.h"

namespace phenopod {
namespace fs = std::filesystem;

void SfmOptions::Declare(OptionSet& s) {
  s.Add("pod.sfm.max_features", &max_features, "SIFT features per image", InRange(100, 65536));
  s.Add("pod.sfm.sift_max_image_size", &sift_max_image_size,
        "calibrated rigs: SIFT runs on the image downscaled to this longest side in pixels (keypoints are rescaled to "
        "full resolution); the uncalibrated mapper keeps COLMAP's 3200",
        InRange(100, 100000));
  s.Add("pod.sfm.sift_first_octave", &sift_first_octave, "calibrated rigs: COLMAP's first SIFT octave, -1 upsamples the image 2x first, 0 does not; the uncalibrated mapper keeps -1",
        InRange(-1, 3));
  s.Add("pod.sfm.max_num_matches", &max_num_matches, "COLMAP's cap on SIFT matches per image pair", InRange(100, 1000000));
  s.AddChoice("pod.sfm.cross_height", &cross_height,
              {{"same_camera", CrossHeightPairs::kSameCamera}, {"all", CrossHeightPairs::kAll}},
              "pairs across neighbouring heights: same_camera = each camera with itself; all = every camera pair");
  s.Add("pod.sfm.min_triangulated", &min_triangulated, "an image with fewer triangulated features is not registered", InRange(1, 100000));
  s.Add("pod.sfm.refine_poses", &refine_poses, "the dense stage uses the bundle-adjusted poses instead of the rig's");
  s.AddChoice("pod.sfm.bundle_adjustment", &bundle_adjustment, {{"rig", PoseAdjustment::kRig}, {"free", PoseAdjustment::kFree}},
              "calibrated rigs: rig = one pose per height, the rig's relative poses held (rig_bundle_adjuster); "
              "free = every image posed on its own (bundle_adjuster)");
  s.Add("pod.sfm.threads", &threads, "threads of COLMAP's SIFT extraction, matching and mapper", InRange(1, 256));
  s.AddChoice("pod.sfm.mapper_camera_model", &mapper_camera_model,
              {{"SIMPLE_PINHOLE", CameraModel::kSimplePinhole}, {"PINHOLE", CameraModel::kPinhole},
               {"SIMPLE_RADIAL", CameraModel::kSimpleRadial}, {"RADIAL", CameraModel::kRadial}, {"OPENCV", CameraModel::kOpenCV}},
              "uncalibrated rigs without params: the camera model COLMAP's mapper starts from (then refined in the rig's model)");
  s.Add("pod.sfm.max_scale_residual", &max_scale_residual,
        "uncalibrated rigs: refuse the scale when its cues' RMS relative residual is above this", InRange(0.0001, 1.0));
}

void SfmOptions::Check() const { CheckDeclared(*this); }

Json SfmResult::Figures() const {
  Json list = Json::array(), not_registered = Json::array();
  double max_mm = 0, max_deg = 0, sum_mm = 0, sum_deg = 0;
  size_t registered = 0, compared = 0;
  for (const auto& i : images) {
    Json j = {{"image", i.name}, {"features", i.features}, {"triangulated", i.triangulated}, {"registered", i.registered}};
    if (i.registered) {
      ++registered;
      if (i.has_nominal) {
        j["moved_mm"] = i.moved_mm;
        j["turned_deg"] = i.turned_deg;
        max_mm = std::max(max_mm, i.moved_mm);
        max_deg = std::max(max_deg, i.turned_deg);
        sum_mm += i.moved_mm;
        sum_deg += i.turned_deg;
        ++compared;
      }
    } else {
      j["reason"] = i.reason;
      not_registered.push_back({{"image", i.name}, {"reason", i.reason}});
    }
    list.push_back(j);
  }
  Json steps = Json::object();
  for (const auto& [k, v] : seconds) steps[k] = v;
  Json out = {{"mode", uncalibrated ? "uncalibrated" : "calibrated"}, {"images", images.size()}, {"registered", registered},
              {"pairs", pairs}, {"verified_pairs", verified_pairs}, {"points3d", model.points.size()},
              {"seconds", steps}, {"not_registered", not_registered}, {"image_reports", list}};
  if (compared > 0 || !uncalibrated)
    out["pose_refinement"] = {{"images", compared}, {"mean_moved_mm", compared ? sum_mm / compared : 0.0}, {"max_moved_mm", max_mm},
                              {"mean_turned_deg", compared ? sum_deg / compared : 0.0}, {"max_turned_deg", max_deg}};
  if (uncalibrated) {
    out["alignment"] = alignment.ToJson();
    if (mapper_alignment) out["mapper_alignment"] = mapper_alignment->ToJson();
    out["intrinsics"] = intrinsics_refined ? "refined_by_mapper" : "rig_params_fixed";
    Json others = Json::array();
    for (const auto& m : other_models) others.push_back({{"model", m.index}, {"images", m.images}, {"points3d", m.points}});
    out["other_models"] = others;
  }
  out["bundle_adjustment"] = bundle_adjustment;
  out["ba_initial_cost_px"] = ba_initial_px;
  out["ba_final_cost_px"] = ba_final_px;
  return out;
}

void RunLoggedCommand(const std::vector<std::string>& argv, const fs::path& log) {
  {
    std::ofstream out(log, std::ios::app);
    out << "$";
    for (const auto& a : argv) out << " " << a;
    out << "\n";
  }
  const pid_t pid = ::fork();
  if (pid < 0) throw InternalError("cannot fork to run " + argv.front());
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_APPEND | O_CREAT, 0644);
    if (fd >= 0) {
      ::dup2(fd, 1);
      ::dup2(fd, 2);
      ::close(fd);
    }
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execvp(args[0], args.data());
    ::_exit(127);
  }
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) throw InternalError("waitpid failed for " + argv.front());
  }
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) return;
  std::ifstream in(log);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  std::string tail;
  for (size_t k = lines.size() > 6 ? lines.size() - 6 : 0; k < lines.size(); ++k) tail += "\n  " + lines[k];
  throw InternalError("'" + argv.front() + " " + (argv.size() > 1 ? argv[1] : "") + "' failed (" +
                      (WIFEXITED(status) ? "exit " + std::to_string(WEXITSTATUS(status)) : "killed by a signal") +
                      "); the end of " + log.string() + ":" + tail);
}

CameraIntrinsics ConvertIntrinsics(const CameraIntrinsics& from, CameraModel to) {
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0;
  switch (from.model) {
    case CameraModel::kSimpleRadial: k1 = from.params.at(3); break;
    case CameraModel::kRadial: k1 = from.params.at(3); k2 = from.params.at(4); break;
    case CameraModel::kOpenCV: k1 = from.params.at(4); k2 = from.params.at(5); p1 = from.params.at(6); p2 = from.params.at(7); break;
    default: break;
  }
  CameraIntrinsics out;
  out.model = to;
  out.width = from.width;
  out.height = from.height;
  const double f = 0.5 * (from.fx() + from.fy());
  switch (to) {
    case CameraModel::kSimplePinhole: out.params = {f, from.cx(), from.cy()}; break;
    case CameraModel::kPinhole: out.params = {from.fx(), from.fy(), from.cx(), from.cy()}; break;
    case CameraModel::kSimpleRadial: out.params = {f, from.cx(), from.cy(), k1}; break;
    case CameraModel::kRadial: out.params = {f, from.cx(), from.cy(), k1, k2}; break;
    case CameraModel::kOpenCV: out.params = {from.fx(), from.fy(), from.cx(), from.cy(), k1, k2, p1, p2}; break;
  }
  return out;
}

Eigen::Matrix4d PodWorldFromCamera(const Capture& capture, const RigCamera& camera) {
  const auto world_from_pod = CaptureWorldFromPod(capture);
  if (!world_from_pod || !camera.pod_from_camera)
    throw InternalError("PodWorldFromCamera: capture '" + capture.id + "' or camera '" + camera.name + "' has no pose");
  return *world_from_pod * *camera.pod_from_camera;
}

namespace {

double Since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

std::string ParamsText(const std::vector<double>& p) {
  std::ostringstream s;
  s.precision(17);
  for (size_t k = 0; k < p.size(); ++k) s << (k ? "," : "") << p[k];
  return s.str();
}

class Database {
 public:
  explicit Database(const fs::path& file) {
    if (sqlite3_open_v2(file.c_str(), &db_, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK)
      throw InternalError("cannot open COLMAP database " + file.string());
  }
  ~Database() { sqlite3_close(db_); }
  template <class Row>
  void Query(const std::string& sql, Row row) {
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &stmt, nullptr) != SQLITE_OK)
      throw InternalError("COLMAP database query failed: " + sql + ": " + sqlite3_errmsg(db_));
    while (sqlite3_step(stmt) == SQLITE_ROW) row(stmt);
    sqlite3_finalize(stmt);
  }

 private:
  sqlite3* db_ = nullptr;
};

// COLMAP's pair id: image_id1 * 2147483647 + image_id2 with id1 < id2.
constexpr int64_t kMaxImageId = 2147483647;

double ParseBaCost(const fs::path& log, const std::string& which) {
  std::ifstream in(log);
  const std::regex re(which + " cost\\s*:\\s*([0-9.eE+-]+)");
  double value = 0;
  for (std::string line; std::getline(in, line);) {
    std::smatch m;
    if (std::regex_search(line, m, re)) value = std::stod(m[1]);
  }
  return value;
}

// The scan's images, named relative to `image_root`, with their nominal poses where the rig and
// the capture give one.
std::vector<SfmImage> ListImages(const Scan& scan, const fs::path& image_root) {
  std::vector<SfmImage> images;
  for (const auto& capture : scan.captures) {
    for (const auto& [camera_name, file] : capture.images) {
      const RigCamera* camera = scan.rig->Find(camera_name);
      SfmImage image;
      image.name = fs::relative(file, image_root).generic_string();
      if (image.name.find_first_of(" \t\n\r") != std::string::npos)
        throw InputError(file, "image paths must not contain whitespace (COLMAP's text model splits names at spaces)");
      image.capture = capture.id;
      image.camera = camera_name;
      image.file = file;
      if (camera->pod_from_camera && CaptureWorldFromPod(capture)) {
        image.nominal_world_from_camera = PodWorldFromCamera(capture, *camera);
        image.has_nominal = true;
      }
      images.push_back(image);
    }
  }
  return images;
}

// Images that share one COLMAP camera; its intrinsics are given (and kept) when `camera->params`.
struct FeatureGroup {
  const RigCamera* camera = nullptr;
  std::vector<size_t> members;
  std::optional<CameraModel> model;  // instead of the rig's (uncalibrated camera without params)
};

// SIFT for every group (one feature_extractor run each, single_camera), then the image and
// camera ids and keypoint counts COLMAP assigned, read back from its database.
// `calibrated`: the poses are known and SIFT only feeds point_triangulator (sparse points for the
// source-view overlap gate and the typical depth), so the image may be downscaled and not
// upsampled (sift_max_image_size, sift_first_octave; measured in docs/reconstruct-pod.md). The
// uncalibrated mapper needs every feature it can get to register and scale the images, so it
// keeps COLMAP's defaults.
void ExtractFeatures(const std::vector<FeatureGroup>& groups, const fs::path& image_root, const fs::path& work,
                     const std::string& colmap, const SfmOptions& o, bool calibrated, SfmResult* result,
                     std::map<std::string, int>* camera_of) {
  const fs::path db = work / "database.db";
  const fs::path log = work / "colmap.log";
  const auto t = std::chrono::steady_clock::now();
  int group_index = 0;
  for (const auto& group : groups) {
    const fs::path list = work / ("images_" + std::to_string(group_index++) + ".txt");
    {
      std::ofstream out(list);
      for (size_t m : group.members) out << result->images[m].name << "\n";
    }
    std::vector<std::string> argv = {colmap, "feature_extractor", "--database_path", db.string(), "--image_path", image_root.string(),
                                     "--image_list_path", list.string(), "--ImageReader.camera_model",
                                     CameraModelName(group.model ? *group.model : group.camera->model),
                                     "--ImageReader.single_camera", "1",
                                     "--SiftExtraction.use_gpu", "0", "--SiftExtraction.num_threads", std::to_string(o.threads),
                                     "--SiftExtraction.max_num_features", std::to_string(o.max_features),
                                     "--SiftExtraction.max_image_size", std::to_string(calibrated ? o.sift_max_image_size : 3200),
                                     "--SiftExtraction.first_octave", std::to_string(calibrated ? o.sift_first_octave : -1)};
    if (group.camera->params && !group.model) {
      argv.push_back("--ImageReader.camera_params");
      argv.push_back(ParamsText(*group.camera->params));
    }
    RunLoggedCommand(argv, log);
  }
  result->seconds["sift"] = Since(t);

  std::map<std::string, int> id_of;
  std::map<int, int> keypoints;
  {
    Database database(db);
    database.Query("SELECT image_id, name, camera_id FROM images", [&](sqlite3_stmt* s) {
      const std::string name = reinterpret_cast<const char*>(sqlite3_column_text(s, 1));
      id_of[name] = sqlite3_column_int(s, 0);
      (*camera_of)[name] = sqlite3_column_int(s, 2);
    });
    database.Query("SELECT image_id, rows FROM keypoints", [&](sqlite3_stmt* s) { keypoints[sqlite3_column_int(s, 0)] = sqlite3_column_int(s, 1); });
  }
  for (auto& image : result->images) {
    const auto it = id_of.find(image.name);
    if (it == id_of.end()) throw InternalError("COLMAP's feature_extractor did not import " + image.name + "; see " + log.string());
    image.image_id = it->second;
    image.features = keypoints.count(image.image_id) ? keypoints[image.image_id] : 0;
  }
}

// matches_importer on the pairs of the same height and of neighbouring heights (capture order is
// arm order), never exhaustive. InputError when no pair verifies.
void MatchNeighbouringHeights(const Scan& scan, const fs::path& work, const std::string& colmap, const SfmOptions& o, SfmResult* result) {
  const fs::path db = work / "database.db";
  const fs::path log = work / "colmap.log";
  std::map<std::string, size_t> capture_index;
  for (size_t k = 0; k < scan.captures.size(); ++k) capture_index[scan.captures[k].id] = k;
  std::vector<std::pair<size_t, size_t>> pairs;
  for (size_t a = 0; a < result->images.size(); ++a) {
    for (size_t b = a + 1; b < result->images.size(); ++b) {
      const auto ha = capture_index[result->images[a].capture], hb = capture_index[result->images[b].capture];
      const size_t gap = ha > hb ? ha - hb : hb - ha;
      if (gap > 1) continue;
      if (gap == 1 && o.cross_height == CrossHeightPairs::kSameCamera && result->images[a].camera != result->images[b].camera) continue;
      pairs.push_back({a, b});
    }
  }
  result->pairs = pairs.size();
  const fs::path pair_list = work / "pairs.txt";
  {
    std::ofstream out(pair_list);
    for (const auto& [a, b] : pairs) out << result->images[a].name << " " << result->images[b].name << "\n";
  }
  const auto t = std::chrono::steady_clock::now();
  if (!pairs.empty())
    RunLoggedCommand({colmap, "matches_importer", "--database_path", db.string(), "--match_list_path", pair_list.string(),
                      "--match_type", "pairs", "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads", std::to_string(o.threads),
                      "--SiftMatching.max_num_matches", std::to_string(o.max_num_matches)},
                     log);
  result->seconds["matching"] = Since(t);
  {
    Database database(db);
    database.Query("SELECT pair_id, rows FROM two_view_geometries", [&](sqlite3_stmt* s) {
      if (sqlite3_column_int(s, 1) > 0) ++result->verified_pairs;
    });
  }
  if (result->verified_pairs == 0)
    throw InputError(scan.file, "none of the " + std::to_string(result->pairs) + " image pairs shares geometrically verified SIFT matches: "
                                "the images do not overlap (or carry no texture); nothing can be reconstructed");
}

// Counts the image's triangulated features; too few leave it unregistered, with the reason.
bool EnoughTriangulated(const SparseImage& s, const SfmOptions& o, SfmImage* image) {
  image->triangulated = static_cast<int>(std::count_if(s.point3d_ids.begin(), s.point3d_ids.end(), [](int64_t id) { return id >= 0; }));
  if (image->triangulated >= o.min_triangulated) return true;
  std::ostringstream why;
  why << image->features << " SIFT features, " << image->triangulated << " triangulated (fewer than pod.sfm.min_triangulated = "
      << o.min_triangulated << "): too little texture or overlap with the other images";
  image->reason = why.str();
  return false;
}

// How far the refined pose lies from the nominal one (sfm.pose_refinement).
void CompareWithNominal(SfmImage* image) {
  const Eigen::Matrix4d delta = image->nominal_world_from_camera.inverse() * image->refined_world_from_camera;
  image->moved_mm = 1000.0 * (image->refined_world_from_camera.topRightCorner<3, 1>() - image->nominal_world_from_camera.topRightCorner<3, 1>()).norm();
  image->turned_deg = Eigen::AngleAxisd(Eigen::Matrix3d(delta.topLeftCorner<3, 3>())).angle() * 180.0 / 3.14159265358979323846;
}

// Moves every pose and point of the model by x -> s R x + t.
void ApplySimilarity(const Similarity& sim, SparseModel* model) {
  for (auto& [id, image] : model->images) image.SetWorldFromCamera(sim.ApplyToPose(image.WorldFromCamera()));
  for (auto& [id, point] : model->points) point.xyz = sim.Apply(point.xyz);
}

// COLMAP's rig_bundle_adjuster on the triangulated model, with the rig held rigid: every arm
// height is one snapshot of the calibrated rig, the cameras' relative poses (pod_from_camera)
// stay as calibrated, and only one pose per height moves. Why not plain bundle_adjuster: with
// every image posed freely it slides along directions the reprojection cost hardly sees. On the
// pod sample's exact simulated poses it moved cameras by up to 2.4 mm and 0.18 deg (0.175 to
// 0.215 deg from run to run) for a 0.7 % lower cost; the rig adjustment moved them by at most
// 0.6 mm and 0.04 deg, at the same cost (docs/reconstruct-pod.md).
// rig_bundle_adjuster (COLMAP 3.8 src/exe/sfm.cc, ReadCameraRigConfig) finds an image's rig
// camera by a substring of its name and its snapshot by what follows that substring, and wants a
// COLMAP camera of its own per rig camera. Our names ("h00/cam03.png") and shared cameras fit
// neither, so the model goes in renamed ("rig003/snap001"), one camera per rig camera, and comes
// back with the original names and camera ids. Images of a height whose reference camera did not
// register keep independent poses (COLMAP's rule).
SparseModel RigBundleAdjust(const Scan& scan, const SfmResult& sfm, const SparseModel& in, const fs::path& work,
                            const std::string& colmap, const std::vector<std::string>& extra_args, const fs::path& ba_log) {
  std::map<std::string, int> rig_camera_id, snapshot_of;
  for (size_t k = 0; k < scan.captures.size(); ++k) snapshot_of[scan.captures[k].id] = static_cast<int>(k);
  SparseModel rig;
  std::map<int, const SfmImage*> by_id;
  for (const auto& image : sfm.images) by_id[image.image_id] = &image;
  for (const auto& [id, s] : in.images) {
    const SfmImage& image = *by_id.at(id);
    auto [it, fresh] = rig_camera_id.try_emplace(image.camera, static_cast<int>(rig_camera_id.size()) + 1);
    if (fresh) rig.cameras[it->second] = SparseCamera{it->second, in.cameras.at(s.camera_id).intrinsics};
    SparseImage r = s;
    r.camera_id = it->second;
    char name[64];
    std::snprintf(name, sizeof name, "rig%03d/snap%03d", it->second, snapshot_of.at(image.capture));
    r.name = name;
    rig.images[id] = r;
  }
  rig.points = in.points;
  // The reference camera is the first rig camera (in rig.json order) that registered anywhere.
  const RigCamera* ref = nullptr;
  for (const auto& camera : scan.rig->cameras)
    if (!ref && rig_camera_id.count(camera.name)) ref = &camera;
  Json cameras = Json::array();
  for (const auto& [name, id] : rig_camera_id) {
    // COLMAP's rel_qvec/rel_tvec map rig (= reference camera) coordinates to this camera's.
    const Eigen::Matrix4d camera_from_ref = scan.rig->Find(name)->pod_from_camera->inverse() * *ref->pod_from_camera;
    const Eigen::Quaterniond q(Eigen::Matrix3d(camera_from_ref.topLeftCorner<3, 3>()));
    char prefix[16];
    std::snprintf(prefix, sizeof prefix, "rig%03d/", id);
    cameras.push_back({{"camera_id", id}, {"image_prefix", prefix},
                       {"rel_qvec", {q.w(), q.x(), q.y(), q.z()}},
                       {"rel_tvec", {camera_from_ref(0, 3), camera_from_ref(1, 3), camera_from_ref(2, 3)}}});
  }
  const fs::path rig_in = work / "rig_input", rig_out = work / "rig_adjusted", config = work / "rig_config.json";
  WriteSparseModelText(rig_in, rig);
  WriteJsonAtomic(config, Json::array({{{"ref_camera_id", rig_camera_id.at(ref->name)}, {"cameras", cameras}}}));
  fs::create_directories(rig_out);
  fs::create_directories(work / "rig_adjusted_text");
  std::vector<std::string> argv = {colmap, "rig_bundle_adjuster", "--input_path", rig_in.string(), "--output_path", rig_out.string(),
                                   "--rig_config_path", config.string(), "--estimate_rig_relative_poses", "0",
                                   "--RigBundleAdjustment.refine_relative_poses", "0"};
  argv.insert(argv.end(), extra_args.begin(), extra_args.end());
  RunLoggedCommand(argv, ba_log);
  RunLoggedCommand({colmap, "model_converter", "--input_path", rig_out.string(), "--output_path", (work / "rig_adjusted_text").string(),
                    "--output_type", "TXT"},
                   work / "colmap.log");
  SparseModel out = ReadSparseModelText(work / "rig_adjusted_text");
  // Back to the original names and cameras. Each original camera takes the intrinsics of its rig
  // camera: unchanged where they were fixed (calibrated mode, where rig cameras with equal
  // intrinsics share an original camera), refined otherwise (uncalibrated mode, one each).
  const std::map<int, SparseCamera> rig_cameras = std::move(out.cameras);
  out.cameras = in.cameras;
  for (auto& [id, s] : out.images) {
    const auto original = in.images.find(id);
    if (original == in.images.end()) throw InternalError("rig_bundle_adjuster returned image " + std::to_string(id) + ", which it was not given");
    out.cameras.at(original->second.camera_id).intrinsics = rig_cameras.at(s.camera_id).intrinsics;
    s.camera_id = original->second.camera_id;
    s.name = original->second.name;
  }
  WriteSparseModelText(work / "adjusted_text", out);
  return out;
}

}  // namespace

SfmResult CalibratedSfm(const Scan& scan, const fs::path& image_root, const fs::path& work,
                        const std::string& colmap, const SfmOptions& o) {
  SfmResult result;
  fs::remove_all(work);
  fs::create_directories(work);
  const fs::path db = work / "database.db";
  const fs::path log = work / "colmap.log";

  // Images, grouped by identical intrinsics so each group shares one COLMAP camera.
  result.images = ListImages(scan, image_root);
  std::map<std::string, FeatureGroup> groups;  // "MODEL params" -> group
  for (size_t k = 0; k < result.images.size(); ++k) {
    const RigCamera* camera = scan.rig->Find(result.images[k].camera);
    const std::string key = std::string(CameraModelName(camera->model)) + " " + std::to_string(camera->width) + " " +
                            std::to_string(camera->height) + " " + ParamsText(*camera->params);
    groups[key].camera = camera;
    groups[key].members.push_back(k);
  }
  std::vector<FeatureGroup> group_list;
  for (const auto& [key, g] : groups) group_list.push_back(g);
  std::map<std::string, int> camera_of;
  ExtractFeatures(group_list, image_root, work, colmap, o, /*calibrated=*/true, &result, &camera_of);
  MatchNeighbouringHeights(scan, work, colmap, o, &result);

  // The known-pose model, with the database's ids.
  SparseModel known;
  for (const auto& [key, members] : groups) {
    const int camera_id = camera_of.at(result.images[members.members.front()].name);
    known.cameras[camera_id] = SparseCamera{camera_id, IntrinsicsOf(*members.camera)};
  }
  for (const auto& image : result.images) {
    SparseImage s;
    s.image_id = image.image_id;
    s.camera_id = camera_of.at(image.name);
    s.name = image.name;
    s.SetWorldFromCamera(image.nominal_world_from_camera);
    known.images[s.image_id] = s;
  }
  WriteSparseModelText(work / "known", known);
  fs::create_directories(work / "triangulated");
  auto t = std::chrono::steady_clock::now();
  try {
    RunLoggedCommand({colmap, "point_triangulator", "--database_path", db.string(), "--image_path", image_root.string(),
                      "--input_path", (work / "known").string(), "--output_path", (work / "triangulated").string()},
                     log);
  } catch (const InternalError& e) {
    // COLMAP 3.8's point_triangulator aborts (a failed CHECK) when the verified matches give no
    // track at all; with known poses and intrinsics that means the images share nothing.
    throw InputError(scan.file, "COLMAP's point_triangulator found nothing to triangulate from " + std::to_string(result.verified_pairs) +
                                    " weakly verified pair(s): the images do not overlap (or carry no texture); " + e.what());
  }
  result.seconds["triangulation"] = Since(t);
  t = std::chrono::steady_clock::now();
  const fs::path ba_log = work / "bundle_adjuster.log";
  fs::create_directories(work / "triangulated_text");
  RunLoggedCommand({colmap, "model_converter", "--input_path", (work / "triangulated").string(), "--output_path",
                    (work / "triangulated_text").string(), "--output_type", "TXT"},
                   log);
  result.rig_model = ReadSparseModelText(work / "triangulated_text");
  if (result.rig_model.points.empty())
    throw InputError(scan.file, "no 3-D point could be triangulated from " + std::to_string(result.verified_pairs) +
                                    " verified pair(s): the images do not overlap (or carry no texture)");
  const std::vector<std::string> fixed_intrinsics = {"--BundleAdjustment.refine_focal_length", "0", "--BundleAdjustment.refine_principal_point", "0",
                                                     "--BundleAdjustment.refine_extra_params", "0"};
  result.bundle_adjustment = o.bundle_adjustment == PoseAdjustment::kRig ? "rig" : "free";
  if (o.bundle_adjustment == PoseAdjustment::kRig) {
    result.model = RigBundleAdjust(scan, result, result.rig_model, work, colmap, fixed_intrinsics, ba_log);
  } else {
    fs::create_directories(work / "adjusted");
    std::vector<std::string> argv = {colmap, "bundle_adjuster", "--input_path", (work / "triangulated").string(), "--output_path", (work / "adjusted").string()};
    argv.insert(argv.end(), fixed_intrinsics.begin(), fixed_intrinsics.end());
    RunLoggedCommand(argv, ba_log);
    fs::create_directories(work / "adjusted_text");
    RunLoggedCommand({colmap, "model_converter", "--input_path", (work / "adjusted").string(), "--output_path",
                      (work / "adjusted_text").string(), "--output_type", "TXT"},
                     log);
    result.model = ReadSparseModelText(work / "adjusted_text");
  }
  result.seconds["bundle_adjustment"] = Since(t);
  result.ba_initial_px = ParseBaCost(ba_log, "Initial");
  result.ba_final_px = ParseBaCost(ba_log, "Final");

  for (auto& image : result.images) {
    const auto it = result.model.images.find(image.image_id);
    if (it == result.model.images.end()) {
      image.reason = "dropped by COLMAP's bundle adjustment";
      continue;
    }
    const SparseImage& s = it->second;
    image.refined_world_from_camera = s.WorldFromCamera();
    CompareWithNominal(&image);
    if (!EnoughTriangulated(s, o, &image)) continue;
    image.registered = true;
  }
  return result;
}

SfmResult UncalibratedSfm(const Scan& scan, const fs::path& image_root, const fs::path& work,
                          const std::string& colmap, const SfmOptions& o) {
  SfmResult result;
  result.uncalibrated = true;
  result.bundle_adjustment = "mapper";
  fs::remove_all(work);
  fs::create_directories(work);
  const fs::path db = work / "database.db";
  const fs::path log = work / "colmap.log";

  // One COLMAP camera per rig camera, shared by its images at every height: the mapper refines
  // each camera's intrinsics from all of them.
  result.images = ListImages(scan, image_root);
  std::vector<FeatureGroup> groups;
  bool all_params = true;
  for (const auto& camera : scan.rig->cameras) {
    FeatureGroup g;
    g.camera = &camera;
    for (size_t k = 0; k < result.images.size(); ++k)
      if (result.images[k].camera == camera.name) g.members.push_back(k);
    if (g.members.empty()) continue;
    all_params = all_params && camera.params.has_value();
    groups.push_back(g);
  }
  result.intrinsics_refined = !all_params;
  // Without params everywhere every camera starts from the simpler model (a camera with params
  // would otherwise keep a different model from the others; its params are dropped).
  if (!all_params)
    for (auto& g : groups) g.model = o.mapper_camera_model;
  std::map<std::string, int> camera_of;
  ExtractFeatures(groups, image_root, work, colmap, o, /*calibrated=*/false, &result, &camera_of);
  MatchNeighbouringHeights(scan, work, colmap, o, &result);

  // The incremental mapper; with the rig's params everywhere the intrinsics stay as given.
  const fs::path mapped = work / "mapped";
  fs::create_directories(mapped);
  auto t = std::chrono::steady_clock::now();
  std::vector<std::string> argv = {colmap, "mapper", "--database_path", db.string(), "--image_path", image_root.string(),
                                   "--output_path", mapped.string(), "--Mapper.num_threads", std::to_string(o.threads),
                                   "--Mapper.min_model_size", "2", "--Mapper.extract_colors", "0"};
  if (all_params) {
    for (const char* flag : {"--Mapper.ba_refine_focal_length", "--Mapper.ba_refine_extra_params", "--Mapper.ba_refine_principal_point"}) {
      argv.push_back(flag);
      argv.push_back("0");
    }
  }
  RunLoggedCommand(argv, work / "mapper.log");
  result.seconds["mapper"] = Since(t);

  // Every model the mapper wrote (folders 0, 1, ...); the largest is kept.
  std::vector<std::pair<int, SparseModel>> models;
  for (const auto& entry : fs::directory_iterator(mapped)) {
    const std::string name = entry.path().filename().string();
    if (!entry.is_directory() || name.empty() || name.find_first_not_of("0123456789") != std::string::npos) continue;
    const fs::path text = work / "mapped_text" / name;
    fs::create_directories(text);
    RunLoggedCommand({colmap, "model_converter", "--input_path", entry.path().string(), "--output_path", text.string(), "--output_type", "TXT"}, log);
    models.push_back({std::stoi(name), ReadSparseModelText(text)});
  }
  if (models.empty())
    throw InputError(scan.file, "COLMAP's mapper built no model from " + std::to_string(result.verified_pairs) + " verified image pair(s) (no initial pair "
                                "with enough matches and triangulation angle): the images overlap too little or carry too little texture; "
                                "nothing was reconstructed (see " + (work / "mapper.log").string() + ")");
  std::sort(models.begin(), models.end(), [](const auto& a, const auto& b) {
    if (a.second.images.size() != b.second.images.size()) return a.second.images.size() > b.second.images.size();
    if (a.second.points.size() != b.second.points.size()) return a.second.points.size() > b.second.points.size();
    return a.first < b.first;
  });
  SparseModel model = models.front().second;
  if (!all_params) {
    // Refine each camera in the rig's own model, starting from the mapper's simpler one.
    bool converted = false;
    for (auto& [id, camera] : model.cameras) {
      const RigCamera* rig_camera = nullptr;
      for (const auto& [image_id, image] : model.images)
        if (image.camera_id == id)
          for (const auto& i : result.images)
            if (i.image_id == image_id) rig_camera = scan.rig->Find(i.camera);
      if (rig_camera && rig_camera->model != camera.intrinsics.model) {
        camera.intrinsics = ConvertIntrinsics(camera.intrinsics, rig_camera->model);
        converted = true;
      }
    }
    if (converted) {
      t = std::chrono::steady_clock::now();
      const fs::path in = work / "mapped_rig_model", adjusted = work / "refined", text = work / "refined_text";
      WriteSparseModelText(in, model);
      fs::create_directories(adjusted);
      fs::create_directories(text);
      RunLoggedCommand({colmap, "bundle_adjuster", "--input_path", in.string(), "--output_path", adjusted.string(),
                        "--BundleAdjustment.refine_focal_length", "1", "--BundleAdjustment.refine_principal_point", "0",
                        "--BundleAdjustment.refine_extra_params", "1"},
                       work / "bundle_adjuster.log");
      RunLoggedCommand({colmap, "model_converter", "--input_path", adjusted.string(), "--output_path", text.string(), "--output_type", "TXT"}, log);
      model = ReadSparseModelText(text);
      result.ba_initial_px = ParseBaCost(work / "bundle_adjuster.log", "Initial");
      result.ba_final_px = ParseBaCost(work / "bundle_adjuster.log", "Final");
      result.seconds["bundle_adjustment"] = Since(t);
    }
  }
  std::map<int, int> other_model_of;  // image id -> mapper model index
  for (size_t m = 1; m < models.size(); ++m) {
    OtherModel other;
    other.index = models[m].first;
    other.points = models[m].second.points.size();
    for (const auto& [id, image] : models[m].second.images) {
      other.images.push_back(image.name);
      other_model_of[id] = models[m].first;
    }
    spdlog::warn("COLMAP's mapper also built model {} of {} image(s), not tied to the kept one ({} images); its images are not used",
                 other.index, other.images.size(), model.images.size());
    result.other_models.push_back(other);
  }

  std::vector<AlignmentImage> align;
  std::vector<size_t> registered;
  for (size_t k = 0; k < result.images.size(); ++k) {
    SfmImage& image = result.images[k];
    const auto it = model.images.find(image.image_id);
    if (it == model.images.end()) {
      image.reason = other_model_of.count(image.image_id)
                         ? "registered only in the mapper's model " + std::to_string(other_model_of[image.image_id]) +
                               ", which shares no image with the kept (largest) model"
                         : "not registered by COLMAP's mapper (" + std::to_string(image.features) + " SIFT features; too few verified matches to the model)";
      continue;
    }
    const SparseImage& s = it->second;
    if (!EnoughTriangulated(s, o, &image)) continue;
    image.registered = true;
    registered.push_back(k);
    align.push_back({image.capture, image.camera, s.WorldFromCamera()});
  }
  if (registered.size() < 2)
    throw InputError(scan.file, "only " + std::to_string(registered.size()) + " of " + std::to_string(result.images.size()) +
                                    " images registered in COLMAP's mapper model (" + std::to_string(model.points.size()) +
                                    " points): two are needed; the images overlap too little or carry too little texture; nothing was reconstructed");

  // Metric world frame from the scan's cues.
  t = std::chrono::steady_clock::now();
  result.alignment = AlignToWorld(scan, align);
  // Every rig camera, not only the registered ones: the rig adjustment takes every image of the model.
  const bool extrinsics_known = std::all_of(scan.rig->cameras.begin(), scan.rig->cameras.end(),
                                            [](const RigCamera& c) { return c.pod_from_camera.has_value(); });
  if (extrinsics_known) {
    // The rig's relative poses are known and only the intrinsics are not: the mapper's free
    // geometry is weak here (one to three images per unknown camera) and random from run to run
    // (COLMAP seeds its worker threads' RANSAC from the clock): on a 1 x 10 scan its baseline
    // residual ranged 0.9-2.4 % and its scale 1.5 % over six runs. So the model is brought to the
    // metric frame by the cues, then adjusted with the rig held rigid (one pose per height, the
    // relative poses as pod_from_camera gives them) while the intrinsics are refined, as in the
    // calibrated mode; the cues are then measured again on the adjusted model.
    ApplySimilarity(result.alignment.world_from_sfm, &model);
    const fs::path rig_log = work / "rig_bundle_adjuster.log";
    model = RigBundleAdjust(scan, result, model, work, colmap,
                            {"--BundleAdjustment.refine_focal_length", "1", "--BundleAdjustment.refine_principal_point", "0",
                             "--BundleAdjustment.refine_extra_params", "1"},
                            rig_log);
    result.ba_initial_px = ParseBaCost(rig_log, "Initial");
    result.ba_final_px = ParseBaCost(rig_log, "Final");
    result.bundle_adjustment = "mapper_then_rig";
    result.mapper_alignment = result.alignment;
    align.clear();
    for (size_t k : registered) align.push_back({result.images[k].capture, result.images[k].camera, model.images.at(result.images[k].image_id).WorldFromCamera()});
    result.alignment = AlignToWorld(scan, align);
  }
  for (const auto& cue : result.alignment.scale_cues) {
    const double disagreement = std::abs(cue.scale / result.alignment.world_from_sfm.scale - 1.0);
    if (result.alignment.scale_rms_relative > o.max_scale_residual || disagreement > o.max_scale_residual) {
      std::ostringstream why;
      why.precision(3);
      why << "scan '" << scan.scan_id << "': the scale cues of the uncalibrated reconstruction disagree: RMS relative residual "
          << 100 * result.alignment.scale_rms_relative << " %, cue " << cue.name << " off the combined scale by " << 100 * disagreement
          << " % (limit reconstruct.pod.sfm.max_scale_residual = " << 100 * o.max_scale_residual
          << " %): arm_height_m/world_from_pod or pod_from_camera do not match the images; a cloud of doubtful scale is not written";
      throw InputError(scan.file, why.str());
    }
  }
  const Similarity& sim = result.alignment.world_from_sfm;
  ApplySimilarity(sim, &model);
  result.seconds["alignment"] = Since(t);
  for (size_t k : registered) {
    SfmImage& image = result.images[k];
    image.refined_world_from_camera = model.images.at(image.image_id).WorldFromCamera();
    if (image.has_nominal) {
      CompareWithNominal(&image);
    } else {
      // No nominal pose to compare with: the aligned pose is the only one there is.
      image.nominal_world_from_camera = image.refined_world_from_camera;
    }
  }
  spdlog::info("uncalibrated SfM: {} of {} images registered, scale {:.6g} m/unit fixed by {} cue(s) (RMS residual {:.3f} %), gravity by {}",
               registered.size(), result.images.size(), sim.scale, result.alignment.scale_cues.size(),
               100 * result.alignment.scale_rms_relative, result.alignment.gravity_cue);
  result.model = model;
  result.rig_model = model;
  return result;
}

}  // namespace phenopod
