#include "phenopod/simulate/stem_video.h"

#include "phenopod/simulate/scan_folder.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <vector>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/json_io.h"
#include "phenopod/simulate/random.h"

namespace phenopod::sim {
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr uint16_t kOccluder = 0xFFFF;
constexpr double kLedReferenceM = 0.3;  // the LED is set for stems at 30 cm
constexpr double kBackgroundDepthM = 1.6;
constexpr int kSectionSamples = 48;

struct Stem {
  double x = 0, y = 0;      // axis at the camera's height
  double width = 0;         // major-axis width at the camera's height
  double ratio = 1;         // minor / major
  double phi = 0;           // major-axis direction in the xy plane
  double lean = 0;          // dx/dz of the axis
  double phase = 0;         // of the along-stem width ripple
  cv::Vec3d colour;
};

struct Leaf {
  double x = 0, y = 0, z = 0;  // centre
  double angle = 0;            // from horizontal, in the x-z plane
  double length = 0, width = 0;
  cv::Vec3d colour;
};

struct SunPatch {
  double x = 0, z = 0, rx = 0, rz = 0, gain = 1;
};

struct Pose {
  double t = 0, x = 0, y = 0, speed = 0;  // robot (LIDAR) position and true speed
};

double WidthAt(const Stem& s, double z, const StemVideoParams& p) {
  const double dz = z - p.camera_height_m;
  return s.width * (1.0 - p.taper_per_m * dz) * (1.0 + 0.03 * std::sin(2 * kPi * z / 0.17 + s.phase));
}

// Half-extent of the stem's elliptical section along the unit direction (nx, ny).
double HalfExtent(const Stem& s, double half_width, double nx, double ny) {
  const double c = std::cos(s.phi), sn = std::sin(s.phi);
  const double along = nx * c + ny * sn, across = -nx * sn + ny * c;
  const double a = half_width, b = half_width * s.ratio;
  return std::sqrt(a * a * along * along + b * b * across * across);
}

class Camera {
 public:
  Camera(const StemVideoParams& p, double x, double y)
      : f_(p.width / 2.0 / std::tan(p.hfov_deg * kPi / 360.0)), cx_(p.width / 2.0), cy_(p.height / 2.0),
        x_(x), y_(y), h_(p.camera_height_m) {}
  double f() const { return f_; }
  double cx() const { return cx_; }
  double cy() const { return cy_; }
  double x() const { return x_; }
  double y() const { return y_; }
  double h() const { return h_; }
  double Depth(double py) const { return y_ - py; }
  double U(double px, double py) const { return cx_ - f_ * (px - x_) / Depth(py); }
  double V(double pz, double py) const { return cy_ - f_ * (pz - h_) / Depth(py); }

 private:
  double f_, cx_, cy_, x_, y_, h_;
};

double Led(double depth) { return std::min(2.2, (kLedReferenceM / depth) * (kLedReferenceM / depth)); }

void PutPixel(cv::Mat3f& img, int r, int c, const cv::Vec3d& colour, double shade) {
  img(r, c) = cv::Vec3f(static_cast<float>(colour[0] * shade), static_cast<float>(colour[1] * shade),
                        static_cast<float>(colour[2] * shade));
}

// Draws a stem by exact per-row silhouettes of its elliptical section. Returns pixels drawn inside
// the window (for visibility), writing `id` into ids there.
int DrawStem(const Stem& s, const Camera& cam, const StemVideoParams& p, cv::Mat3f& img, cv::Mat1w& ids,
             uint16_t id) {
  const double depth = cam.Depth(s.y);
  if (depth <= 0.05) return 0;
  const double reach = 0.05 * cam.f() / depth;
  const double uc = cam.U(s.x, s.y);
  if (uc < -reach - 50 || uc > p.width + reach + 50) return 0;
  const double led = Led(depth);
  int in_window = 0;
  for (int r = 0; r < p.height; ++r) {
    const double z = cam.h() - (r + 0.5 - cam.cy()) * depth / cam.f();
    const double half = 0.5 * WidthAt(s, z, p);
    const double xc = s.x + s.lean * (z - cam.h());
    double ul = 1e9, ur = -1e9;
    for (int k = 0; k < kSectionSamples; ++k) {
      const double a = 2 * kPi * k / kSectionSamples;
      const double ex = half * std::cos(a), ey = half * s.ratio * std::sin(a);
      const double px = xc + ex * std::cos(s.phi) - ey * std::sin(s.phi);
      const double py = s.y + ex * std::sin(s.phi) + ey * std::cos(s.phi);
      const double u = cam.U(px, py);
      ul = std::min(ul, u);
      ur = std::max(ur, u);
    }
    const int c0 = std::max(0, static_cast<int>(std::ceil(ul - 0.5)));
    const int c1 = std::min(p.width - 1, static_cast<int>(std::floor(ur - 0.5)));
    for (int c = c0; c <= c1; ++c) {
      const double t = (c + 0.5 - ul) / std::max(1e-6, ur - ul);
      const double normal = std::sqrt(std::max(0.0, 1.0 - (2 * t - 1) * (2 * t - 1)));
      // Fibres and blotches on the sheath: enough texture for dense flow, too faint for Canny.
      const double fibre = 1.0 + 0.05 * std::sin(2 * kPi * 7 * t + s.phase) * (0.6 + 0.4 * std::sin(z * 90 + 3 * t + s.phase));
      // The sheath scatters light: its limb stays fairly bright under the camera's own LED.
      PutPixel(img, r, c, s.colour, (0.55 + 0.45 * normal) * fibre * led + 0.06);
      if (c >= p.window_x && c < p.window_x + p.window_width) {
        ids(r, c) = id;
        ++in_window;
      }
    }
  }
  return in_window;
}

void DrawLeaf(const Leaf& l, const Camera& cam, cv::Mat3f& img, cv::Mat1w& ids) {
  const double depth = cam.Depth(l.y);
  if (depth <= 0.03) return;
  if (std::abs(cam.U(l.x, l.y) - cam.cx()) > cam.cx() + l.length * cam.f() / depth) return;
  constexpr int kSteps = 14;
  constexpr int kShift = 4;
  std::vector<cv::Point> poly;
  const double ca = std::cos(l.angle), sa = std::sin(l.angle);
  for (int side = 0; side < 2; ++side) {
    for (int i = 0; i <= kSteps; ++i) {
      const int k = side == 0 ? i : kSteps - i;
      const double s = static_cast<double>(k) / kSteps;
      const double half = 0.5 * l.width * std::sqrt(std::max(0.02, std::sin(kPi * s)));
      const double along = (s - 0.5) * l.length;
      const double off = side == 0 ? half : -half;
      const double px = l.x + along * ca - off * sa;
      const double pz = l.z + along * sa + off * ca;
      poly.emplace_back(static_cast<int>(std::lround(cam.U(px, l.y) * (1 << kShift))),
                        static_cast<int>(std::lround(cam.V(pz, l.y) * (1 << kShift))));
    }
  }
  const double shade = Led(depth) * 0.8 + 0.06;
  const cv::Scalar colour(l.colour[0] * shade, l.colour[1] * shade, l.colour[2] * shade);
  const std::vector<std::vector<cv::Point>> polys{poly};
  cv::fillPoly(img, polys, colour, cv::LINE_8, kShift);
  cv::fillPoly(ids, polys, cv::Scalar(kOccluder), cv::LINE_8, kShift);
  // A slightly brighter midrib.
  const cv::Point a(static_cast<int>(std::lround(cam.U(l.x - 0.5 * l.length * ca, l.y) * (1 << kShift))),
                    static_cast<int>(std::lround(cam.V(l.z - 0.5 * l.length * sa, l.y) * (1 << kShift))));
  const cv::Point b(static_cast<int>(std::lround(cam.U(l.x + 0.5 * l.length * ca, l.y) * (1 << kShift))),
                    static_cast<int>(std::lround(cam.V(l.z + 0.5 * l.length * sa, l.y) * (1 << kShift))));
  cv::line(img, a, b, colour * 1.15, 1, cv::LINE_AA, kShift);
}

std::vector<Stem> MakeRow(Rng& rng, const StemVideoParams& p, double x0, double x1, double y, int count) {
  std::vector<Stem> stems;
  const double pitch = (x1 - x0) / std::max(1, count);
  double last = -1e9;
  for (int i = 0; i < count; ++i) {
    Stem s;
    s.x = x0 + (i + 0.5) * pitch + rng.Uniform(-0.35, 0.35) * pitch;
    s.x = std::max(s.x, last + p.min_plant_gap_m);
    last = s.x;
    s.y = y + rng.Normal(0, p.row_jitter_m);
    s.width = std::clamp(rng.Normal(p.width_mean_m, p.width_sd_m), p.width_min_m, p.width_max_m);
    s.ratio = rng.Uniform(p.ellipse_ratio_min, 1.0);
    s.phi = rng.Uniform(0, kPi);
    s.lean = rng.Normal(0, 0.04);
    s.phase = rng.Uniform(0, 2 * kPi);
    const double tint = rng.Uniform(0.85, 1.1);
    s.colour = cv::Vec3d(0.30 * tint, 0.62 * tint, 0.60 * tint);  // BGR, yellow-green sheath
    stems.push_back(s);
  }
  return stems;
}

std::string Fmt(double v, int digits = 6) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

}  // namespace

StemVideoSummary WriteStemVideoScan(const StemVideoParams& p, uint64_t seed, const std::string& scan_id,
                                    const std::string& plot, const std::string& date, const fs::path& out_arg,
                                    bool replace) {
  if (!(p.plot_length_m > 0.1)) throw UsageError("--length-m must be > 0.1, found " + Fmt(p.plot_length_m, 3));
  const auto started = std::chrono::steady_clock::now();
  ScanFolder folder(out_arg, replace);
  const fs::path& staging = folder.path();
  std::error_code ec;
  fs::create_directories(staging / "video");
  fs::create_directories(staging / "sensors");

  Rng root(seed);
  Rng plants = root.Fork(1), clutter = root.Fork(2), motion = root.Fork(3), sensors = root.Fork(4);
  const double half_gap = p.row_spacing_m / 2;
  const double y_row = -half_gap;
  const int count = std::max(1, static_cast<int>(std::lround(p.plants_per_3m * p.plot_length_m / 3.0)));
  std::vector<Stem> target = MakeRow(plants, p, 0.0, p.plot_length_m, y_row, count);
  // Neighbouring rows extend past the plot: the next row behind shows through, and the LIDAR sees
  // all four rows around it.
  const double x_lo = -2.0, x_hi = p.plot_length_m + 2.0;
  const int other = static_cast<int>(std::lround(p.plants_per_3m * (x_hi - x_lo) / 3.0));
  std::vector<Stem> behind = MakeRow(plants, p, x_lo, x_hi, y_row - p.row_spacing_m, other);
  std::vector<Stem> left = MakeRow(plants, p, x_lo, x_hi, half_gap, other);
  std::vector<Stem> far_left = MakeRow(plants, p, x_lo, x_hi, half_gap + p.row_spacing_m, other);
  // Neighbouring plots continue the measured row (their stems are not this plot's).
  // Neighbouring plots along the row, past a 1 m alley at each end.
  std::vector<Stem> before = MakeRow(plants, p, x_lo, -1.0, y_row, static_cast<int>(std::lround(p.plants_per_3m / 3.0)));
  std::vector<Stem> after = MakeRow(plants, p, p.plot_length_m + 1.0, x_hi, y_row, static_cast<int>(std::lround(p.plants_per_3m / 3.0)));

  // Clutter, anchored in the world.
  const double span = x_hi - x_lo;
  std::vector<Leaf> front, row_back, row_front;
  auto make_leaves = [&](int n, double y_lo, double y_hi, double len_lo, double len_hi, double w_lo, double w_hi,
                         double ang_lo, double ang_hi, std::vector<Leaf>* dst, double green) {
    for (int i = 0; i < n; ++i) {
      Leaf l;
      l.x = clutter.Uniform(x_lo, x_hi);
      l.y = clutter.Uniform(y_lo, y_hi);
      l.z = p.camera_height_m + clutter.Uniform(-0.2, 0.2);
      l.angle = clutter.Uniform(ang_lo, ang_hi) * (clutter.Bernoulli(0.5) ? 1 : -1);
      l.length = clutter.Uniform(len_lo, len_hi);
      l.width = clutter.Uniform(w_lo, w_hi);
      const double tint = clutter.Uniform(0.8, 1.1);
      l.colour = cv::Vec3d(0.25 * tint, green * tint, 0.35 * tint);
      dst->push_back(l);
    }
  };
  const double deg = kPi / 180;
  make_leaves(static_cast<int>(p.front_leaves_per_m * span), y_row + 0.10, y_row + 0.2, 0.25, 0.5, 0.035, 0.07,
              10 * deg, 60 * deg, &front, 0.7);
  make_leaves(static_cast<int>(p.row_leaves_per_m * span / 2), y_row - 0.06, y_row - 0.02, 0.3, 0.6, 0.04, 0.07,
              5 * deg, 50 * deg, &row_back, 0.6);
  make_leaves(static_cast<int>(p.row_leaves_per_m * span / 2), y_row + 0.02, y_row + 0.06, 0.3, 0.6, 0.04, 0.07,
              5 * deg, 50 * deg, &row_front, 0.6);
  // Leaves that look like stems: near-vertical, stem-wide, but short.
  make_leaves(static_cast<int>(p.stemlike_leaves_per_m * span), y_row + 0.01, y_row + 0.04, 0.08, 0.15, 0.015,
              0.025, 75 * deg, 88 * deg, &row_front, 0.62);
  std::vector<SunPatch> sun;
  for (int i = 0; i < static_cast<int>(p.sun_patches_per_m * span); ++i)
    sun.push_back({clutter.Uniform(x_lo, x_hi), p.camera_height_m + clutter.Uniform(-0.25, 0.25),
                   clutter.Uniform(0.03, 0.10), clutter.Uniform(0.03, 0.12), clutter.Uniform(1.3, 1.8)});

  // The robot's path: from where the first stem is about to enter the window to where the last
  // has left it.
  const double f = p.width / 2.0 / std::tan(p.hfov_deg * kPi / 360.0);
  const double nominal_depth = half_gap - p.camera_from_lidar_lateral_m;
  const double x_start = -0.25, x_end = p.plot_length_m + 0.02;
  const double weave_phase = motion.Uniform(0, 2 * kPi), speed_phase = motion.Uniform(0, 2 * kPi);
  std::vector<Pose> poses;
  {
    Pose pose{0, x_start, 0, 0};
    const double dt = 1.0 / p.fps;
    while (pose.x < x_end) {
      pose.speed = p.speed_mps * (1 + p.speed_wobble * std::sin(2 * kPi * pose.t / 3.1 + speed_phase));
      pose.y = p.weave_m * std::sin(2 * kPi * pose.x / 2.3 + weave_phase);
      poses.push_back(pose);
      pose.x += pose.speed * dt;
      pose.t += dt;
    }
  }
  const double duration = poses.back().t;
  auto pose_at = [&](double t) {
    const double k = std::clamp(t * p.fps, 0.0, static_cast<double>(poses.size() - 1));
    const size_t i = std::min(poses.size() - 2, static_cast<size_t>(k));
    const double w = k - static_cast<double>(i);
    Pose q;
    q.t = t;
    q.x = poses[i].x * (1 - w) + poses[i + 1].x * w;
    q.y = poses[i].y * (1 - w) + poses[i + 1].y * w;
    q.speed = poses[i].speed * (1 - w) + poses[i + 1].speed * w;
    return q;
  };

  // Background: a dim world-anchored strip of far canopy.
  const int pano_width = static_cast<int>(span * f / kBackgroundDepthM) + p.width + 8;
  cv::Mat3f pano(p.height, pano_width, cv::Vec3f(0.05f, 0.09f, 0.07f));
  {
    // Dense, contrasty clutter: in the field the far canopy is a tangle of leaves and stalks,
    // which is what lets the paper's inverted edge map leave only smooth near objects white.
    cv::RNG cvrng(static_cast<uint64_t>(seed) * 7919 + 13);
    for (int i = 0; i < pano_width * 3; ++i) {
      const cv::Point c(cvrng.uniform(0, pano_width), cvrng.uniform(0, p.height));
      const cv::Size axes(cvrng.uniform(3, 28), cvrng.uniform(2, 9));
      const double g = cvrng.uniform(0.02, 0.30);
      cv::ellipse(pano, c, axes, cvrng.uniform(0.0, 180.0), 0, 360, cv::Scalar(g * 0.6, g * 1.4, g * 0.9), -1, cv::LINE_AA);
    }
    for (int i = 0; i < pano_width / 4; ++i) {
      const cv::Point a(cvrng.uniform(0, pano_width), cvrng.uniform(0, p.height));
      const cv::Point b = a + cv::Point(cvrng.uniform(-30, 30), cvrng.uniform(-120, 120));
      const double g = cvrng.uniform(0.05, 0.25);
      cv::line(pano, a, b, cv::Scalar(g * 0.7, g * 1.3, g * 1.1), cvrng.uniform(1, 4), cv::LINE_AA);
    }
  }

  const fs::path video_rel = "video/pass.avi";
  cv::VideoWriter writer(
      (staging / video_rel).string(), cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), p.fps,
      cv::Size(p.width, p.height), true);
  if (!writer.isOpened()) throw InternalError((staging / video_rel).string() + ": OpenCV cannot write an MJPG AVI");
  writer.set(cv::VIDEOWRITER_PROP_QUALITY, 85);

  std::vector<int> visible_frames(target.size(), 0);
  std::string distance_csv = "t_s,camera_to_row_m,camera_x_m,speed_mps\n";
  cv::RNG noise_rng(static_cast<uint64_t>(seed) * 104729 + 7);
  cv::Mat3f img(p.height, p.width);
  cv::Mat1w ids(p.height, p.width);
  cv::Mat1f sunmap(p.height, p.width);
  cv::Mat3b frame8;
  for (const Pose& pose : poses) {
    const Camera cam(p, pose.x, pose.y - p.camera_from_lidar_lateral_m);
    distance_csv += Fmt(pose.t) + "," + Fmt(cam.y() - y_row) + "," + Fmt(cam.x()) + "," + Fmt(pose.speed) + "\n";
    const int k0 = static_cast<int>(std::lround((cam.x() - x_lo) * f / kBackgroundDepthM)) + p.width / 2;
    for (int r = 0; r < p.height; ++r)
      for (int c = 0; c < p.width; ++c) img(r, c) = pano(r, std::clamp(k0 - c + p.width / 2, 0, pano_width - 1));
    ids.setTo(0);
    for (const Stem& s : behind) DrawStem(s, cam, p, img, ids, kOccluder - 1);
    for (const Leaf& l : row_back) DrawLeaf(l, cam, img, ids);
    std::vector<int> drawn(target.size(), 0);
    for (const Stem& s : before) DrawStem(s, cam, p, img, ids, kOccluder - 1);
    for (const Stem& s : after) DrawStem(s, cam, p, img, ids, kOccluder - 1);
    for (size_t i = 0; i < target.size(); ++i)
      drawn[i] = DrawStem(target[i], cam, p, img, ids, static_cast<uint16_t>(i + 1));
    for (const Leaf& l : row_front) DrawLeaf(l, cam, img, ids);
    for (const Leaf& l : front) DrawLeaf(l, cam, img, ids);
    // Sun through the canopy: soft bright patches on the row plane.
    sunmap.setTo(1.0f);
    const double depth = cam.Depth(y_row);
    for (const SunPatch& s : sun) {
      const double u = cam.U(s.x, y_row), v = cam.V(s.z, y_row);
      if (u < -200 || u > p.width + 200) continue;
      cv::ellipse(sunmap, cv::Point(static_cast<int>(u), static_cast<int>(v)),
                  cv::Size(static_cast<int>(s.rx * f / depth), static_cast<int>(s.rz * f / depth)), 0, 0, 360,
                  cv::Scalar(s.gain), -1);
    }
    cv::GaussianBlur(sunmap, sunmap, cv::Size(0, 0), 12);
    for (int r = 0; r < p.height; ++r)
      for (int c = 0; c < p.width; ++c) img(r, c) *= sunmap(r, c);
    // Motion blur over the exposure.
    const int blur = static_cast<int>(std::lround(f * pose.speed / depth / p.fps * p.exposure_fraction));
    if (blur > 1) cv::blur(img, img, cv::Size(blur, 1));
    img.convertTo(frame8, CV_8UC3, 255.0);
    cv::Mat noise(frame8.size(), CV_16SC3);
    noise_rng.fill(noise, cv::RNG::NORMAL, 0, 2.0);
    cv::Mat sum;
    frame8.convertTo(sum, CV_16SC3);
    sum += noise;
    sum.convertTo(frame8, CV_8UC3);
    writer.write(frame8);
    // Visible: wholly inside the window and at least half unoccluded.
    for (size_t i = 0; i < target.size(); ++i) {
      if (drawn[i] == 0) continue;
      const double u = cam.U(target[i].x, target[i].y);
      const double half_px = 0.5 * target[i].width * f / cam.Depth(target[i].y) * 1.15 + 2;
      if (u - half_px < p.window_x || u + half_px > p.window_x + p.window_width) continue;
      int seen = 0;
      for (int r = 0; r < p.height; ++r)
        for (int c = p.window_x; c < p.window_x + p.window_width; ++c) seen += ids(r, c) == i + 1;
      if (seen >= drawn[i] / 2) ++visible_frames[i];
    }
  }
  writer.release();

  // Encoder: 5 Hz speed readings with wheel slip.
  std::string encoder_csv = "t_s,speed_mps\n";
  for (double t = 0; t <= duration + 0.5 / p.encoder_hz; t += 1.0 / p.encoder_hz) {
    double slip = p.encoder_slip_bias + sensors.Normal(0, p.encoder_noise);
    if (sensors.Bernoulli(p.encoder_slip_event_p)) slip += sensors.Uniform(0.05, 0.15);
    encoder_csv += Fmt(t, 4) + "," + Fmt(pose_at(t).speed * (1 + slip)) + "\n";
  }

  // LIDAR: 270 degrees at 0.25 degrees, ray-cast against stem sections at its height.
  std::string lidar_csv = "t_s,angle_rad,range_m\n";
  std::vector<const Stem*> all;
  for (const auto* row : {&target, &behind, &left, &far_left, &before, &after})
    for (const Stem& s : *row) all.push_back(&s);
  const int beams = static_cast<int>(std::lround(p.lidar_fov_deg / p.lidar_step_deg)) + 1;
  for (double t = 0; t <= duration + 0.5 / p.lidar_hz; t += 1.0 / p.lidar_hz) {
    const Pose pose = pose_at(t);
    std::vector<const Stem*> near;
    for (const Stem* s : all)
      if (std::abs(s->x - pose.x) < 3.0) near.push_back(s);
    for (int b = 0; b < beams; ++b) {
      const double angle = (-p.lidar_fov_deg / 2 + b * p.lidar_step_deg) * deg;
      const double dx = std::cos(angle), dy = std::sin(angle);
      double best = 0;
      for (const Stem* s : near) {
        const double z = p.lidar_height_m;
        const double r = 0.25 * (1 + s->ratio) * WidthAt(*s, z, p);
        const double ox = s->x + s->lean * (z - p.camera_height_m) - pose.x, oy = s->y - pose.y;
        const double along = ox * dx + oy * dy;
        if (along <= 0) continue;
        const double perp2 = ox * ox + oy * oy - along * along;
        if (perp2 > r * r) continue;
        const double hit = along - std::sqrt(r * r - perp2);
        if (best == 0 || hit < best) best = hit;
      }
      if (sensors.Bernoulli(p.lidar_near_leaf_p)) best = sensors.Uniform(0.04, 0.25);
      if (best > 0) best = std::max(0.02, best + sensors.Normal(0, p.lidar_noise_m));
      lidar_csv += Fmt(t, 4) + "," + Fmt(angle) + "," + (best > 0 ? Fmt(best, 4) : "0") + "\n";
    }
  }
  WriteFileAtomic(staging / "sensors/encoder.csv", encoder_csv);
  WriteFileAtomic(staging / "sensors/lidar.csv", lidar_csv);
  WriteFileAtomic(staging / "gt/distance.csv", distance_csv);

  // Ground truth per stem: the width across the line of sight from the window's centre column,
  // averaged over the heights the camera sees.
  StemVideoSummary summary;
  std::string stems_csv = "stem,x_m,width_mm,visible,visible_frames\n";
  const double u_window = p.window_x + 0.5 * p.window_width;
  const double a = -(u_window - p.width / 2.0) / f;  // ray (a, -1) in the xy plane
  const double nx = 1 / std::sqrt(1 + a * a), ny = a / std::sqrt(1 + a * a);
  double sum_all = 0, sum_visible = 0;
  for (size_t i = 0; i < target.size(); ++i) {
    const Stem& s = target[i];
    const double depth = nominal_depth - (s.y - y_row);
    const double z_lo = p.camera_height_m - (p.height / 2.0) * depth / f, z_hi = p.camera_height_m + (p.height / 2.0) * depth / f;
    double w = 0;
    constexpr int kHeights = 32;
    for (int k = 0; k < kHeights; ++k) {
      const double z = z_lo + (z_hi - z_lo) * (k + 0.5) / kHeights;
      w += 2 * HalfExtent(s, 0.5 * WidthAt(s, z, p), nx, ny);
    }
    w /= kHeights;
    const bool visible = visible_frames[i] >= 3;
    stems_csv += std::to_string(i + 1) + "," + Fmt(s.x) + "," + Fmt(w * 1000, 3) + "," + (visible ? "1" : "0") + "," +
                 std::to_string(visible_frames[i]) + "\n";
    sum_all += w;
    if (visible) {
      sum_visible += w;
      ++summary.visible_stems;
    }
  }
  WriteFileAtomic(staging / "gt/stems.csv", stems_csv);
  summary.stems = static_cast<int>(target.size());
  summary.frames = static_cast<int>(poses.size());
  summary.plot_mean_width_mm = 1000 * sum_all / static_cast<double>(target.size());
  WriteJsonAtomic(staging / "gt/stem_width.json",
                  Json{{"format", "phenopod.gt_stem_width"}, {"version", 1}, {"plot", plot},
                       {"stems", summary.stems}, {"visible_stems", summary.visible_stems},
                       {"width_mean_mm", summary.plot_mean_width_mm},
                       {"width_visible_mean_mm", summary.visible_stems ? 1000 * sum_visible / summary.visible_stems : 0.0},
                       {"window", {{"x", p.window_x}, {"width", p.window_width}}},
                       {"camera_to_row_nominal_m", nominal_depth}, {"seed", seed}});

  const double fx = f;
  WriteJsonAtomic(staging / "rig.json",
                  Json{{"format", "phenopod.rig"}, {"version", 1},
                       {"cameras", Json::array({Json{{"name", "side"}, {"model", "PINHOLE"}, {"width", p.width},
                                                     {"height", p.height},
                                                     {"params", {fx, fx, p.width / 2.0, p.height / 2.0}}}})}});
  WriteJsonAtomic(staging / "scan.json",
                  Json{{"format", "phenopod.scan"}, {"version", 1}, {"scan_id", scan_id}, {"plot", plot},
                       {"plant", "row"}, {"date", date}, {"crop", "sorghum"}, {"environment", "field"},
                       {"kind", "stem_video"}, {"rig", "rig.json"},
                       {"captures", Json::array({Json{{"id", "pass"}, {"video", video_rel.string()}, {"fps", p.fps},
                                                      {"encoder", "sensors/encoder.csv"},
                                                      {"lidar", "sensors/lidar.csv"},
                                                      {"camera_from_lidar_lateral_m", p.camera_from_lidar_lateral_m}}})}});
  summary.folder = folder.Finish();
  summary.render_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  return summary;
}

}  // namespace phenopod::sim
