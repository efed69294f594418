// `segment crop`: the row pass, frame by frame, then plants merged across frames (crop.h).
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>
#include <sstream>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/geometry.h"
#include "phenopod/core/parallel.h"
#include "phenopod/core/scan.h"
#include "phenopod/core/stage.h"
#include "phenopod/segment/crop_stage.h"

namespace phenopod::crop {
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;

std::string Fixed(double v, int digits) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}

void WritePng(const fs::path& path, const cv::Mat& image) {
  std::vector<uchar> bytes;
  if (!cv::imencode(".png", image, bytes, {cv::IMWRITE_PNG_COMPRESSION, 3}))
    throw InternalError(path.string() + ": PNG encoding failed");
  WriteFileAtomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace

// The camera pose of a capture: its `world_from_camera` in scan.json, else the mount (height,
// tilt towards +y about the image x axis) moved along the cart's direction by speed * t_s.
Eigen::Matrix4d CapturePose(const Scan& scan, size_t index) {
  const Json& c = scan.raw["captures"][index];
  if (c.contains("world_from_camera")) {
    const auto& m = c["world_from_camera"];
    if (!m.is_array() || m.size() != 16)
      throw InputError(scan.file, "captures[" + std::to_string(index) + "].world_from_camera: expected 16 numbers");
    std::vector<double> v;
    for (const auto& x : m) {
      if (!x.is_number()) throw InputError(scan.file, "captures[" + std::to_string(index) + "].world_from_camera: expected numbers");
      v.push_back(x.get<double>());
    }
    return MatrixFromRowMajor(v);
  }
  if (!scan.mount || !c.contains("t_s") || !c["t_s"].is_number() || !scan.raw.contains("cart") ||
      !scan.raw["cart"].contains("speed_mps") || !scan.raw["cart"]["speed_mps"].is_number())
    throw InputError(scan.file, "captures[" + std::to_string(index) + "]: no world_from_camera, and no t_s with cart.speed_mps to place the frame along the row");
  const double t = scan.mount->tilt_deg * kPi / 180, h = scan.mount->height_m;
  const double x = c["t_s"].get<double>() * scan.raw["cart"]["speed_mps"].get<double>();
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 1>(0, 0) = Eigen::Vector3d(1, 0, 0);
  m.block<3, 1>(0, 1) = Eigen::Vector3d(0, -std::cos(t), -std::sin(t));
  m.block<3, 1>(0, 2) = Eigen::Vector3d(0, std::sin(t), -std::cos(t));
  m.block<3, 1>(0, 3) = Eigen::Vector3d(x, -h * std::tan(t), h);
  return m;
}

std::vector<Detection> FindDetections(const Frame& frame, const FrameResult& r, const Eigen::Matrix4d& pose,
                                      const CropOptions& o) {
  const int w = frame.width, h = frame.height;
  std::vector<uint8_t> crop(r.labels.size());
  for (size_t i = 0; i < crop.size(); ++i) crop[i] = r.labels[i] == 6;
  cv::Mat labels, stats, centroids;
  const int count = cv::connectedComponentsWithStats(cv::Mat(h, w, CV_8U, crop.data()), labels, stats, centroids, 8, CV_32S);
  std::vector<std::vector<int32_t>> pixels(static_cast<size_t>(count));
  const int32_t* lab = labels.ptr<int32_t>(0);
  for (size_t i = 0; i < crop.size(); ++i)
    if (lab[i] > 0) pixels[static_cast<size_t>(lab[i])].push_back(static_cast<int32_t>(i));
  std::vector<Detection> out;
  const Eigen::Matrix3d rot = pose.topLeftCorner<3, 3>();
  const Eigen::Vector3d up_cam = rot.row(2).transpose();
  const double f = r.focal_px > 0 ? r.focal_px : 223.0;
  for (int c = 1; c < count; ++c) {
    const auto& px = pixels[static_cast<size_t>(c)];
    if (static_cast<double>(px.size()) < o.min_detection_px) continue;
    Detection d;
    d.pixels = static_cast<int>(px.size());
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    std::vector<float> heights;
    double su = 0, sv = 0;
    for (int32_t i : px) {
      const Eigen::Vector3d p(frame.x[static_cast<size_t>(i)], frame.y[static_cast<size_t>(i)], frame.z[static_cast<size_t>(i)]);
      sum += pose.topLeftCorner<3, 3>() * p + pose.topRightCorner<3, 1>();
      heights.push_back(r.height_m[static_cast<size_t>(i)]);
      // Horizontal area of the surface seen through the pixel (a level leaf): (z/f)^2 cos(alpha)
      // / |ray . up| = (z/f)^2 z / |p . up|, the denominator bounded for grazing rays.
      const double denom = std::max(std::abs(p.dot(up_cam)), 0.2 * p.norm());
      d.area_m2 += (p.z() / f) * (p.z() / f) * p.z() / denom;
      su += i % w + 0.5;
      sv += i / w + 0.5;
    }
    d.centroid = sum / static_cast<double>(px.size());
    d.u = su / px.size();
    d.v = sv / px.size();
    std::sort(heights.begin(), heights.end());
    d.height_m = heights[std::min(heights.size() - 1, static_cast<size_t>(0.95 * heights.size()))];
    const int left = stats.at<int>(c, cv::CC_STAT_LEFT), width = stats.at<int>(c, cv::CC_STAT_WIDTH);
    d.touches_border = left == 0 || left + width >= w;
    out.push_back(d);
  }
  return out;
}

std::vector<PlantRow> MergeDetections(const std::vector<Detection>& detections, double merge_m) {
  // Largest first, each joins the nearest plant within merge_m (by its running centre), else
  // starts one. Centres and traits prefer detections that do not touch the left/right border.
  std::vector<size_t> order(detections.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    if (detections[a].touches_border != detections[b].touches_border) return !detections[a].touches_border;
    return detections[a].pixels > detections[b].pixels;
  });
  struct Cluster {
    Eigen::Vector2d sum = Eigen::Vector2d::Zero();
    double weight = 0;
    std::vector<size_t> members;
    Eigen::Vector2d centre() const { return sum / weight; }
  };
  std::vector<Cluster> clusters;
  for (size_t k : order) {
    const Detection& d = detections[k];
    const Eigen::Vector2d p = d.centroid.head<2>();
    int best = -1;
    double best_d = merge_m;
    for (size_t c = 0; c < clusters.size(); ++c) {
      const double dist = (clusters[c].centre() - p).norm();
      if (dist <= best_d) best_d = dist, best = static_cast<int>(c);
    }
    if (best < 0) {
      clusters.emplace_back();
      best = static_cast<int>(clusters.size() - 1);
    }
    Cluster& c = clusters[static_cast<size_t>(best)];
    c.members.push_back(k);
    // Border-touching views only place a plant that no full view saw.
    const double wgt = d.touches_border ? (c.weight > 0 ? 0.0 : 1e-3) : 1.0;
    c.sum += wgt * p;
    c.weight += wgt;
    if (c.weight == 0) c.weight = 1e-12, c.sum = p * 1e-12;
  }
  std::vector<PlantRow> rows;
  for (const auto& c : clusters) {
    PlantRow r;
    const Eigen::Vector2d centre = c.centre();
    r.x_m = centre.x();
    r.y_m = centre.y();
    std::vector<double> areas, heights;
    std::vector<int> frames;
    bool any_full = false;
    for (size_t k : c.members) any_full |= !detections[k].touches_border;
    for (size_t k : c.members) {
      frames.push_back(detections[k].frame);
      if (any_full && detections[k].touches_border) continue;
      areas.push_back(detections[k].area_m2);
      heights.push_back(detections[k].height_m);
    }
    std::sort(frames.begin(), frames.end());
    r.frames = static_cast<int>(std::unique(frames.begin(), frames.end()) - frames.begin());
    auto median = [](std::vector<double> v) {
      std::sort(v.begin(), v.end());
      return v.empty() ? 0.0 : v[v.size() / 2];
    };
    // A plant split into several components in one frame: its frame area is their sum.
    std::map<int, double> per_frame;
    for (size_t k : c.members)
      if (!(any_full && detections[k].touches_border)) per_frame[detections[k].frame] += detections[k].area_m2;
    std::vector<double> frame_areas;
    for (const auto& kv : per_frame) frame_areas.push_back(kv.second);
    r.area_m2 = median(frame_areas);
    r.height_m = median(heights);
    rows.push_back(r);
  }
  std::sort(rows.begin(), rows.end(), [](const PlantRow& a, const PlantRow& b) { return a.x_m < b.x_m; });
  return rows;
}

fs::path ScanOfWork(const fs::path& work) {
  const Json marker = RequireCompleteStage(work, "reconstruct");
  const fs::path rdir = work / "reconstruct";
  if (marker.contains("fingerprint") && marker["fingerprint"].contains("inputs"))
    for (const auto& item : marker["fingerprint"]["inputs"].items())
      if (fs::path(item.key()).filename() == "scan.json") return (rdir / item.key()).lexically_normal();
  throw InputError(StageMarkerPath(rdir, "reconstruct"), "names no scan.json among its inputs; pass --scan");
}

void RunCropStage(const CropRequest& q) {
  if (q.work.empty()) throw UsageError("--in is required");
  const Json marker = RequireCompleteStage(q.work, "reconstruct");
  const fs::path rdir = q.work / "reconstruct";
  const fs::path marker_file = StageMarkerPath(rdir, "reconstruct");
  const Json& figures = marker.value("figures", Json::object());
  if (figures.value("method", std::string()) != "tof_ingest")
    throw InputError(marker_file, "not the ingest of a tof scan (figures.method is " +
                                      DescribeJson(figures.value("method", Json())) + "); segment crop needs kind: tof");
  const fs::path scan_file = q.scan.empty() ? ScanOfWork(q.work) : q.scan;
  const Scan scan = LoadScan(scan_file);
  if (scan.kind != ScanKind::kTof) throw InputError(scan.file, "kind is not tof");
  Crop crop;
  if (!q.crop.empty()) {
    if (!ParseCrop(q.crop, &crop)) throw UsageError("--crop '" + q.crop + "': must be one of broccoli|greenbean");
    Crop scan_crop;
    if (ParseCrop(scan.crop, &scan_crop) && scan_crop != crop)
      spdlog::warn("--crop {} overrides the scan's crop '{}'", q.crop, scan.crop);
  } else if (!ParseCrop(scan.crop, &crop)) {
    throw InputError(scan.file, "field 'crop': expected \"broccoli\" or \"greenbean\" for segment crop, found \"" + scan.crop + "\" (or pass --crop)");
  }
  const CropOptions& o = q.options;

  // Frames: the ingest's outputs, in capture order. A missing one is skipped (listed), not fatal.
  struct Item {
    std::string id;
    fs::path pcd;
    size_t capture = 0;
  };
  std::vector<Item> items;
  std::vector<std::pair<std::string, std::string>> skipped;
  for (size_t c = 0; c < scan.captures.size(); ++c) {
    Item it{scan.captures[c].id, rdir / "frames" / (scan.captures[c].id + ".pcd"), c};
    std::error_code ec;
    if (!fs::exists(it.pcd, ec)) {
      skipped.emplace_back(it.id, it.pcd.string() + ": missing (the ingest wrote no such frame)");
      continue;
    }
    items.push_back(it);
  }
  StageSpec spec;
  spec.name = "crop";
  spec.out_dir = q.work / "segment" / "crop";
  spec.inputs = {marker_file, scan.file};
  for (const auto& it : items) spec.inputs.push_back(it.pcd);
  spec.outputs = {"crops.csv", "detections.csv", "frames.csv"};
  spec.config = OptionsJson(o);
  spec.config["crop_name"] = CropName(crop);
  spec.command_line = q.command_line;
  spec.force = q.force;
  StageRun run(spec);
  if (!run.Prepare()) return;
  // Strict mode fails only now, once Prepare has removed the old marker: nothing looks complete.
  if (!o.skip_bad_frames && !skipped.empty())
    throw InputError(rdir / "frames" / (skipped.front().first + ".pcd"), "missing (the ingest wrote no such frame)");

  struct Result {
    bool ok = false;
    std::string error;
    Frame frame;
    FrameResult r;
    Eigen::Matrix4d pose;
  };
  std::vector<Result> results(items.size());
  ParallelFor(static_cast<int>(items.size()), [&](int k) {
    Result& res = results[static_cast<size_t>(k)];
    try {
      res.pose = CapturePose(scan, items[static_cast<size_t>(k)].capture);
      res.frame = ReadFrame(items[static_cast<size_t>(k)].pcd, o);
      res.r = ProcessFrame(res.frame, crop, res.pose, o);
      // The features step may invalidate sparse points; keep the frame consistent with labels.
      for (size_t i = 0; i < res.frame.size(); ++i)
        if (res.r.labels[i] == 0) res.frame.valid[i] = 0;
      res.ok = true;
    } catch (const InputError& e) {
      if (!o.skip_bad_frames) throw;
      res.error = e.what();
    }
  });
  // Across frames: the pass's frames in capture order, linked by the cart motion.
  {
    std::vector<PassFrame> pass;
    double focal = 0;
    for (auto& res : results)
      if (res.ok) {
        pass.push_back({&res.frame, &res.r, res.pose});
        focal = std::max(focal, res.r.focal_px);
      }
    PinholeIntrinsics k{focal, focal, o.frame_width / 2.0, o.frame_height / 2.0};
    // The rig's pinhole, when the scan has one, rather than the focal estimated from the cloud.
    if (scan.rig && scan.rig->cameras.size() == 1 && scan.rig->cameras[0].params) {
      const RigCamera& cam = scan.rig->cameras[0];
      const std::vector<double>& p = *cam.params;
      if (cam.model == CameraModel::kPinhole && p.size() == 4) k = {p[0], p[1], p[2], p[3]};
      else if (cam.model == CameraModel::kSimplePinhole && p.size() == 3) k = {p[0], p[0], p[1], p[2]};
    }
    if (!pass.empty() && k.fx > 0) {
      const TrackSummary t = ConfirmAcrossFrames(pass, crop, k, o);
      spdlog::info("across frames: {} tracks, {} components relabelled weed", t.tracks, t.rejected_components);
    }
  }
  std::vector<Detection> detections;
  std::ostringstream frames_csv, det_csv;
  frames_csv << "frame,status,crop_px,weed_px,soil_px,invalid_px,detections,ms,message\n";
  det_csv << "frame,detection,x_m,y_m,z_m,u_px,v_px,pixels,area_cm2,height_cm,touches_border\n";
  double ms = 0;
  int processed = 0;
  for (size_t k = 0; k < items.size(); ++k) {
    Result& res = results[k];
    const std::string& id = items[k].id;
    if (!res.ok) {
      spdlog::warn("skipped frame {}: {}", id, res.error);
      skipped.emplace_back(id, res.error);
      continue;
    }
    ++processed;
    ms += res.r.times.total;
    const int w = res.frame.width, h = res.frame.height;
    cv::Mat labels(h, w, CV_8U, res.r.labels.data());
    WritePng(run.Output(id + ".labels.png"), labels);
    if (o.write_clouds) {
      PcdCloud cloud;
      cloud.width = static_cast<uint32_t>(w);
      cloud.height = static_cast<uint32_t>(h);
      cloud.field_names = {"x", "y", "z", "intensity", "label"};
      cloud.fields.assign(5, std::vector<double>(res.frame.size()));
      for (size_t i = 0; i < res.frame.size(); ++i) {
        cloud.fields[0][i] = res.frame.x[i];
        cloud.fields[1][i] = res.frame.y[i];
        cloud.fields[2][i] = res.frame.z[i];
        cloud.fields[3][i] = res.frame.amplitude[i];
        cloud.fields[4][i] = res.r.labels[i];
      }
      WritePcd(run.Output(id + ".labels.pcd"), cloud, PcdEncoding::kBinary);
    }
    std::vector<Detection> ds = FindDetections(res.frame, res.r, res.pose, o);
    int counts[7] = {0, 0, 0, 0, 0, 0, 0};
    for (uint8_t l : res.r.labels) ++counts[std::min<int>(l, 6)];
    frames_csv << id << ",ok," << counts[6] << "," << counts[5] << "," << counts[3] << "," << counts[0] << ","
               << ds.size() << "," << Fixed(res.r.times.total, 3) << ",\n";
    for (size_t d = 0; d < ds.size(); ++d) {
      ds[d].frame = static_cast<int>(k);
      const Detection& x = ds[d];
      det_csv << id << "," << d + 1 << "," << Fixed(x.centroid.x(), 4) << "," << Fixed(x.centroid.y(), 4) << ","
              << Fixed(x.centroid.z(), 4) << "," << Fixed(x.u, 1) << "," << Fixed(x.v, 1) << "," << x.pixels << ","
              << Fixed(x.area_m2 * 1e4, 1) << "," << Fixed(x.height_m * 100, 1) << "," << (x.touches_border ? 1 : 0) << "\n";
      detections.push_back(x);
    }
  }
  for (const auto& s : skipped) {
    std::string msg = s.second;
    std::replace(msg.begin(), msg.end(), ',', ';');
    std::replace(msg.begin(), msg.end(), '\n', ' ');
    frames_csv << s.first << ",skipped,,,,,,," << msg << "\n";
  }
  const size_t total = scan.captures.size();
  if (processed == 0 || static_cast<double>(skipped.size()) > o.max_skipped_fraction * total) {
    std::string list;
    for (const auto& s : skipped) list += (list.empty() ? "" : "; ") + s.second;
    throw InputError(scan.file, std::to_string(skipped.size()) + " of " + std::to_string(total) +
                                    " frames are bad (more than segment.crop.max_skipped_fraction): " + list);
  }
  const double merge = crop == Crop::kBroccoli ? o.broccoli_merge_m : o.greenbean_merge_m;
  const std::vector<PlantRow> plants = MergeDetections(detections, merge);
  std::ostringstream csv;
  csv << "scan_id,plot,plant,x_m,y_m,frames,area_cm2,height_cm\n";
  for (size_t p = 0; p < plants.size(); ++p)
    csv << scan.scan_id << "," << scan.plot << "," << p + 1 << "," << Fixed(plants[p].x_m, 3) << "," << Fixed(plants[p].y_m, 3)
        << "," << plants[p].frames << "," << Fixed(plants[p].area_m2 * 1e4, 1) << "," << Fixed(plants[p].height_m * 100, 1) << "\n";
  WriteFileAtomic(run.Output("detections.csv"), det_csv.str());
  WriteFileAtomic(run.Output("frames.csv"), frames_csv.str());
  WriteFileAtomic(run.Output("crops.csv"), csv.str());
  double spacing = 0;
  for (size_t p = 1; p < plants.size(); ++p) spacing += plants[p].x_m - plants[p - 1].x_m;
  Json skipped_json = Json::array();
  for (const auto& s : skipped) skipped_json.push_back({{"frame", s.first}, {"error", s.second}});
  spdlog::info("segment crop ({}): {} frames, {} skipped, {} detections, {} plants, {:.2f} ms per frame",
               CropName(crop), processed, skipped.size(), detections.size(), plants.size(), processed ? ms / processed : 0.0);
  run.Complete({{"crop", CropName(crop)}, {"frames", processed}, {"skipped", skipped_json},
                {"detections", detections.size()}, {"plants", plants.size()},
                {"mean_spacing_m", plants.size() > 1 ? spacing / (plants.size() - 1) : 0.0},
                {"ms_per_frame", processed ? ms / processed : 0.0}});
}

}  // namespace phenopod::crop
