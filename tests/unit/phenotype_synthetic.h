#pragma once
// Synthetic stems and leaves with known answers for the phenotype tests: surfaces sampled
// uniformly at random (fixed seeds), with exact normals.

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <random>
#include <vector>

#include "phenopod/core/labels.h"
#include "phenopod/phenotype/method.h"

namespace phenopod::test {

constexpr double kPi = 3.14159265358979323846;

// A surface p(u, v), u in [0, u_max] and v in [0, v_max], whose parameters are arc lengths
// (so uniform (u, v) is uniform on the surface), with its unit normal.
struct Surface {
  double u_max = 1, v_max = 1;
  std::function<Eigen::Vector3d(double, double)> point;
  std::function<Eigen::Vector3d(double, double)> normal;
};

inline void Sample(const Surface& s, double spacing, double noise, uint8_t label, uint32_t seed, PlantPoints* out,
                   const std::function<double(double, double)>& density_scale = nullptr) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uu(0, s.u_max), vv(0, s.v_max), unit(0, 1);
  std::normal_distribution<double> gauss(0, 1);
  const int n = static_cast<int>(s.u_max * s.v_max / (spacing * spacing));
  for (int i = 0; i < n; ++i) {
    const double u = uu(rng), v = vv(rng);
    if (density_scale && unit(rng) > density_scale(u, v)) continue;
    const Eigen::Vector3d nn = s.normal(u, v);
    out->position.push_back(s.point(u, v) + noise * gauss(rng) * nn);
    out->normal.push_back(nn);
    out->label.push_back(label);
    out->source.push_back(out->source.size());
  }
}

// A stem: centre line c(z) = base + (bend z^2, 0, z) rotated by `lean_deg` about y, radius
// r(z) = r0 (1 - taper z / height). Parameters: u = height along z (approximately arc length
// for gentle bends), v = angle * r0.
inline Surface Stem(double r0, double height, double taper = 0, double bend = 0, double lean_deg = 0) {
  const Eigen::Matrix3d lean = Eigen::AngleAxisd(lean_deg * kPi / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
  Surface s;
  s.u_max = height;
  s.v_max = 2 * kPi * r0;
  auto centre = [=](double z) { return Eigen::Vector3d(bend * z * z, 0, z); };
  auto tangent = [=](double z) { return Eigen::Vector3d(2 * bend * z, 0, 1).normalized(); };
  auto radial = [=](double z, double v) {
    const Eigen::Vector3d t = tangent(z);
    const Eigen::Vector3d e1 = (Eigen::Vector3d::UnitX() - t.x() * t).normalized();
    const Eigen::Vector3d e2 = t.cross(e1);
    const double phi = v / r0;
    return Eigen::Vector3d(std::cos(phi) * e1 + std::sin(phi) * e2);
  };
  s.point = [=](double z, double v) {
    const double r = r0 * (1 - taper * z / height);
    return Eigen::Vector3d(lean * (centre(z) + r * radial(z, v)));
  };
  s.normal = [=](double z, double v) { return Eigen::Vector3d(lean * radial(z, v)); };
  return s;
}

// A flat rectangular blade from `collar`, along the unit direction at `angle_deg` from +z with
// azimuth `azimuth_deg`, of the given length and width; u along, v across (centred).
inline Surface FlatLeaf(const Eigen::Vector3d& collar, double angle_deg, double azimuth_deg, double length, double width) {
  const double a = angle_deg * kPi / 180, az = azimuth_deg * kPi / 180;
  const Eigen::Vector3d out(std::cos(az), std::sin(az), 0);
  const Eigen::Vector3d dir = std::cos(a) * Eigen::Vector3d::UnitZ() + std::sin(a) * out;
  const Eigen::Vector3d side = Eigen::Vector3d::UnitZ().cross(out).normalized();
  const Eigen::Vector3d n = dir.cross(side).normalized();
  Surface s;
  s.u_max = length;
  s.v_max = width;
  s.point = [=](double u, double v) { return Eigen::Vector3d(collar + u * dir + (v - 0.5 * width) * side); };
  s.normal = [=](double, double) { return n; };
  return s;
}

// A ribbon whose midrib is a circular arc of radius `bend_radius` in the vertical plane of
// azimuth 0, leaving `collar` at `angle_deg` from +z and bending down; constant width.
inline Surface RibbonLeaf(const Eigen::Vector3d& collar, double angle_deg, double bend_radius, double length, double width) {
  const double a0 = angle_deg * kPi / 180;
  Surface s;
  s.u_max = length;
  s.v_max = width;
  auto dir = [=](double u) {
    const double a = a0 + u / bend_radius;
    return Eigen::Vector3d(std::sin(a), 0, std::cos(a));
  };
  auto mid = [=](double u) {
    // integral of dir: centre of curvature form
    const double a = a0 + u / bend_radius;
    return Eigen::Vector3d(collar.x() + bend_radius * (std::cos(a0) - std::cos(a)), collar.y(),
                           collar.z() + bend_radius * (std::sin(a) - std::sin(a0)));
  };
  s.point = [=](double u, double v) { return Eigen::Vector3d(mid(u) + Eigen::Vector3d(0, v - 0.5 * width, 0)); };
  s.normal = [=](double u, double) { return Eigen::Vector3d(dir(u).cross(Eigen::Vector3d::UnitY()).normalized()); };
  return s;
}

}  // namespace phenopod::test
