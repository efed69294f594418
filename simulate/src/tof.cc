// The ToF sensor model and the row-pass scan writer (tof.h).
#include "phenopod/simulate/tof.h"

#include "phenopod/simulate/scan_folder.h"

#include <unistd.h>

#include <Eigen/Geometry>
#include <chrono>
#include <cmath>
#include <opencv2/imgcodecs.hpp>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/camera_model.h"
#include "phenopod/core/config_subtree.h"
#include "phenopod/core/error.h"
#include "phenopod/core/geometry.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/parallel.h"
#include "phenopod/core/pcd.h"
#include "phenopod/simulate/appearance.h"
#include "phenopod/simulate/random.h"
#include "phenopod/simulate/render.h"

namespace phenopod::sim {
namespace fs = std::filesystem;

const char* TofCropName(TofCrop crop) { return crop == TofCrop::kBroccoli ? "broccoli" : "greenbean"; }

TofCrop ParseTofCrop(const std::string& name) {
  if (name == "broccoli") return TofCrop::kBroccoli;
  if (name == "greenbean") return TofCrop::kGreenBean;
  throw UsageError("--crop '" + name + "': must be one of broccoli|greenbean");
}

void TofSimOptions::Declare(OptionSet& s) {
  s.Add("tof.width", &width, "ToF image width, px", InRange(16, 4096));
  s.Add("tof.height", &height, "ToF image height, px", InRange(16, 4096));
  s.Add("tof.focal_px", &focal_px, "focal length, px", GreaterThan(0.0));
  s.Add("tof.mount_height_m", &mount_height_m, "camera height above the ground, m", InRange(0.3, 3.0));
  s.Add("tof.tilt_deg", &tilt_deg, "optical axis from vertical towards the row, deg", InRange(0.0, 60.0));
  s.Add("tof.speed_mps", &speed_mps, "pushcart speed along the row, m/s", GreaterThan(0.0));
  s.Add("tof.frame_interval_s", &frame_interval_s, "time between frames, s", GreaterThan(0.0));
  s.Add("tof.subpixels", &subpixels, "rays per pixel along each axis (flying pixels)", InRange(1, 5));
  s.Add("tof.amplitude_gain", &amplitude_gain, "amplitude of reflectance 1 at normal incidence and 1 m", GreaterThan(0.0));
  s.Add("tof.illumination_falloff", &illumination_falloff, "LED field falls off as cos(off-axis)^this", InRange(0.0, 10.0));
  s.Add("tof.depth_sigma_m", &depth_sigma_m, "range noise at the reference amplitude, m", AtLeast(0.0));
  s.Add("tof.sigma_reference", &sigma_reference, "reference amplitude, fraction of full scale", InRange(0.01, 1.0));
  s.Add("tof.sigma_exponent", &sigma_exponent, "noise grows as (reference/amplitude)^this", InRange(0.0, 3.0));
  s.Add("tof.max_sigma_m", &max_sigma_m, "range noise cap, m", AtLeast(0.0));
  s.Add("tof.sun_fraction", &sun_fraction, "image area under direct sun", InRange(0.0, 1.0));
  s.Add("tof.sun_noise_factor", &sun_noise_factor, "range noise multiplier under sun", AtLeast(1.0));
  s.Add("tof.sun_saturation", &sun_saturation, "probability that a sunlit pixel saturates", InRange(0.0, 1.0));
  s.Add("tof.saturated_fraction", &saturated_fraction, "saturated pixels elsewhere (fraction)", InRange(0.0, 1.0));
  s.Add("tof.outlier_fraction", &outlier_fraction, "sparse outliers along the ray (fraction)", InRange(0.0, 1.0));
  s.Add("tof.row_length_m", &row_length_m, "crop row covered by the pass, m", InRange(0.1, 100.0));
  s.Add("tof.broccoli_spacing_m", &broccoli_spacing_m, "in-row distance of broccoli plants, m", InRange(0.1, 2.0));
  AddRange(s, "tof.broccoli_height_m", &broccoli_height_m, "broccoli plant height, m", InRange(0.05, 1.0));
  s.Add("tof.greenbean_spacing_m", &greenbean_spacing_m, "in-row distance of green-bean plants, m", InRange(0.02, 1.0));
  AddRange(s, "tof.greenbean_height_m", &greenbean_height_m, "green-bean plant height, m", InRange(0.05, 1.0));
  s.Add("tof.weed_density_m2", &weed_density_m2, "weed plants per square metre", InRange(0.0, 500.0));
  s.Add("tof.occluding_weed_probability", &occluding_weed_probability, "chance of a tall weed within a crop canopy", InRange(0.0, 1.0));
  s.Add("tof.soil_roughness_m", &soil_roughness_m, "soil height noise amplitude, m", InRange(0.0, 0.1));
  s.Add("tof.clod_height_m", &clod_height_m, "largest clod height, m", InRange(0.0, 0.2));
}

TofSimOptions LoadTofSimOptions(const std::string& config_file, const std::vector<std::string>& overrides) {
  return LoadOptionsSubtree<TofSimOptions>("tof", config_file, overrides);
}

namespace {

constexpr double kPi = 3.14159265358979323846;

// Near-infrared (850 nm) reflectance of what a ray hit: leaves reflect strongly, crops a little
// more than weeds (waxy, healthy, large), soil weakly; a texture and a per-instance factor vary it.
double Reflectance(Label label, int32_t code, TofCrop crop, const Eigen::Vector3d& p, uint32_t seed) {
  // Green leaves all reflect strongly in the NIR; weeds only a little less than the crops, so
  // amplitude alone does not separate them (the paper's Otsu failure).
  double base = 0.25;
  if (label == Label::kCrop) base = crop == TofCrop::kBroccoli ? 0.58 : 0.55;
  else if (label == Label::kWeed) base = code == 1 ? 0.44 : code == 2 ? 0.52 : code == 3 ? 0.48 : 0.50;
  const uint32_t h = static_cast<uint32_t>(code) * 2654435761u + seed;
  const double instance = 0.92 + 0.16 * ((h >> 8) % 1000) / 1000.0;
  const double tex = ValueNoise3(static_cast<float>(p.x() * 60), static_cast<float>(p.y() * 60), static_cast<float>(p.z() * 60), seed + 3);
  return base * instance * (0.88 + 0.24 * tex);
}

Eigen::Matrix4d CameraPose(const TofSimOptions& o, double x) {
  const double t = o.tilt_deg * kPi / 180;
  Eigen::Matrix3d r;
  r.col(0) = Eigen::Vector3d(1, 0, 0);
  r.col(1) = Eigen::Vector3d(0, -std::cos(t), -std::sin(t));
  r.col(2) = Eigen::Vector3d(0, std::sin(t), -std::cos(t));
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = r;
  m.topRightCorner<3, 1>() = Eigen::Vector3d(x, -o.mount_height_m * std::tan(t), o.mount_height_m);
  return m;
}

CameraIntrinsics Pinhole(int w, int h, double f) {
  CameraIntrinsics c;
  c.model = CameraModel::kPinhole;
  c.width = w;
  c.height = h;
  c.params = {f, f, w / 2.0, h / 2.0};
  return c;
}

struct TofFrame {
  PcdCloud cloud;
  cv::Mat labels;     // CV_8U
  cv::Mat instances;  // CV_16U
};

TofFrame SimulateFrame(const TofScene& scene, const TofSimOptions& o, const Eigen::Matrix4d& world_from_camera,
                       uint32_t seed, Rng rng) {
  const int s = o.subpixels, w = o.width, h = o.height;
  const CameraIntrinsics lo = Pinhole(w, h, o.focal_px);
  const CameraIntrinsics hi = Pinhole(w * s, h * s, o.focal_px * s);
  RenderSettings settings;
  settings.supersample = 1;
  const RenderResult r = Render(scene.mesh, hi, world_from_camera, settings);

  // Sun patches: low-frequency noise over the image, thresholded at the sunlit fraction.
  cv::Mat sun(h, w, CV_8U, cv::Scalar(0));
  if (o.sun_fraction > 0) {
    std::vector<float> noise(static_cast<size_t>(w) * h);
    const uint32_t sun_seed = static_cast<uint32_t>(rng.Next());
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) noise[static_cast<size_t>(v) * w + u] = FractalNoise2(u / 45.0f, v / 45.0f, 2, sun_seed);
    std::vector<float> sorted = noise;
    const size_t k = std::min(sorted.size() - 1, static_cast<size_t>((1.0 - o.sun_fraction) * sorted.size()));
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(k), sorted.end());
    for (size_t i = 0; i < noise.size(); ++i) sun.data[i] = o.sun_fraction >= 1.0 || noise[i] > sorted[k];
  }

  TofFrame out;
  out.labels = cv::Mat(h, w, CV_8U, cv::Scalar(0));
  out.instances = cv::Mat(h, w, CV_16U, cv::Scalar(0));
  PcdCloud& c = out.cloud;
  c.width = static_cast<uint32_t>(w);
  c.height = static_cast<uint32_t>(h);
  c.field_names = {"x", "y", "z", "intensity", "confidence"};
  const size_t n = static_cast<size_t>(w) * h;
  c.fields.assign(5, std::vector<double>(n, std::numeric_limits<double>::quiet_NaN()));
  const double aref = o.sigma_reference * kTofAmplitudeFullScale;
  const Eigen::Matrix3d rot = world_from_camera.topLeftCorner<3, 3>();
  const Eigen::Vector3d pos = world_from_camera.topRightCorner<3, 1>();
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      double sum_a = 0, sum_ar = 0;
      for (int b = 0; b < s; ++b) {
        for (int a = 0; a < s; ++a) {
          const int x = u * s + a, y = v * s + b;
          const float depth = r.depth.at<float>(y, x);
          if (!(depth > 0)) continue;
          const Eigen::Vector3d ray = PixelToRay(hi, Eigen::Vector2d(x + 0.5, y + 0.5));
          const double range = depth * ray.norm();
          const Label label = static_cast<Label>(r.label.at<uint8_t>(y, x));
          const int32_t code = r.phytomer.at<int32_t>(y, x);
          const Eigen::Vector3d world = rot * (ray * depth) + pos;
          const double rho = Reflectance(label, code, scene.crop, world, seed);
          const double cos_off = 1.0 / ray.norm();
          const double amp = o.amplitude_gain * rho * r.incidence.at<float>(y, x) *
                             std::pow(cos_off, o.illumination_falloff) / (range * range);
          sum_a += amp;
          sum_ar += amp * range;
        }
      }
      const size_t i = static_cast<size_t>(v) * w + u;
      const int cx = u * s + s / 2, cy = v * s + s / 2;
      const Label centre = static_cast<Label>(r.label.at<uint8_t>(cy, cx));
      out.labels.at<uint8_t>(v, u) = LabelValue(centre);
      if (centre == Label::kCrop) out.instances.at<uint16_t>(v, u) = static_cast<uint16_t>(
          scene.crop == TofCrop::kBroccoli ? r.phytomer.at<int32_t>(cy, cx) / 1000 : r.phytomer.at<int32_t>(cy, cx));
      if (!(sum_a > 0)) continue;  // no return (nothing hit): NaN
      double amplitude = sum_a / (s * s);
      double range = sum_ar / sum_a;
      const bool sunlit = sun.at<uint8_t>(v, u) != 0;
      double sigma = std::min(o.max_sigma_m, o.depth_sigma_m * std::pow(aref / std::max(amplitude, 1.0), o.sigma_exponent));
      if (sunlit) sigma *= o.sun_noise_factor;
      range += rng.Normal(0, sigma);
      if (rng.Bernoulli(o.outlier_fraction)) range *= rng.Uniform(0.4, 1.6);
      double confidence = std::min(1.0, amplitude / aref);
      if ((sunlit && rng.Bernoulli(o.sun_saturation)) || rng.Bernoulli(o.saturated_fraction) ||
          amplitude >= kTofAmplitudeFullScale) {
        amplitude = kTofAmplitudeFullScale;
        range = rng.Uniform(0.2, 3.0);
        confidence = 0;
      }
      const Eigen::Vector3d p = PixelToRay(lo, Eigen::Vector2d(u + 0.5, v + 0.5)).normalized() * range;
      c.fields[0][i] = p.x();
      c.fields[1][i] = p.y();
      c.fields[2][i] = p.z();
      c.fields[3][i] = std::round(amplitude);
      c.fields[4][i] = confidence;
    }
  }
  return out;
}

}  // namespace

SimulatedScanSummary WriteTofScan(const TofSimOptions& o, TofCrop crop, uint64_t seed, const ScanIdentity& id,
                                  const fs::path& out_arg, bool replace) {
  const auto started = std::chrono::steady_clock::now();
  ScanFolder folder(out_arg, replace);
  const fs::path& staging = folder.path();
  fs::create_directories(staging / "frames");

  const TofScene scene = BuildTofScene(o, crop, seed);
  const double step = o.speed_mps * o.frame_interval_s;
  const double x0 = -0.15, x1 = o.row_length_m + 0.15;
  const int frames = static_cast<int>(std::floor((x1 - x0) / step + 1e-9)) + 1;
  std::vector<TofFrame> rendered(static_cast<size_t>(frames));
  std::vector<Eigen::Matrix4d> poses(static_cast<size_t>(frames));
  const Rng base(seed ^ 0x736f6e736f72ULL);
  Progress progress("rendering ToF frames", static_cast<size_t>(frames));
  ParallelFor(frames, [&](int f) {
    poses[static_cast<size_t>(f)] = CameraPose(o, x0 + f * step);
    rendered[static_cast<size_t>(f)] = SimulateFrame(scene, o, poses[static_cast<size_t>(f)],
                                                      static_cast<uint32_t>(seed * 97 + 5), base.Fork(static_cast<uint64_t>(f)));
    progress.Tick();
  });

  Json captures = Json::array();
  for (int f = 0; f < frames; ++f) {
    char name[32];
    std::snprintf(name, sizeof name, "f%04d", f);
    const std::string cid = name;
    WritePcd(staging / "frames" / (cid + ".pcd"), rendered[static_cast<size_t>(f)].cloud, PcdEncoding::kBinary);
    WritePng(staging / "gt" / (cid + ".labels.png"), rendered[static_cast<size_t>(f)].labels);
    WritePng(staging / "gt" / (cid + ".instances.png"), rendered[static_cast<size_t>(f)].instances);
    captures.push_back({{"id", cid}, {"cloud", "frames/" + cid + ".pcd"}, {"t_s", f * o.frame_interval_s},
                        {"world_from_camera", RowMajorFromMatrix(poses[static_cast<size_t>(f)])}});
  }
  const Json scan = {
      {"format", "phenopod.scan"}, {"version", 1}, {"scan_id", id.scan_id}, {"plot", id.plot}, {"plant", id.plant},
      {"date", id.date}, {"crop", TofCropName(crop)}, {"environment", "field"}, {"kind", "tof"}, {"rig", "rig.json"},
      {"mount", {{"height_m", o.mount_height_m}, {"tilt_deg", o.tilt_deg}}},
      {"cart", {{"speed_mps", o.speed_mps}, {"frame_interval_s", o.frame_interval_s}, {"direction", {1, 0, 0}}}},
      {"captures", captures},
      {"workspace", {{"min", {scene.x_min, -0.45, -0.05}}, {"max", {scene.x_max, 0.55, 0.6}}}}};
  WriteJsonAtomic(staging / "scan.json", scan);
  const CameraIntrinsics lo = Pinhole(o.width, o.height, o.focal_px);
  WriteJsonAtomic(staging / "rig.json",
                  {{"format", "phenopod.rig"}, {"version", 1},
                   {"cameras", {{{"name", "tof"}, {"model", "PINHOLE"}, {"width", o.width}, {"height", o.height},
                                 {"params", lo.params}, {"pod_from_camera", RowMajorFromMatrix(Eigen::Matrix4d::Identity())}}}}});
  Json plants = Json::array();
  for (const auto& p : scene.plants) {
    Json j = {{"plant", p.id}, {"x_m", p.x}, {"y_m", p.y}, {"height_m", p.height_m}, {"canopy_area_m2", p.canopy_area_m2}};
    if (crop == TofCrop::kGreenBean) j["leaves"] = p.leaves;
    plants.push_back(j);
  }
  WriteJsonAtomic(staging / "gt" / "crops.json",
                  {{"format", "phenopod.gt_crops"}, {"version", 1}, {"scan_id", id.scan_id}, {"seed", seed},
                   {"crop", TofCropName(crop)}, {"instances", crop == TofCrop::kBroccoli ? "plants" : "leaves"},
                   {"plants", plants}});
  SimulatedScanSummary summary;
  summary.folder = folder.Finish();
  summary.images = frames;
  summary.phytomers = static_cast<int>(scene.plants.size());
  summary.render_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  return summary;
}

}  // namespace phenopod::sim
