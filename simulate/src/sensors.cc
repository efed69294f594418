#include "phenopod/simulate/sensors.h"

#include <Eigen/Geometry>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "phenopod/core/geometry.h"

namespace phenopod::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;
double Radians(double deg) { return deg * kPi / 180.0; }

// sRGB-like transfer curve: sensors and PNGs store gamma-encoded values.
double Encode(double linear) {
  linear = std::max(0.0, linear);
  return linear <= 0.0031308 ? 12.92 * linear : 1.055 * std::pow(linear, 1 / 2.4) - 0.055;
}

uint8_t ToByte(double v) { return static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L)); }

Eigen::Matrix4d Pose(const Eigen::Matrix3d& r, const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = r;
  m.topRightCorner<3, 1>() = t;
  return m;
}

}  // namespace

std::vector<RigCamera> PodRig(const PodOptions& o) {
  const double fx = 0.5 * o.image_width / std::tan(0.5 * Radians(o.horizontal_fov_deg));
  const std::vector<double> params{fx, fx, 0.5 * o.image_width, 0.5 * o.image_height, o.k1, o.k2, o.p1, o.p2};
  std::vector<RigCamera> rig;
  auto add = [&](const std::string& name, const Eigen::Vector3d& position, double yaw_deg) {
    RigCamera c;
    c.name = name;
    c.model = CameraModel::kOpenCV;
    c.width = o.image_width;
    c.height = o.image_height;
    c.params = params;
    // Yaw about the pod's y axis (down): positive turns the view towards +x.
    const Eigen::Matrix3d r = Eigen::AngleAxisd(Radians(yaw_deg), Eigen::Vector3d::UnitY()).toRotationMatrix();
    c.pod_from_camera = Pose(r, position);
    rig.push_back(c);
  };
  const double b = o.baseline_m;
  for (int row = 0; row < 2; ++row)
    for (int i = 0; i < 4; ++i)
      add("cam0" + std::to_string(row * 4 + i), Eigen::Vector3d((i - 1.5) * b, (row - 0.5) * b, 0), 0);
  // End cameras sit one baseline beyond the rows and look inwards.
  add("cam08", Eigen::Vector3d(-2.5 * b, 0, 0), +o.verge_deg);
  add("cam09", Eigen::Vector3d(+2.5 * b, 0, 0), -o.verge_deg);
  return rig;
}

Eigen::Matrix4d WorldFromPod(double distance, double height) {
  Eigen::Matrix3d r;
  // Columns: pod x -> world +x, pod y (down) -> world -z, pod z (forward) -> world +y.
  r << 1, 0, 0,  //
      0, 0, 1,   //
      0, -1, 0;
  return Pose(r, Eigen::Vector3d(0, -distance, height));
}

RigCamera TurntableCamera(const TurntableOptions& o) {
  RigCamera c;
  c.name = "rgbd";
  c.model = CameraModel::kPinhole;
  c.width = o.image_width;
  c.height = o.image_height;
  const double f = o.focal_px * o.image_width / 640.0;
  c.params = std::vector<double>{f, f, 0.5 * o.image_width, 0.5 * o.image_height};
  return c;
}

Eigen::Matrix4d TurntableWorldFromCamera(const TurntableOptions& o, double turntable_deg) {
  // Camera on the -y side, aiming at (0, 0, aim) and pitched down.
  const double pitch = Radians(o.pitch_deg);
  const Eigen::Vector3d forward(0, std::cos(pitch), -std::sin(pitch));
  const Eigen::Vector3d right(1, 0, 0);
  const Eigen::Vector3d down = forward.cross(right);  // z forward, x right, y down
  Eigen::Matrix3d r;
  r.col(0) = right;
  r.col(1) = down;
  r.col(2) = forward;
  const Eigen::Vector3d position(0, -o.distance_m, o.aim_height_m + o.distance_m * std::tan(pitch));
  const Eigen::Matrix3d turn = Eigen::AngleAxisd(-Radians(turntable_deg), Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return Pose(turn * r, turn * position);
}

cv::Mat PodImage(const RenderResult& render, double gain, const PodOptions& o, Rng& rng) {
  cv::Mat grey(render.color.rows, render.color.cols, CV_32F);
  for (int y = 0; y < grey.rows; ++y) {
    const cv::Vec3f* in = render.color.ptr<cv::Vec3f>(y);
    float* out = grey.ptr<float>(y);
    for (int x = 0; x < grey.cols; ++x)
      out[x] = static_cast<float>(255.0 * Encode(gain * (0.2126 * in[x][0] + 0.7152 * in[x][1] + 0.0722 * in[x][2])));
  }
  if (o.motion_blur_px >= 1) {
    const int length = static_cast<int>(std::lround(o.motion_blur_px));
    cv::Mat kernel = cv::Mat::ones(1, length, CV_32F) / static_cast<float>(length);
    cv::filter2D(grey, grey, -1, kernel, cv::Point(-1, -1), 0, cv::BORDER_REPLICATE);
  }
  cv::Mat image(grey.rows, grey.cols, CV_8U);
  for (int y = 0; y < grey.rows; ++y) {
    const float* in = grey.ptr<float>(y);
    uint8_t* out = image.ptr<uint8_t>(y);
    for (int x = 0; x < grey.cols; ++x) {
      const double signal = std::clamp<double>(in[x], 0.0, 255.0);
      const double sigma = std::sqrt(o.noise_sigma_dn * o.noise_sigma_dn + o.shot_noise_gain * signal);
      out[x] = ToByte(signal + sigma * rng.Normal());
    }
  }
  return image;
}

cv::Mat ColourImage(const RenderResult& render, double noise_sigma_dn, Rng& rng) {
  cv::Mat image(render.color.rows, render.color.cols, CV_8UC3);
  for (int y = 0; y < image.rows; ++y) {
    const cv::Vec3f* in = render.color.ptr<cv::Vec3f>(y);
    cv::Vec3b* out = image.ptr<cv::Vec3b>(y);
    for (int x = 0; x < image.cols; ++x)
      for (int c = 0; c < 3; ++c)  // OpenCV stores BGR
        out[x][2 - c] = ToByte(255.0 * Encode(in[x][c]) + noise_sigma_dn * rng.Normal());
  }
  return image;
}

cv::Mat KinectDepth(const RenderResult& render, const TurntableOptions& o, const CameraIntrinsics& camera, Rng& rng) {
  const cv::Mat& z = render.depth;
  cv::Mat out(z.rows, z.cols, CV_16U, cv::Scalar(0));
  const double fb = camera.fx() * o.baseline_m;  // disparity (px) = f b / z
  const double cos_limit = std::cos(Radians(o.grazing_limit_deg));
  for (int y = 0; y < z.rows; ++y) {
    for (int x = 0; x < z.cols; ++x) {
      const float depth = z.at<float>(y, x);
      if (depth <= 0) continue;
      if (std::abs(render.incidence.at<float>(y, x)) < cos_limit) continue;  // grazing: no return
      bool edge = false;
      for (int dy = -1; dy <= 1 && !edge; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int yy = std::clamp(y + dy, 0, z.rows - 1), xx = std::clamp(x + dx, 0, z.cols - 1);
          const float other = z.at<float>(yy, xx);
          if (other <= 0 || std::abs(other - depth) > o.edge_jump_m) {
            edge = true;
            break;
          }
        }
      const double dropout = rng.Uniform();
      if (edge && dropout < o.edge_dropout) continue;
      const double sigma = o.depth_sigma_a_m + o.depth_sigma_b * (depth - 0.4) * (depth - 0.4);
      double noisy = depth + sigma * rng.Normal();
      if (o.disparity_step_px > 0 && noisy > 0) {
        const double disparity = std::round(fb / noisy / o.disparity_step_px) * o.disparity_step_px;
        if (disparity <= 0) continue;
        noisy = fb / disparity;
      }
      out.at<uint16_t>(y, x) = static_cast<uint16_t>(std::clamp(std::lround(noisy * 1000.0), 0L, 65535L));
    }
  }
  return out;
}

}  // namespace phenopod::sim
