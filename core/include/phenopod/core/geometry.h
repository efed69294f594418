#pragma once
// Small geometry helpers shared by every stage.

#include <string>
#include <vector>

#include <Eigen/Core>

namespace phenopod {

// Tolerance for calling a matrix rigid: |R^T R - I| and |det R - 1| below this, and the last row
// exactly 0 0 0 1 to this precision. Loose enough for matrices printed with 9 digits.
constexpr double kRigidTolerance = 1e-6;

// Builds a 4x4 from 16 row-major numbers (FORMATS.md's transform convention).
Eigen::Matrix4d MatrixFromRowMajor(const std::vector<double>& values);
std::vector<double> RowMajorFromMatrix(const Eigen::Matrix4d& m);

// Empty when m is rigid, otherwise why it is not ("rotation part is not orthonormal (error 0.2)").
std::string WhyNotRigid(const Eigen::Matrix4d& m, double tolerance = kRigidTolerance);

}  // namespace phenopod
