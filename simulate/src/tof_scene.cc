// The ToF row scene: broccoli rosettes or green-bean rows, weeds of four kinds, rough soil.
#include <Eigen/Geometry>
#include <cmath>

#include "phenopod/core/error.h"
#include "phenopod/simulate/appearance.h"
#include "phenopod/simulate/random.h"
#include "phenopod/simulate/tof.h"

namespace phenopod::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
using V3 = Eigen::Vector3d;

// Weed species codes carried in triangle_phytomer (the sensor gives each its reflectance).
enum WeedCode : int32_t { kGrass = 1, kPigweed = 2, kLambsquarters = 3, kPurslane = 4 };

// A parametric surface p(s, t), s in [0, 1] along, t in [-1, 1] across, as a rows x cols grid.
// Normals by central differences (the renderer is two-sided, so their sign does not matter).
template <class F>
void AddSurface(Mesh& mesh, F f, int rows, int cols, Label label, int32_t code) {
  const int first = static_cast<int>(mesh.vertex_count());
  constexpr double h = 1e-3;
  for (int i = 0; i < rows; ++i) {
    const double s = static_cast<double>(i) / (rows - 1);
    for (int j = 0; j < cols; ++j) {
      const double t = -1.0 + 2.0 * j / (cols - 1);
      const V3 p = f(s, t);
      const V3 ds = f(std::min(1.0, s + h), t) - f(std::max(0.0, s - h), t);
      const V3 dt = f(s, std::min(1.0, t + h)) - f(s, std::max(-1.0, t - h));
      V3 n = ds.cross(dt);
      n = n.norm() > 1e-15 ? n.normalized() : V3::UnitZ();
      mesh.AddVertex(p.cast<float>(), n.cast<float>(), Eigen::Vector2f(static_cast<float>(s), static_cast<float>(t)));
    }
  }
  mesh.AddGrid(first, rows, cols, label, code, Material::kLeaf);
}

// A blade along a midrib that leaves `base` at azimuth `az` and elevation `el`, curving down by
// `droop` (radians, reached at the tip); `width(s)` is the half-width and `lift(s, t)` moves the
// surface along the blade's upper normal (cupping, waves).
template <class Width, class Lift>
void AddBlade(Mesh& mesh, const V3& base, double az, double el, double droop, double length,
              Width width, Lift lift, int rows, int cols, Label label, int32_t code) {
  const V3 side(-std::sin(az), std::cos(az), 0);
  // Midrib by integrating its direction: elevation falls linearly with arc length.
  constexpr int kSteps = 64;
  std::vector<V3> mid(kSteps + 1);
  mid[0] = base;
  for (int k = 1; k <= kSteps; ++k) {
    const double s = (k - 0.5) / kSteps;
    const double e = el - droop * s;
    const V3 d(std::cos(az) * std::cos(e), std::sin(az) * std::cos(e), std::sin(e));
    mid[k] = mid[k - 1] + d * (length / kSteps);
  }
  auto at = [&](double s, double t) {
    const double u = s * kSteps;
    const int k = std::min(kSteps - 1, static_cast<int>(u));
    const double a = u - k;
    const V3 m = mid[k] * (1 - a) + mid[k + 1] * a;
    const V3 dir = (mid[k + 1] - mid[k]).normalized();
    const V3 up = dir.cross(side).normalized() * -1.0;  // the blade's upper normal
    const V3 up_fixed = up.z() < 0 ? -up : up;
    return V3(m + side * (t * width(s)) + up_fixed * lift(s, t));
  };
  AddSurface(mesh, at, rows, cols, label, code);
}

double Clamp01(double v) { return std::max(0.0, std::min(1.0, v)); }

// Broccoli: a rosette of 7-11 large, wavy, cupped leaves on petioles, golden-angle phyllotaxis;
// inner leaves higher and more upright. The plant is scaled to its drawn height.
void AddBroccoli(Mesh& mesh, TofPlantTruth& truth, double height, Rng& rng) {
  Mesh plant;
  const int leaves = rng.UniformInt(7, 11);
  const double az0 = rng.Uniform(0, 2 * kPi);
  const V3 centre(truth.x, truth.y, 0);
  for (int k = 0; k < leaves; ++k) {
    const double age = leaves == 1 ? 0.0 : static_cast<double>(k) / (leaves - 1);  // 0 outer
    const double az = az0 + k * 2.39996 + rng.Normal(0, 0.15);
    const double el = (20 + 45 * age + rng.Normal(0, 6)) * kPi / 180;
    const double petiole = rng.Uniform(0.03, 0.06) * (1 - 0.5 * age);
    const double length = rng.Uniform(0.13, 0.22) * (1 - 0.35 * age);
    const double half_width = length * rng.Uniform(0.32, 0.42);
    const double droop = rng.Uniform(0.3, 0.8) * (1 - 0.5 * age);
    const double wave_amp = rng.Uniform(0.008, 0.016), wave_freq = rng.Uniform(3, 5.5), wave_phase = rng.Uniform(0, 2 * kPi);
    const double cup = rng.Uniform(0.15, 0.35);
    const V3 start = centre + V3(0, 0, rng.Uniform(0.02, 0.04) + 0.03 * age);
    const V3 dir(std::cos(az) * std::cos(el + 0.3), std::sin(az) * std::cos(el + 0.3), std::sin(el + 0.3));
    const V3 base = start + dir * petiole;
    // Petiole as a narrow strip (part of the plant).
    AddBlade(plant, start, az, el + 0.3, 0.0, petiole, [](double) { return 0.004; },
             [](double, double) { return 0.0; }, 4, 2, Label::kCrop, truth.id * 1000 + k + 1);
    auto width = [=](double s) { return half_width * std::pow(std::sin(kPi * std::pow(Clamp01(s * 0.97 + 0.03), 0.75)), 0.8); };
    auto lift = [=](double s, double t) {
      const double w = half_width;
      return cup * w * t * t + wave_amp * std::sin(wave_freq * 2 * kPi * s + wave_phase + 3 * t) * std::pow(std::abs(t), 1.5) * Clamp01(s * 4);
    };
    AddBlade(plant, base, az, el, droop, length, width, lift, 14, 9, Label::kCrop, truth.id * 1000 + k + 1);
  }
  double top = 0;
  for (const auto& p : plant.positions) top = std::max(top, static_cast<double>(p.z()));
  const float scale = static_cast<float>(height / std::max(top, 1e-3));
  for (auto& p : plant.positions) p.z() *= scale;
  truth.height_m = height;
  mesh.Append(plant);
}

// Green bean: a short stem carrying 3-5 trifoliate leaves; leaflets small, smooth, nearly flat,
// close to horizontal. Every leaflet is one leaf instance with a global id.
void AddGreenBean(Mesh& mesh, TofPlantTruth& truth, double height, Rng& rng, std::vector<int>& leaf_plant) {
  const int trifoliates = rng.UniformInt(3, 5);
  for (int k = 0; k < trifoliates; ++k) {
    const double node_z = height * (0.45 + 0.5 * k / std::max(1, trifoliates - 1)) - 0.03;
    const double az = rng.Uniform(0, 2 * kPi);
    const double petiole = rng.Uniform(0.04, 0.08);
    const V3 node(truth.x + rng.Normal(0, 0.01), truth.y + rng.Normal(0, 0.01), node_z);
    const double pel = rng.Uniform(0.2, 0.6);
    const V3 tip = node + V3(std::cos(az) * std::cos(pel), std::sin(az) * std::cos(pel), std::sin(pel)) * petiole;
    for (int l = 0; l < 3; ++l) {
      const double laz = az + (l == 0 ? 0.0 : (l == 1 ? 1.3 : -1.3)) + rng.Normal(0, 0.15);
      const double length = rng.Uniform(0.045, 0.075) * (l == 0 ? 1.1 : 1.0);
      const double half_width = length * rng.Uniform(0.32, 0.4);
      const double el = rng.Uniform(-0.25, 0.35);
      const int id = static_cast<int>(leaf_plant.size());
      leaf_plant.push_back(truth.id);
      truth.leaves.push_back(id);
      const double bend = rng.Uniform(0.0, 0.12);
      AddBlade(mesh, tip, laz, el, bend, length,
               [=](double s) { return half_width * std::pow(std::sin(kPi * Clamp01(s * 0.96 + 0.02)), 0.7); },
               [=](double, double t) { return 0.003 * t * t; }, 7, 5, Label::kCrop, id);
    }
  }
  truth.height_m = height;  // refined from the mesh by the caller
}

// Weeds ----------------------------------------------------------------------------------------

void AddGrass(Mesh& mesh, const V3& at, double height, Rng& rng) {
  const int blades = rng.UniformInt(8, 20);
  for (int b = 0; b < blades; ++b) {
    const double az = rng.Uniform(0, 2 * kPi);
    const double el = rng.Uniform(0.7, 1.35);
    const double length = height / std::sin(el) * rng.Uniform(0.8, 1.25);
    const double w = rng.Uniform(0.002, 0.004);
    const V3 base = at + V3(rng.Normal(0, 0.01), rng.Normal(0, 0.01), 0);
    AddBlade(mesh, base, az, el, rng.Uniform(0.4, 1.4), length,
             [=](double s) { return w * (1 - 0.8 * s); }, [](double, double) { return 0.0; }, 8, 2,
             Label::kWeed, kGrass);
  }
}

// Pigweed/waterhemp (ovate-lanceolate, wrinkled) and lambsquarters (rhomboid, toothed): an
// upright stem with alternate leaves at several heights.
void AddBroadleaf(Mesh& mesh, const V3& at, double height, bool lambsquarters, Rng& rng) {
  const int leaves = rng.UniformInt(5, 10);
  const int32_t code = lambsquarters ? kLambsquarters : kPigweed;
  AddBlade(mesh, at, 0, kPi / 2 - 0.05, 0, height * 0.9, [](double) { return 0.0025; },
           [](double, double) { return 0.0; }, 4, 2, Label::kWeed, code);
  for (int k = 0; k < leaves; ++k) {
    const double z = height * (0.25 + 0.7 * k / std::max(1, leaves - 1));
    const double az = k * 2.4 + rng.Uniform(0, 0.5);
    const double length = (lambsquarters ? rng.Uniform(0.025, 0.05) : rng.Uniform(0.035, 0.08)) * (1.2 - 0.5 * k / leaves);
    const double hw = length * (lambsquarters ? rng.Uniform(0.35, 0.45) : rng.Uniform(0.22, 0.3));
    const double wr = rng.Uniform(0.002, 0.004), wf = rng.Uniform(4, 8);
    AddBlade(mesh, at + V3(0, 0, z), az, rng.Uniform(-0.2, 0.7), rng.Uniform(0.2, 0.7), length,
             [=](double s) {
               const double base = lambsquarters ? (s < 0.4 ? s / 0.4 : (1 - s) / 0.6) : std::sin(kPi * std::pow(Clamp01(s), 0.6));
               const double teeth = lambsquarters ? 1 + 0.12 * std::sin(s * 40) : 1.0;
               return hw * std::max(0.05, base) * teeth;
             },
             [=](double s, double t) { return wr * std::sin(wf * 2 * kPi * s) * std::abs(t) + 0.004 * t * t; },
             7, 5, Label::kWeed, code);
  }
}

// Purslane: a low mat of small fleshy obovate leaves on prostrate stems.
void AddPurslane(Mesh& mesh, const V3& at, Rng& rng) {
  const int stems = rng.UniformInt(3, 6);
  for (int s = 0; s < stems; ++s) {
    const double az = rng.Uniform(0, 2 * kPi);
    const int leaves = rng.UniformInt(3, 7);
    for (int k = 0; k < leaves; ++k) {
      const double r = 0.015 + 0.018 * k;
      const V3 p = at + V3(std::cos(az) * r, std::sin(az) * r, rng.Uniform(0.005, 0.03));
      const double length = rng.Uniform(0.012, 0.022);
      const double hw = length * 0.4;
      AddBlade(mesh, p, az + rng.Normal(0, 0.8), rng.Uniform(-0.1, 0.5), 0.1, length,
               [=](double x) { return hw * std::sqrt(std::max(0.0, std::sin(kPi * Clamp01(x)))); },
               [=](double, double t) { return 0.003 * (1 - t * t); }, 5, 4, Label::kWeed, kPurslane);
    }
  }
}

// Soil: a height field with fine roughness and clods (thresholded blobs of low-frequency noise).
void AddSoil(Mesh& mesh, double x0, double x1, double y0, double y1, const TofSimOptions& o, uint32_t seed) {
  constexpr double kStep = 0.008;
  const int cols = static_cast<int>((x1 - x0) / kStep) + 1, rows = static_cast<int>((y1 - y0) / kStep) + 1;
  auto height = [&](double x, double y) {
    const double rough = (FractalNoise2(static_cast<float>(x * 60), static_cast<float>(y * 60), 3, seed) - 0.5) * 2 * o.soil_roughness_m;
    const double blob = ValueNoise2(static_cast<float>(x * 22), static_cast<float>(y * 22), seed + 7);
    const double clod = blob > 0.62 ? o.clod_height_m * std::pow((blob - 0.62) / 0.38, 0.6) : 0.0;
    return rough + clod;
  };
  auto f = [&](double s, double t) {
    const double x = x0 + s * (x1 - x0), y = y0 + (t + 1) * 0.5 * (y1 - y0);
    return V3(x, y, height(x, y));
  };
  AddSurface(mesh, f, cols, rows, Label::kGround, 0);
}

}  // namespace

TofScene BuildTofScene(const TofSimOptions& o, TofCrop crop, uint64_t seed) {
  TofScene scene;
  scene.crop = crop;
  Rng rng(seed ^ 0x746f66726f77ULL);  // "tofrow"
  Rng plants_rng = rng.Fork(1), weeds_rng = rng.Fork(2);
  const double margin = 0.65;  // the view reaches ~0.45 m beyond the camera along x
  scene.x_min = -margin;
  scene.x_max = o.row_length_m + margin;
  AddSoil(scene.mesh, scene.x_min, scene.x_max, -0.45, 0.55, o, static_cast<uint32_t>(seed * 2654435761u + 11));

  if (crop == TofCrop::kBroccoli) {
    const int n = static_cast<int>(std::floor(o.row_length_m / o.broccoli_spacing_m + 1e-9)) + 1;
    for (int i = 0; i < n; ++i) {
      TofPlantTruth t;
      t.id = i + 1;
      t.x = i * o.broccoli_spacing_m + plants_rng.Normal(0, 0.03);
      t.y = plants_rng.Normal(0, 0.015);
      const size_t first = scene.mesh.triangle_count();
      AddBroccoli(scene.mesh, t, plants_rng.Uniform(o.broccoli_height_m.min, o.broccoli_height_m.max), plants_rng);
      (void)first;
      scene.plants.push_back(t);
    }
  } else {
    scene.leaf_plant.push_back(0);  // leaf id 0 = none
    const int n = static_cast<int>(std::floor(o.row_length_m / o.greenbean_spacing_m + 1e-9)) + 1;
    for (int i = 0; i < n; ++i) {
      TofPlantTruth t;
      t.id = i + 1;
      t.x = i * o.greenbean_spacing_m + plants_rng.Normal(0, 0.012);
      t.y = plants_rng.Normal(0, 0.012);
      AddGreenBean(scene.mesh, t, plants_rng.Uniform(o.greenbean_height_m.min, o.greenbean_height_m.max), plants_rng, scene.leaf_plant);
      scene.plants.push_back(t);
    }
  }
  // Heights and top-view canopy areas from the mesh itself: triangles rasterised into a 2 mm
  // top-view grid per plant (overlapping leaves count once).
  {
    std::vector<std::vector<int>> by_plant(scene.plants.size() + 1);
    for (size_t k = 0; k < scene.mesh.triangle_count(); ++k) {
      if (scene.mesh.triangle_label[k] != Label::kCrop) continue;
      const int code = scene.mesh.triangle_phytomer[k];
      const int plant = crop == TofCrop::kBroccoli ? code / 1000 : scene.leaf_plant[static_cast<size_t>(code)];
      by_plant[static_cast<size_t>(plant)].push_back(static_cast<int>(k));
    }
    constexpr double kCell = 0.002;
    for (auto& p : scene.plants) {
      const auto& tris = by_plant[static_cast<size_t>(p.id)];
      const double half = 0.4;
      const int n = static_cast<int>(2 * half / kCell);
      std::vector<uint8_t> grid(static_cast<size_t>(n) * n, 0);
      double top = 0;
      for (int k : tris) {
        const Eigen::Vector3i& t = scene.mesh.triangles[static_cast<size_t>(k)];
        Eigen::Vector2d v[3];
        for (int a = 0; a < 3; ++a) {
          const auto& q = scene.mesh.positions[static_cast<size_t>(t[a])];
          top = std::max(top, static_cast<double>(q.z()));
          v[a] = Eigen::Vector2d((q.x() - p.x + half) / kCell, (q.y() - p.y + half) / kCell);
        }
        const double area2 = (v[1] - v[0]).x() * (v[2] - v[0]).y() - (v[1] - v[0]).y() * (v[2] - v[0]).x();
        if (std::abs(area2) < 1e-12) continue;
        const int i0 = std::max(0, static_cast<int>(std::floor(std::min({v[0].x(), v[1].x(), v[2].x()}))));
        const int i1 = std::min(n - 1, static_cast<int>(std::ceil(std::max({v[0].x(), v[1].x(), v[2].x()}))));
        const int j0 = std::max(0, static_cast<int>(std::floor(std::min({v[0].y(), v[1].y(), v[2].y()}))));
        const int j1 = std::min(n - 1, static_cast<int>(std::ceil(std::max({v[0].y(), v[1].y(), v[2].y()}))));
        for (int j = j0; j <= j1; ++j)
          for (int i = i0; i <= i1; ++i) {
            const Eigen::Vector2d c(i + 0.5, j + 0.5);
            auto edge = [](const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& q) {
              return (b - a).x() * (q - a).y() - (b - a).y() * (q - a).x();
            };
            const double w0 = edge(v[1], v[2], c), w1 = edge(v[2], v[0], c), w2 = edge(v[0], v[1], c);
            if ((w0 >= 0 && w1 >= 0 && w2 >= 0) || (w0 <= 0 && w1 <= 0 && w2 <= 0)) grid[static_cast<size_t>(j) * n + i] = 1;
          }
      }
      size_t cells = 0;
      for (uint8_t g : grid) cells += g;
      p.canopy_area_m2 = cells * kCell * kCell;
      p.height_m = top;
    }
  }

  // Weeds: uniform over the field at the configured density, plus one tall weed inside or at
  // the edge of each crop canopy with some probability (occlusion).
  const double area = (scene.x_max - scene.x_min) * 0.9;
  const int count = static_cast<int>(o.weed_density_m2 * area);
  const double crop_height = crop == TofCrop::kBroccoli ? 0.5 * (o.broccoli_height_m.min + o.broccoli_height_m.max)
                                                        : 0.5 * (o.greenbean_height_m.min + o.greenbean_height_m.max);
  auto add_weed = [&](const V3& at, bool tall) {
    const double r = weeds_rng.Uniform();
    const double h = crop_height * (tall ? weeds_rng.Uniform(0.8, 1.2) : weeds_rng.Uniform(0.3, 1.1));
    if (r < 0.4) AddGrass(scene.mesh, at, h, weeds_rng);
    else if (r < 0.65) AddBroadleaf(scene.mesh, at, h, false, weeds_rng);
    else if (r < 0.85) AddBroadleaf(scene.mesh, at, h * 0.85, true, weeds_rng);
    else AddPurslane(scene.mesh, at, weeds_rng);
  };
  for (int i = 0; i < count; ++i) {
    const V3 at(weeds_rng.Uniform(scene.x_min, scene.x_max), weeds_rng.Uniform(-0.4, 0.5), 0);
    // Keep the crop stems themselves free (a weed does not grow out of the crop's crown).
    bool clash = false;
    for (const auto& p : scene.plants)
      if (std::hypot(at.x() - p.x, at.y() - p.y) < (crop == TofCrop::kBroccoli ? 0.05 : 0.015)) clash = true;
    if (!clash) add_weed(at, false);
  }
  if (crop == TofCrop::kBroccoli) {
    for (const auto& p : scene.plants) {
      if (!weeds_rng.Bernoulli(o.occluding_weed_probability)) continue;
      const double a = weeds_rng.Uniform(0, 2 * kPi), r = weeds_rng.Uniform(0.08, 0.16);
      add_weed(V3(p.x + r * std::cos(a), p.y + r * std::sin(a), 0), true);
    }
  } else {
    const int n = static_cast<int>(o.row_length_m / 0.25);
    for (int i = 0; i < n; ++i)
      if (weeds_rng.Bernoulli(o.occluding_weed_probability))
        add_weed(V3(weeds_rng.Uniform(0, o.row_length_m), weeds_rng.Normal(0, 0.05), 0), true);
  }
  return scene;
}

}  // namespace phenopod::sim
