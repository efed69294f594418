#include "phenopod/core/camera_model.h"

#include <Eigen/Dense>

#include "phenopod/core/error.h"

namespace phenopod {

double CameraIntrinsics::fx() const { return params.at(0); }
double CameraIntrinsics::fy() const {
  switch (model) {
    case CameraModel::kPinhole:
    case CameraModel::kOpenCV: return params.at(1);
    default: return params.at(0);  // single-focal models
  }
}
double CameraIntrinsics::cx() const {
  return model == CameraModel::kPinhole || model == CameraModel::kOpenCV ? params.at(2) : params.at(1);
}
double CameraIntrinsics::cy() const {
  return model == CameraModel::kPinhole || model == CameraModel::kOpenCV ? params.at(3) : params.at(2);
}
bool CameraIntrinsics::has_distortion() const {
  return model != CameraModel::kPinhole && model != CameraModel::kSimplePinhole;
}

CameraIntrinsics IntrinsicsOf(const RigCamera& camera) {
  if (!camera.params) throw InternalError("camera '" + camera.name + "' has no intrinsics");
  return CameraIntrinsics{camera.model, camera.width, camera.height, *camera.params};
}

Eigen::Vector2d Distort(const CameraIntrinsics& c, const Eigen::Vector2d& p) {
  const double x = p.x(), y = p.y();
  const double r2 = x * x + y * y;
  switch (c.model) {
    case CameraModel::kSimplePinhole:
    case CameraModel::kPinhole: return p;
    case CameraModel::kSimpleRadial: {
      const double k = c.params.at(3);
      return p * (1 + k * r2);
    }
    case CameraModel::kRadial: {
      const double k1 = c.params.at(3), k2 = c.params.at(4);
      return p * (1 + k1 * r2 + k2 * r2 * r2);
    }
    case CameraModel::kOpenCV: {
      const double k1 = c.params.at(4), k2 = c.params.at(5), p1 = c.params.at(6), p2 = c.params.at(7);
      const double radial = 1 + k1 * r2 + k2 * r2 * r2;
      return {x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
              y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y};
    }
  }
  return p;
}

Eigen::Vector2d Undistort(const CameraIntrinsics& c, const Eigen::Vector2d& distorted) {
  if (!c.has_distortion()) return distorted;
  // Newton's method with a numeric Jacobian, as COLMAP's IterativeUndistortion.
  Eigen::Vector2d x = distorted;
  constexpr int kMaxIterations = 100;
  constexpr double kStep = 1e-7;
  for (int i = 0; i < kMaxIterations; ++i) {
    const Eigen::Vector2d f = Distort(c, x) - distorted;
    if (f.squaredNorm() < 1e-30) break;
    Eigen::Matrix2d J;
    J.col(0) = (Distort(c, x + Eigen::Vector2d(kStep, 0)) - Distort(c, x)) / kStep;
    J.col(1) = (Distort(c, x + Eigen::Vector2d(0, kStep)) - Distort(c, x)) / kStep;
    const Eigen::Vector2d dx = J.partialPivLu().solve(f);
    x -= dx;
    if (dx.squaredNorm() < 1e-30) break;
  }
  return x;
}

bool ProjectToPixel(const CameraIntrinsics& c, const Eigen::Vector3d& q, Eigen::Vector2d* pixel) {
  if (q.z() <= 0) return false;
  const Eigen::Vector2d d = Distort(c, Eigen::Vector2d(q.x() / q.z(), q.y() / q.z()));
  *pixel = Eigen::Vector2d(c.fx() * d.x() + c.cx(), c.fy() * d.y() + c.cy());
  return true;
}

Eigen::Vector3d PixelToRay(const CameraIntrinsics& c, const Eigen::Vector2d& pixel) {
  const Eigen::Vector2d d((pixel.x() - c.cx()) / c.fx(), (pixel.y() - c.cy()) / c.fy());
  const Eigen::Vector2d u = Undistort(c, d);
  return {u.x(), u.y(), 1.0};
}

}  // namespace phenopod
