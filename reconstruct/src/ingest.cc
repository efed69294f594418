#include "phenopod/reconstruct/ingest.h"

#include <cmath>
#include <limits>
#include <opencv2/imgcodecs.hpp>

#include "phenopod/core/error.h"

namespace phenopod {

void IngestOptions::Declare(OptionSet& s) {
  s.Add("ingest.min_confidence", &min_confidence, "ToF pixels below this confidence are invalid", InRange(0.0, 1e9));
  s.Add("ingest.max_range_m", &max_range_m, "returns farther than this are invalid, m", GreaterThan(0.0));
}

namespace {

cv::Mat ReadImage(const std::filesystem::path& path, int flags) {
  cv::Mat image = cv::imread(path.string(), flags);
  if (image.empty()) throw InputError(path, "cannot decode the image (corrupt or not an image)");
  return image;
}

}  // namespace

RgbdFrame ReadRgbdFrame(const Capture& capture, const CameraIntrinsics& camera) {
  const cv::Mat colour = ReadImage(capture.color, cv::IMREAD_COLOR);
  const cv::Mat depth = ReadImage(capture.depth, cv::IMREAD_UNCHANGED);
  if (depth.type() != CV_16UC1)
    throw InputError(capture.depth, "expected a 16-bit single-channel depth PNG, found OpenCV type " + std::to_string(depth.type()));
  if (depth.size() != colour.size())
    throw InputError(capture.depth, "depth is " + std::to_string(depth.cols) + "x" + std::to_string(depth.rows) +
                                        " but the colour image is " + std::to_string(colour.cols) + "x" + std::to_string(colour.rows));
  if (depth.cols != camera.width || depth.rows != camera.height)
    throw InputError(capture.depth, "depth is " + std::to_string(depth.cols) + "x" + std::to_string(depth.rows) +
                                        " but the rig camera is " + std::to_string(camera.width) + "x" + std::to_string(camera.height));
  RgbdFrame f;
  f.width = depth.cols;
  f.height = depth.rows;
  const size_t n = static_cast<size_t>(f.width) * f.height;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  f.x.assign(n, nan);
  f.y.assign(n, nan);
  f.z.assign(n, nan);
  f.red.resize(n);
  f.green.resize(n);
  f.blue.resize(n);
  for (int r = 0; r < f.height; ++r) {
    const uint16_t* d = depth.ptr<uint16_t>(r);
    const cv::Vec3b* c = colour.ptr<cv::Vec3b>(r);
    for (int col = 0; col < f.width; ++col) {
      const size_t i = static_cast<size_t>(r) * f.width + col;
      f.blue[i] = c[col][0];
      f.green[i] = c[col][1];
      f.red[i] = c[col][2];
      if (d[col] == 0) continue;  // no reading
      const Eigen::Vector3d ray = PixelToRay(camera, Eigen::Vector2d(col + 0.5, r + 0.5));
      const double z = d[col] * capture.depth_scale;
      f.x[i] = static_cast<float>(ray.x() * z);
      f.y[i] = static_cast<float>(ray.y() * z);
      f.z[i] = static_cast<float>(z);
    }
  }
  return f;
}

PcdCloud IngestTofFrame(const Capture& capture, const IngestOptions& options) {
  PcdReadOptions read;
  read.require_organized = true;
  const PcdCloud in = ReadPcd(capture.cloud, read);
  for (const char* field : {"x", "y", "z", "intensity"})
    if (!in.Has(field)) throw InputError(capture.cloud, std::string("organized ToF cloud has no '") + field + "' field");
  const auto& x = in.Field("x");
  const auto& y = in.Field("y");
  const auto& z = in.Field("z");
  const auto& amplitude = in.Field("intensity");
  const bool has_confidence = in.Has("confidence");
  PcdCloud out;
  out.width = in.width;
  out.height = in.height;
  out.field_names = {"x", "y", "z", "intensity", "confidence", "valid"};
  const size_t n = in.size();
  out.fields.assign(out.field_names.size(), std::vector<double>(n, 0.0));
  size_t valid = 0;
  for (size_t i = 0; i < n; ++i) {
    const double confidence = has_confidence ? in.Field("confidence")[i] : 1.0;
    const bool finite = std::isfinite(x[i]) && std::isfinite(y[i]) && std::isfinite(z[i]);
    const double range = finite ? std::sqrt(x[i] * x[i] + y[i] * y[i] + z[i] * z[i]) : 0.0;
    const bool ok = finite && z[i] > 0 && range <= options.max_range_m && confidence >= options.min_confidence;
    const double nan = std::numeric_limits<double>::quiet_NaN();
    out.fields[0][i] = ok ? x[i] : nan;
    out.fields[1][i] = ok ? y[i] : nan;
    out.fields[2][i] = ok ? z[i] : nan;
    out.fields[3][i] = amplitude[i];
    out.fields[4][i] = confidence;
    out.fields[5][i] = ok ? 1.0 : 0.0;
    valid += ok;
  }
  if (valid == 0) throw InputError(capture.cloud, "no valid pixel in the frame (all NaN, out of range or below ingest.min_confidence)");
  return out;
}

PcdCloud IngestRgbdFrame(const Capture& capture, const Scan& scan, const IngestOptions& options) {
  if (!scan.rig || scan.rig->cameras.empty() || !scan.rig->cameras.front().params)
    throw InputError(scan.file, "an rgbd scan needs a rig.json with the camera intrinsics to back-project depth");
  const RgbdFrame f = ReadRgbdFrame(capture, IntrinsicsOf(scan.rig->cameras.front()));
  PcdCloud out;
  out.width = static_cast<uint32_t>(f.width);
  out.height = static_cast<uint32_t>(f.height);
  out.field_names = {"x", "y", "z", "red", "green", "blue", "valid"};
  const size_t n = f.z.size();
  out.fields.assign(out.field_names.size(), std::vector<double>(n, 0.0));
  size_t valid = 0;
  for (size_t i = 0; i < n; ++i) {
    const bool ok = f.Valid(i) && f.z[i] <= options.max_range_m;
    const double nan = std::numeric_limits<double>::quiet_NaN();
    out.fields[0][i] = ok ? f.x[i] : nan;
    out.fields[1][i] = ok ? f.y[i] : nan;
    out.fields[2][i] = ok ? f.z[i] : nan;
    out.fields[3][i] = f.red[i];
    out.fields[4][i] = f.green[i];
    out.fields[5][i] = f.blue[i];
    out.fields[6][i] = ok ? 1.0 : 0.0;
    valid += ok;
  }
  if (valid == 0) throw InputError(capture.depth, "no valid depth pixel in the frame");
  return out;
}

}  // namespace phenopod
