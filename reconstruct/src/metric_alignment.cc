#include "phenopod/reconstruct/metric_alignment.h"

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>

#include "phenopod/core/error.h"

namespace phenopod {

namespace {

constexpr double kPi = 3.14159265358979323846;
// Captures closer than this (metres of arm travel) say nothing about the scale.
constexpr double kMinMotionM = 1e-4;
// The pod must not turn between captures for its motion to be a plain translation.
constexpr double kSameRotationTolerance = 1e-6;
// The arm motion and the optical axis must be at least this far from parallel to fix the heading.
constexpr double kMinHeadingSine = 0.17;  // 10 degrees

struct Pair {
  double sfm = 0, metric = 0;
};

double ScaleOf(const std::vector<Pair>& pairs) {
  double num = 0, den = 0;
  for (const auto& p : pairs) {
    num += p.sfm * p.metric;
    den += p.sfm * p.sfm;
  }
  return den > 0 ? num / den : 0;
}

Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& m) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  return svd.matrixU() * d * svd.matrixV().transpose();
}

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(Eigen::Matrix3d(a.transpose() * b)).angle() * 180.0 / kPi;
}

double AngleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / kPi;
}

// The rotation taking the orthonormal frame built from (primary, secondary) in the SfM frame to
// the one built from the same pair in the world (TRIAD): the primary directions agree exactly,
// the secondary ones as well as the primary allows.
Eigen::Matrix3d Triad(const Eigen::Vector3d& primary_sfm, const Eigen::Vector3d& secondary_sfm,
                      const Eigen::Vector3d& primary_world, const Eigen::Vector3d& secondary_world) {
  auto frame = [](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
    Eigen::Matrix3d f;
    f.col(0) = a.normalized();
    f.col(1) = a.cross(b).normalized();
    f.col(2) = f.col(0).cross(f.col(1));
    return f;
  };
  return frame(primary_world, secondary_world) * frame(primary_sfm, secondary_sfm).transpose();
}

}  // namespace

Eigen::Matrix4d Similarity::ApplyToPose(const Eigen::Matrix4d& world_from_camera) const {
  Eigen::Matrix4d out = Eigen::Matrix4d::Identity();
  out.topLeftCorner<3, 3>() = rotation * world_from_camera.topLeftCorner<3, 3>();
  out.topRightCorner<3, 1>() = Apply(world_from_camera.topRightCorner<3, 1>());
  return out;
}

std::optional<Eigen::Matrix4d> CaptureWorldFromPod(const Capture& capture) {
  if (capture.world_from_pod) return *capture.world_from_pod;
  if (!capture.arm_height_m) return std::nullopt;
  Eigen::Matrix4d world_from_pod;
  // Default mount: pod x -> world x, pod y (down) -> world -z, pod z (forward) -> world +y.
  world_from_pod << 1, 0, 0, 0,  //
      0, 0, 1, 0,                //
      0, -1, 0, *capture.arm_height_m,  //
      0, 0, 0, 1;
  return world_from_pod;
}

Json MetricAlignment::ToJson() const {
  Json cues = Json::array(), fixed_by = Json::array();
  for (const auto& c : scale_cues) {
    cues.push_back({{"cue", c.name}, {"pairs", c.pairs}, {"scale", c.scale}, {"rms_relative", c.rms_relative},
                    {"max_relative", c.max_relative}, {"rms_m", c.rms_m}});
    fixed_by.push_back(c.name);
  }
  const Eigen::Quaterniond q(world_from_sfm.rotation);
  Json gravity = {{"fixed_by", gravity_cue}, {"residual_deg", gravity_residual_deg}};
  if (mean_image_down_deg >= 0) gravity["mean_image_down_vs_pod_down_deg"] = mean_image_down_deg;
  return {{"scale", {{"value", world_from_sfm.scale}, {"fixed_by", fixed_by}, {"rms_relative", scale_rms_relative}, {"cues", cues}}},
          {"gravity", gravity},
          {"heading", {{"fixed_by", heading_cue}}},
          {"origin", {{"fixed_by", origin_cue}, {"rms_m", origin_rms_m}}},
          {"world_from_sfm", {{"scale", world_from_sfm.scale}, {"rotation_qwxyz", {q.w(), q.x(), q.y(), q.z()}},
                              {"translation", {world_from_sfm.translation.x(), world_from_sfm.translation.y(), world_from_sfm.translation.z()}}}},
          {"assumptions", assumptions}};
}

MetricAlignment AlignToWorld(const Scan& scan, const std::vector<AlignmentImage>& images) {
  MetricAlignment out;
  std::map<std::string, size_t> capture_index;
  for (size_t k = 0; k < scan.captures.size(); ++k) capture_index[scan.captures[k].id] = k;
  std::vector<std::optional<Eigen::Matrix4d>> pod(scan.captures.size());
  bool any_world_from_pod = false;
  for (size_t k = 0; k < scan.captures.size(); ++k) {
    pod[k] = CaptureWorldFromPod(scan.captures[k]);
    any_world_from_pod = any_world_from_pod || scan.captures[k].world_from_pod.has_value();
  }
  // by_capture[k][camera] -> index into images
  std::vector<std::map<std::string, size_t>> by_capture(scan.captures.size());
  for (size_t i = 0; i < images.size(); ++i) {
    const auto it = capture_index.find(images[i].capture);
    if (it == capture_index.end()) throw InternalError("AlignToWorld: image of unknown capture " + images[i].capture);
    by_capture[it->second][images[i].camera] = i;
  }
  auto centre = [&](size_t i) -> Eigen::Vector3d { return images[i].sfm_world_from_camera.topRightCorner<3, 1>(); };
  auto rig_t = [&](const std::string& camera) -> const Eigen::Matrix4d* {
    const RigCamera* c = scan.rig ? scan.rig->Find(camera) : nullptr;
    return c && c->pod_from_camera ? &*c->pod_from_camera : nullptr;
  };

  // Scale cues.
  std::vector<Pair> baseline, motion;
  for (size_t k = 0; k < by_capture.size(); ++k) {
    for (auto a = by_capture[k].begin(); a != by_capture[k].end(); ++a) {
      for (auto b = std::next(a); b != by_capture[k].end(); ++b) {
        const Eigen::Matrix4d *ta = rig_t(a->first), *tb = rig_t(b->first);
        if (!ta || !tb) continue;
        const double metric = (ta->topRightCorner<3, 1>() - tb->topRightCorner<3, 1>()).norm();
        if (metric < kMinMotionM) continue;
        baseline.push_back({(centre(a->second) - centre(b->second)).norm(), metric});
      }
    }
  }
  // Arm motion between every two posed captures, per camera seen in both.
  struct Motion {
    Eigen::Vector3d sfm, world;
  };
  std::vector<Motion> motions;
  for (size_t k = 0; k < pod.size(); ++k) {
    for (size_t l = k + 1; l < pod.size(); ++l) {
      if (!pod[k] || !pod[l]) continue;
      const bool same_rotation = (pod[k]->topLeftCorner<3, 3>() - pod[l]->topLeftCorner<3, 3>()).norm() < kSameRotationTolerance;
      for (const auto& [camera, i] : by_capture[k]) {
        const auto j = by_capture[l].find(camera);
        if (j == by_capture[l].end()) continue;
        Eigen::Vector3d world;
        if (const Eigen::Matrix4d* t = rig_t(camera)) {
          world = (*pod[l] * t->col(3) - *pod[k] * t->col(3)).head<3>();
        } else if (same_rotation) {
          world = pod[l]->topRightCorner<3, 1>() - pod[k]->topRightCorner<3, 1>();
        } else {
          continue;  // the pod turned and the camera's place in it is unknown
        }
        if (world.norm() < kMinMotionM) continue;
        const Eigen::Vector3d sfm = centre(j->second) - centre(i);
        motion.push_back({sfm.norm(), world.norm()});
        if (same_rotation) motions.push_back({sfm, world});
      }
    }
  }
  if (baseline.empty() && motion.empty()) {
    std::ostringstream why;
    why << "scan '" << scan.scan_id << "': no cue fixes the metric scale of the uncalibrated reconstruction ("
        << images.size() << " registered image(s)): ";
    why << (scan.rig && std::none_of(scan.rig->cameras.begin(), scan.rig->cameras.end(), [](const RigCamera& c) { return c.pod_from_camera.has_value(); })
                ? scan.rig->file.filename().string() + " has no pod_from_camera (no known baseline)"
                : "no two registered cameras of one capture have a known pod_from_camera");
    why << ", and no camera registered at two arm heights with different arm_height_m/world_from_pod (no arm motion); "
           "a cloud of unknown scale is not written. Give the rig's pod_from_camera, or scan at two or more arm heights";
    throw InputError(scan.file, why.str());
  }
  std::vector<Pair> all = baseline;
  all.insert(all.end(), motion.begin(), motion.end());
  const double s = ScaleOf(all);
  if (!(s > 0) || !std::isfinite(s)) throw InputError(scan.file, "scan '" + scan.scan_id + "': the SfM camera centres coincide; the scale cannot be fixed");
  // Relative to the RMS metric distance (not per pair): a 1 mm error on a 4 cm baseline is the
  // SfM's noise, not a wrong scale, and weighs as little as it does in the least squares.
  auto residuals = [&](const std::vector<Pair>& pairs, ScaleCue* cue) {
    double sum_metric = 0, sum_m = 0, max = 0;
    for (const auto& p : pairs) {
      sum_metric += p.metric * p.metric;
      sum_m += (s * p.sfm - p.metric) * (s * p.sfm - p.metric);
      max = std::max(max, std::abs((s * p.sfm - p.metric) / p.metric));
    }
    cue->pairs = pairs.size();
    cue->scale = ScaleOf(pairs);
    cue->rms_relative = std::sqrt(sum_m / sum_metric);
    cue->rms_m = std::sqrt(sum_m / pairs.size());
    cue->max_relative = max;
  };
  if (!baseline.empty()) {
    ScaleCue c;
    c.name = "rig_baseline";
    residuals(baseline, &c);
    out.scale_cues.push_back(c);
  }
  if (!motion.empty()) {
    ScaleCue c;
    c.name = "arm_motion";
    residuals(motion, &c);
    out.scale_cues.push_back(c);
  }
  {
    ScaleCue combined;
    residuals(all, &combined);
    out.scale_rms_relative = combined.rms_relative;
  }
  out.world_from_sfm.scale = s;

  // Rotation.
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  std::vector<std::pair<Eigen::Matrix3d, Eigen::Matrix3d>> predicted;  // (target, sfm)
  for (size_t k = 0; k < by_capture.size(); ++k) {
    if (!pod[k]) continue;
    for (const auto& [camera, i] : by_capture[k]) {
      const Eigen::Matrix4d* t = rig_t(camera);
      if (!t) continue;
      const Eigen::Matrix3d target = pod[k]->topLeftCorner<3, 3>() * t->topLeftCorner<3, 3>();
      const Eigen::Matrix3d r = images[i].sfm_world_from_camera.topLeftCorner<3, 3>();
      sum += target * r.transpose();
      predicted.push_back({target, r});
    }
  }
  Eigen::Matrix3d rotation;
  if (!predicted.empty()) {
    rotation = NearestRotation(sum);
    double sq = 0;
    for (const auto& [target, r] : predicted) sq += std::pow(AngleDeg(Eigen::Matrix3d(rotation * r), target), 2);
    out.gravity_residual_deg = std::sqrt(sq / predicted.size());
    out.gravity_cue = out.heading_cue = "rig_orientation";
  } else {
    if (motions.empty())
      throw InputError(scan.file, "scan '" + scan.scan_id + "': gravity cannot be fixed: the rig has no pod_from_camera and no camera "
                                  "registered at two arm heights; a cloud that is not z-up is not written");
    // Every motion is oriented like the first one, so motions up and down add up.
    const Eigen::Vector3d reference = motions.front().world.normalized();
    Eigen::Vector3d up_sfm = Eigen::Vector3d::Zero(), up_world = Eigen::Vector3d::Zero();
    for (const auto& m : motions) {
      const double sign = m.world.dot(reference) < 0 ? -1.0 : 1.0;
      up_sfm += sign * m.sfm.normalized();
      up_world += sign * m.world.normalized();
    }
    Eigen::Vector3d forward_sfm = Eigen::Vector3d::Zero(), forward_world = Eigen::Vector3d::Zero();
    for (size_t k = 0; k < by_capture.size(); ++k) {
      if (!pod[k]) continue;
      for (const auto& [camera, i] : by_capture[k]) {
        forward_sfm += images[i].sfm_world_from_camera.topLeftCorner<3, 3>().col(2);
        forward_world += pod[k]->topLeftCorner<3, 3>().col(2);
      }
    }
    if (up_sfm.normalized().cross(forward_sfm.normalized()).norm() < kMinHeadingSine ||
        up_world.normalized().cross(forward_world.normalized()).norm() < kMinHeadingSine)
      throw InputError(scan.file, "scan '" + scan.scan_id + "': the cameras look along the arm's motion, so the heading about it cannot be "
                                  "fixed without the rig's pod_from_camera");
    rotation = Triad(up_sfm, forward_sfm, up_world, forward_world);
    double sq = 0;
    for (const auto& m : motions) sq += std::pow(AngleDeg(Eigen::Vector3d(rotation * m.sfm), m.world), 2);
    out.gravity_residual_deg = std::sqrt(sq / motions.size());
    out.gravity_cue = "arm_motion";
    Eigen::Vector3d down_sfm = Eigen::Vector3d::Zero(), down_world = Eigen::Vector3d::Zero();
    for (size_t k = 0; k < by_capture.size(); ++k) {
      if (!pod[k]) continue;
      for (const auto& [camera, i] : by_capture[k]) {
        down_sfm += images[i].sfm_world_from_camera.topLeftCorner<3, 3>().col(1);
        down_world += pod[k]->topLeftCorner<3, 3>().col(1);
      }
    }
    out.mean_image_down_deg = AngleDeg(Eigen::Vector3d(rotation * down_sfm), down_world);
    out.heading_cue = "mean_optical_axis";
    out.assumptions.push_back("heading: the rig's cameras look, on average, along the pod's forward (z) axis");
  }
  out.world_from_sfm.rotation = rotation;

  // Translation.
  std::vector<std::pair<Eigen::Vector3d, Eigen::Vector3d>> centres;  // (target, scaled and rotated sfm)
  for (size_t k = 0; k < by_capture.size(); ++k) {
    if (!pod[k]) continue;
    for (const auto& [camera, i] : by_capture[k])
      if (const Eigen::Matrix4d* t = rig_t(camera)) centres.push_back({(*pod[k] * t->col(3)).head<3>(), s * rotation * centre(i)});
  }
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  if (!centres.empty()) {
    for (const auto& [target, x] : centres) translation += target - x;
    translation /= static_cast<double>(centres.size());
    double sq = 0;
    for (const auto& [target, x] : centres) sq += (x + translation - target).squaredNorm();
    out.origin_rms_m = std::sqrt(sq / centres.size());
  } else {
    // Each camera's mean offset from the pod origin (the pod does not turn between captures);
    // the offsets of the rig's cameras average to zero about the pod origin.
    std::map<std::string, std::vector<Eigen::Vector3d>> offsets;
    for (size_t k = 0; k < by_capture.size(); ++k) {
      if (!pod[k]) continue;
      for (const auto& [camera, i] : by_capture[k]) offsets[camera].push_back(s * rotation * centre(i) - pod[k]->topRightCorner<3, 1>());
    }
    if (offsets.empty()) throw InputError(scan.file, "scan '" + scan.scan_id + "': no registered image belongs to a capture with world_from_pod or arm_height_m");
    std::map<std::string, Eigen::Vector3d> mean;
    for (const auto& [camera, list] : offsets) {
      Eigen::Vector3d m = Eigen::Vector3d::Zero();
      for (const auto& o : list) m += o;
      mean[camera] = m / static_cast<double>(list.size());
      translation -= mean[camera];
    }
    translation /= static_cast<double>(mean.size());
    double sq = 0;
    size_t n = 0;
    for (const auto& [camera, list] : offsets)
      for (const auto& o : list) {
        sq += (o - mean[camera]).squaredNorm();
        ++n;
      }
    out.origin_rms_m = std::sqrt(sq / n);
    out.assumptions.push_back("origin: the pod origin is the centroid of the rig's cameras (origin rms_m: how far each camera strays from "
                              "its mean place in the pod across captures)");
  }
  out.world_from_sfm.translation = translation;
  out.origin_cue = any_world_from_pod ? "world_from_pod" : "arm_height_m";
  if (!any_world_from_pod)
    out.assumptions.push_back("no world_from_pod: default mount, the pod at x = y = 0 looking along +y at z = arm_height_m");
  return out;
}

}  // namespace phenopod
