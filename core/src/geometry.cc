#include "phenopod/core/geometry.h"

#include <Eigen/Dense>
#include <cmath>
#include <sstream>

#include "phenopod/core/error.h"

namespace phenopod {

Eigen::Matrix4d MatrixFromRowMajor(const std::vector<double>& values) {
  if (values.size() != 16)
    throw InternalError("MatrixFromRowMajor needs 16 numbers, got " + std::to_string(values.size()));
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = values[static_cast<size_t>(4 * r + c)];
  return m;
}

std::vector<double> RowMajorFromMatrix(const Eigen::Matrix4d& m) {
  std::vector<double> v(16);
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) v[static_cast<size_t>(4 * r + c)] = m(r, c);
  return v;
}

std::string WhyNotRigid(const Eigen::Matrix4d& m, double tolerance) {
  if (!m.allFinite()) return "it contains a non-finite number";
  std::ostringstream why;
  const double last_row_error = (m.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff();
  if (last_row_error > tolerance) {
    why << "its last row is (" << m(3, 0) << ", " << m(3, 1) << ", " << m(3, 2) << ", " << m(3, 3)
        << "), expected (0, 0, 0, 1)";
    return why.str();
  }
  const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
  const double orthonormal_error = (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (orthonormal_error > tolerance) {
    why << "its rotation part is not orthonormal (|R^T R - I| = " << orthonormal_error
        << ", a scale or shear?)";
    return why.str();
  }
  const double det = r.determinant();
  if (std::abs(det - 1.0) > tolerance) {
    why << "its rotation part has determinant " << det << ", expected +1 (a reflection?)";
    return why.str();
  }
  return "";
}

}  // namespace phenopod
