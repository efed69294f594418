#pragma once
// COLMAP camera models (FORMATS.md conventions): projection with distortion, and its inverse.
// Pixel coordinates follow COLMAP: the centre of the top-left pixel is (0.5, 0.5).
//
// Written here rather than taken from OpenCV because COLMAP's RADIAL/SIMPLE_RADIAL parameter
// orders differ from cv::projectPoints' and every stage needs the exact COLMAP convention;
// the OPENCV model is checked against cv::projectPoints in the tests.

#include <vector>

#include <Eigen/Core>

#include "phenopod/core/scan.h"

namespace phenopod {

// Intrinsics of one camera: a model and its COLMAP parameter vector.
struct CameraIntrinsics {
  CameraModel model = CameraModel::kPinhole;
  int width = 0;
  int height = 0;
  std::vector<double> params;

  double fx() const;
  double fy() const;
  double cx() const;
  double cy() const;
  bool has_distortion() const;
};

// Intrinsics of a rig camera; InternalError if it has no params.
CameraIntrinsics IntrinsicsOf(const RigCamera& camera);

// Applies the model's distortion to normalized image coordinates (x/z, y/z).
Eigen::Vector2d Distort(const CameraIntrinsics& camera, const Eigen::Vector2d& undistorted);
// Inverts Distort by Newton iterations (as COLMAP's IterativeUndistortion does).
Eigen::Vector2d Undistort(const CameraIntrinsics& camera, const Eigen::Vector2d& distorted);

// Camera-frame point -> pixel; false if behind the camera (z <= 0).
bool ProjectToPixel(const CameraIntrinsics& camera, const Eigen::Vector3d& point_camera,
                    Eigen::Vector2d* pixel);
// Pixel -> normalized undistorted ray direction (x, y, 1) in the camera frame.
Eigen::Vector3d PixelToRay(const CameraIntrinsics& camera, const Eigen::Vector2d& pixel);

}  // namespace phenopod
