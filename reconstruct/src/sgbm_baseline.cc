// The two-view baseline of issue #4 (the pod paper's comparison): OpenCV StereoSGBM on the
// centre camera pair of each height, rectified from the calibrated rig, back-projected to the
// world and cleaned the same way as the PatchMatch cloud (workspace crop, statistical outlier
// removal, voxel merge).
#include "phenopod/reconstruct/sgbm_baseline.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>

#include "phenopod/core/camera_model.h"
#include "phenopod/core/error.h"
#include "phenopod/core/parallel.h"
#include "phenopod/reconstruct/sfm.h"

namespace phenopod {

namespace {

cv::Mat ToCv(const Eigen::Matrix3d& m) {
  cv::Mat out(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out.at<double>(r, c) = m(r, c);
  return out;
}

cv::Mat CameraMatrix(const CameraIntrinsics& c) {
  // OpenCV's pixel centres are at integers, COLMAP's at +0.5.
  return (cv::Mat_<double>(3, 3) << c.fx(), 0, c.cx() - 0.5, 0, c.fy(), c.cy() - 0.5, 0, 0, 1);
}

cv::Mat Distortion(const CameraIntrinsics& c) {
  cv::Mat d = cv::Mat::zeros(1, 5, CV_64F);
  if (c.model == CameraModel::kOpenCV)
    for (int k = 0; k < 4; ++k) d.at<double>(0, k) = c.params[4 + static_cast<size_t>(k)];
  return d;
}

}  // namespace

PlyCloud SgbmBaseline(const Scan& scan, const SgbmOptions& o, FusionReport* report) {
  std::vector<std::vector<FusedPointCloudRow>> clouds(scan.captures.size());
  ParallelFor(static_cast<int>(scan.captures.size()), [&](int k) {
    const Capture& capture = scan.captures[static_cast<size_t>(k)];
    if (!capture.images.count(o.left) || !capture.images.count(o.right)) return;
    const RigCamera& left = *scan.rig->Find(o.left);
    const RigCamera& right = *scan.rig->Find(o.right);
    const CameraIntrinsics kl = IntrinsicsOf(left), kr = IntrinsicsOf(right);
    const Eigen::Matrix4d wl = PodWorldFromCamera(capture, left), wr = PodWorldFromCamera(capture, right);
    const Eigen::Matrix4d right_from_left = wr.inverse() * wl;
    cv::Mat r1, r2, p1, p2, q;
    const cv::Mat t = (cv::Mat_<double>(3, 1) << right_from_left(0, 3), right_from_left(1, 3), right_from_left(2, 3));
    const cv::Size size(left.width, left.height);
    cv::stereoRectify(CameraMatrix(kl), Distortion(kl), CameraMatrix(kr), Distortion(kr), size,
                      ToCv(right_from_left.topLeftCorner<3, 3>()), t, r1, r2, p1, p2, q, cv::CALIB_ZERO_DISPARITY, 0);
    cv::Mat m1x, m1y, m2x, m2y, gl, gr, rl, rr;
    cv::initUndistortRectifyMap(CameraMatrix(kl), Distortion(kl), r1, p1, size, CV_32FC1, m1x, m1y);
    cv::initUndistortRectifyMap(CameraMatrix(kr), Distortion(kr), r2, p2, size, CV_32FC1, m2x, m2y);
    gl = cv::imread(capture.images.at(o.left).string(), cv::IMREAD_GRAYSCALE);
    gr = cv::imread(capture.images.at(o.right).string(), cv::IMREAD_GRAYSCALE);
    if (gl.empty()) throw InputError(capture.images.at(o.left), "cannot be decoded as an image");
    if (gr.empty()) throw InputError(capture.images.at(o.right), "cannot be decoded as an image");
    cv::remap(gl, rl, m1x, m1y, cv::INTER_LINEAR);
    cv::remap(gr, rr, m2x, m2y, cv::INTER_LINEAR);
    const int block = o.block_size;
    const double f = p1.at<double>(0, 0);
    const int disparities = 16 * static_cast<int>(std::ceil(f * right_from_left.topRightCorner<3, 1>().norm() / o.min_depth_m / 16.0));
    auto sgbm = cv::StereoSGBM::create(0, disparities, block, 8 * block * block, 32 * block * block, 1, 63, 10, 100, 2,
                                       cv::StereoSGBM::MODE_SGBM);
    cv::Mat disparity16, disparity, xyz;
    sgbm->compute(rl, rr, disparity16);
    disparity16.convertTo(disparity, CV_32F, 1.0 / 16.0);
    cv::reprojectImageTo3D(disparity, xyz, q, true);
    // Points are in the rectified left frame: back to the left camera, then to the world.
    Eigen::Matrix3d rect;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) rect(r, c) = r1.at<double>(r, c);
    const Eigen::Matrix3d rot = wl.topLeftCorner<3, 3>() * rect.transpose();
    const Eigen::Vector3d shift = wl.topRightCorner<3, 1>();
    auto& out = clouds[static_cast<size_t>(k)];
    for (int y = 0; y < xyz.rows; ++y)
      for (int x = 0; x < xyz.cols; ++x) {
        if (disparity.at<float>(y, x) <= 0) continue;
        const cv::Vec3f p = xyz.at<cv::Vec3f>(y, x);
        if (!std::isfinite(p[2]) || p[2] <= 0 || p[2] > 9000) continue;
        const Eigen::Vector3d w = rot * Eigen::Vector3d(p[0], p[1], p[2]) + shift;
        const Eigen::Vector3d n = (rot * -Eigen::Vector3d(p[0], p[1], p[2]).normalized());
        out.push_back({w.cast<float>(), n.cast<float>(), static_cast<float>(rl.at<uint8_t>(y, x))});
      }
  });
  std::vector<FusedPointCloudRow> all;
  for (auto& c : clouds) all.insert(all.end(), c.begin(), c.end());
  return CleanFusedPoints(all, scan.workspace, o.fusion, report);
}

}  // namespace phenopod
