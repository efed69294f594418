#include "phenopod/simulate/scene.h"

#include <Eigen/Geometry>
#include <cmath>

#include "phenopod/core/ply_vectors.h"
#include "phenopod/simulate/random.h"

namespace phenopod::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;

// A flat rectangle as a grid of cells (several cells so near-plane clipping stays local).
void AddQuad(Mesh& mesh, const Eigen::Vector3f& origin, const Eigen::Vector3f& du,
             const Eigen::Vector3f& dv, int cells, Label label, Material material) {
  const int first = static_cast<int>(mesh.vertex_count());
  const Eigen::Vector3f normal = du.cross(dv).normalized();
  for (int i = 0; i <= cells; ++i) {
    for (int j = 0; j <= cells; ++j) {
      const float a = static_cast<float>(i) / cells, b = static_cast<float>(j) / cells;
      mesh.AddVertex(origin + a * du + b * dv, normal, Eigen::Vector2f(a * du.norm(), b * dv.norm()));
    }
  }
  mesh.AddGrid(first, cells + 1, cells + 1, label, 0, material);
}

// An axis-aligned box from lo to hi with outward faces.
void AddBox(Mesh& mesh, const Eigen::Vector3f& lo, const Eigen::Vector3f& hi, Label label, Material material) {
  const Eigen::Vector3f d = hi - lo;
  const Eigen::Vector3f x(d.x(), 0, 0), y(0, d.y(), 0), z(0, 0, d.z());
  AddQuad(mesh, lo, y, x, 2, label, material);                          // bottom (-z)
  AddQuad(mesh, lo + z, x, y, 2, label, material);                      // top (+z)
  AddQuad(mesh, lo, x, z, 2, label, material);                          // -y
  AddQuad(mesh, lo + y, z, x, 2, label, material);                      // +y
  AddQuad(mesh, lo, z, y, 2, label, material);                          // -x
  AddQuad(mesh, lo + x, y, z, 2, label, material);                      // +x
}

// A surface of revolution about z: radius r(t) at height z(t) for t in [0, 1].
template <class RadiusAt, class HeightAt>
void AddRevolution(Mesh& mesh, RadiusAt radius, HeightAt height, int rows, int cols, Label label,
                   Material material, bool outward) {
  const int first = static_cast<int>(mesh.vertex_count());
  for (int i = 0; i < rows; ++i) {
    const double t = static_cast<double>(i) / (rows - 1);
    const double r = radius(t), z = height(t);
    const double dt = 1e-3;
    const double dr = (radius(std::min(1.0, t + dt)) - radius(std::max(0.0, t - dt)));
    const double dz = (height(std::min(1.0, t + dt)) - height(std::max(0.0, t - dt)));
    for (int j = 0; j < cols; ++j) {
      const double phi = 2 * kPi * j / cols;
      const Eigen::Vector3d radial(std::cos(phi), std::sin(phi), 0);
      // Normal of the profile (dr, dz) turned outwards.
      Eigen::Vector3d n = (dz * radial - dr * Eigen::Vector3d::UnitZ());
      if (n.norm() < 1e-12) n = Eigen::Vector3d::UnitZ();
      n.normalize();
      if (!outward) n = -n;
      mesh.AddVertex((r * radial + Eigen::Vector3d(0, 0, z)).cast<float>(), n.cast<float>(),
                     Eigen::Vector2f(static_cast<float>(phi * r), static_cast<float>(z)));
    }
  }
  mesh.AddGrid(first, rows, cols, label, 0, material, /*wrap_cols=*/true);
}

}  // namespace

FieldScene BuildFieldScene(const SimulateOptions& o, uint64_t seed) {
  FieldScene scene;
  scene.plant = BuildSorghum(o.plant, seed, Eigen::Vector3d::Zero());
  const float e = static_cast<float>(o.field_extent_m);
  AddQuad(scene.surroundings, Eigen::Vector3f(-e, -e, 0), Eigen::Vector3f(2 * e, 0, 0),
          Eigen::Vector3f(0, 2 * e, 0), 16, Label::kGround, Material::kSoil);
  Rng rng(seed ^ 0x6e65696768626f72ULL);  // "neighbor"
  const int n = o.pod.neighbour_plants_per_row;
  constexpr double kInRowSpacing = 0.3;
  for (double row : {-kRowSpacingM, kRowSpacingM}) {
    for (int i = 0; i < n; ++i) {
      const double x = (i - 0.5 * (n - 1)) * kInRowSpacing + rng.Normal(0, 0.04);
      const double y = row + rng.Normal(0, 0.02);
      const Plant neighbour = BuildSorghum(o.plant, rng.Next(), Eigen::Vector3d(x, y, 0), Label::kOtherPlant);
      scene.surroundings.Append(neighbour.mesh);
    }
  }
  return scene;
}

GreenhouseScene BuildGreenhouseScene(const SimulateOptions& o, uint64_t seed) {
  GreenhouseScene scene;
  scene.plant = BuildSorghum(o.plant, seed, Eigen::Vector3d::Zero());
  // Pot: a frustum from the turntable plate up to a rim just above the soil.
  constexpr double kPotTop = 0.10, kPotBottom = 0.075, kPotDepth = 0.20, kRim = 0.012;
  AddRevolution(scene.rotating, [&](double t) { return kPotBottom + (kPotTop - kPotBottom) * t; },
                [&](double t) { return -kPotDepth + (kPotDepth + kRim) * t; }, 12, 48, Label::kStructure,
                Material::kPot, true);
  // Soil surface inside the pot, at the plant's ground level (z = 0).
  AddRevolution(scene.rotating, [&](double t) { return (kPotTop - 0.004) * (1 - t); },
                [](double) { return 0.0; }, 6, 48, Label::kGround, Material::kSoil, true);
  // Turntable plate.
  AddRevolution(scene.rotating, [](double t) { return 0.16 * (1 - t); }, [&](double) { return -kPotDepth; },
                4, 48, Label::kStructure, Material::kTurntable, true);
  // Bench, backdrop and floor stay put while the plant turns.
  const float bench_top = static_cast<float>(-kPotDepth - 0.01);
  AddBox(scene.fixed, Eigen::Vector3f(-0.7f, -0.45f, bench_top - 0.04f), Eigen::Vector3f(0.7f, 0.45f, bench_top),
         Label::kStructure, Material::kBench);
  AddQuad(scene.fixed, Eigen::Vector3f(1.5f, 0.7f, -0.9f), Eigen::Vector3f(-3.0f, 0, 0), Eigen::Vector3f(0, 0, 3.0f), 4,
          Label::kStructure, Material::kBackdrop);
  AddQuad(scene.fixed, Eigen::Vector3f(-2.5f, -2.5f, -0.9f), Eigen::Vector3f(5.0f, 0, 0), Eigen::Vector3f(0, 3.2f, 0),
          8, Label::kGround, Material::kBench);
  return scene;
}

Mesh RotatedAboutZ(const Mesh& mesh, double degrees) {
  Mesh out = mesh;
  const Eigen::Matrix3f r = Eigen::AngleAxisf(static_cast<float>(degrees * kPi / 180.0), Eigen::Vector3f::UnitZ()).toRotationMatrix();
  for (auto& p : out.positions) p = r * p;
  for (auto& n : out.normals) n = r * n;
  return out;
}

PlyCloud SampleSurface(const Mesh& mesh, double spacing, uint64_t seed, const Eigen::Vector3d& lo,
                       const Eigen::Vector3d& hi) {
  Rng rng(seed);
  std::vector<Eigen::Vector3d> positions, normals;
  std::vector<double> label, phytomer;
  const double per_area = 1.0 / (spacing * spacing);
  for (size_t t = 0; t < mesh.triangle_count(); ++t) {
    const Eigen::Vector3i& tri = mesh.triangles[t];
    const Eigen::Vector3d a = mesh.positions[tri[0]].cast<double>();
    const Eigen::Vector3d b = mesh.positions[tri[1]].cast<double>();
    const Eigen::Vector3d c = mesh.positions[tri[2]].cast<double>();
    const Eigen::Vector3d cross = (b - a).cross(c - a);
    const double area = 0.5 * cross.norm();
    if (area <= 0) continue;
    // Stochastic rounding keeps the expected density exact for triangles smaller than a sample.
    const double expected = area * per_area;
    int count = static_cast<int>(expected);
    if (rng.Uniform() < expected - count) ++count;
    for (int k = 0; k < count; ++k) {
      double u = rng.Uniform(), v = rng.Uniform();
      if (u + v > 1) {
        u = 1 - u;
        v = 1 - v;
      }
      const Eigen::Vector3d p = a + u * (b - a) + v * (c - a);
      if ((p.array() < lo.array()).any() || (p.array() > hi.array()).any()) continue;
      const Eigen::Vector3d n = ((1 - u - v) * mesh.normals[tri[0]] + u * mesh.normals[tri[1]] +
                                 v * mesh.normals[tri[2]]).cast<double>().normalized();
      positions.push_back(p);
      normals.push_back(n);
      label.push_back(LabelValue(mesh.triangle_label[t]));
      phytomer.push_back(mesh.triangle_phytomer[t]);
    }
  }
  PlyCloud cloud;
  SetPointColumns(cloud, positions, normals);
  cloud.SetColumn("label", PlyType::kUInt8, std::move(label));
  cloud.SetColumn("phytomer", PlyType::kInt32, std::move(phytomer));
  return cloud;
}

}  // namespace phenopod::sim
