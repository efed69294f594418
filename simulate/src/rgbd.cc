#include "phenopod/simulate/rgbd.h"

#include "phenopod/simulate/scan_folder.h"

#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/geometry.h"
#include "phenopod/core/json_io.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/parallel.h"
#include "phenopod/simulate/appearance.h"
#include "phenopod/simulate/random.h"
#include "phenopod/simulate/render.h"
#include "phenopod/simulate/sensors.h"

namespace phenopod::sim {
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;
double Radians(double deg) { return deg * kPi / 180.0; }

Eigen::Vector3f F(const Eigen::Vector3d& v) { return v.cast<float>(); }

// A closed tube from a to b (stems, petioles, pipes).
void AddTube(Mesh& m, const Eigen::Vector3d& a, const Eigen::Vector3d& b, double radius, Label label,
             Material material, int sides = 8) {
  const Eigen::Vector3d axis = (b - a).normalized();
  const Eigen::Vector3d u = axis.unitOrthogonal(), v = axis.cross(u);
  const int first = static_cast<int>(m.vertex_count());
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < sides; ++c) {
      const double t = 2 * kPi * c / sides;
      const Eigen::Vector3d n = std::cos(t) * u + std::sin(t) * v;
      m.AddVertex(F((r ? b : a) + radius * n), F(n), Eigen::Vector2f(static_cast<float>(t * radius), r ? 0.1f : 0.f));
    }
  m.AddGrid(first, 2, sides, label, 0, material, true);
}

// An axis-aligned box (posts, the pot rim is a tube).
void AddBox(Mesh& m, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, Label label, Material material) {
  for (int axis = 0; axis < 3; ++axis)
    for (int side = 0; side < 2; ++side) {
      const int u = (axis + 1) % 3, w = (axis + 2) % 3;
      Eigen::Vector3d n = Eigen::Vector3d::Zero();
      n[axis] = side ? 1 : -1;
      const int first = static_cast<int>(m.vertex_count());
      for (int i = 0; i < 2; ++i)
        for (int j = 0; j < 2; ++j) {
          Eigen::Vector3d p;
          p[axis] = side ? hi[axis] : lo[axis];
          p[u] = i ? hi[u] : lo[u];
          p[w] = j ? hi[w] : lo[w];
          m.AddVertex(F(p), F(n), Eigen::Vector2f(static_cast<float>(p[u]), static_cast<float>(p[w])));
        }
      m.AddGrid(first, 2, 2, label, 0, material);
    }
}

// A horizontal rectangle or a vertical wall as a subdivided grid (so perspective-correct textures
// and depth stay smooth).
void AddPlane(Mesh& m, const Eigen::Vector3d& origin, const Eigen::Vector3d& du, const Eigen::Vector3d& dv, int n,
              Label label, Material material) {
  const Eigen::Vector3d normal = du.cross(dv).normalized();
  const int first = static_cast<int>(m.vertex_count());
  for (int r = 0; r <= n; ++r)
    for (int c = 0; c <= n; ++c) {
      const Eigen::Vector3d p = origin + du * (double(c) / n) + dv * (double(r) / n);
      m.AddVertex(F(p), F(normal), Eigen::Vector2f(static_cast<float>(du.norm() * c / n), static_cast<float>(dv.norm() * r / n)));
    }
  m.AddGrid(first, n + 1, n + 1, label, 0, material);
}

// The ovate half-width profile along the midrib, s in [0, 1]: widest at ~30 % from the base, a
// rounded base and a pointed tip; normalised to 1 at its maximum.
double Ovate(double s) {
  static const double peak = [] {
    double best = 0;
    for (int i = 0; i <= 1000; ++i) {
      const double t = i / 1000.0;
      best = std::max(best, std::pow(t, 0.45) * std::pow(1 - t, 1.15));
    }
    return best;
  }();
  return std::pow(std::max(s, 0.0), 0.45) * std::pow(std::max(1 - s, 0.0), 1.15) / peak;
}

struct LeafBuild {
  Eigen::Vector3d base, midrib, normal;  // midrib unit, normal unit and perpendicular to it
  double length = 0, width = 0;          // width: full blade width at its widest
  double twist_rad = 0;                  // rotation of the blade about the midrib from base to tip
  double bend = 0;                       // midrib curvature along the normal (fraction of length)
  double cup = 0;                        // cupping across the blade (fraction of half-width)
};

void AddLeaf(Mesh& m, const LeafBuild& b, int id) {
  constexpr int kRows = 18, kCols = 11;
  const Eigen::Vector3d e0 = b.normal.cross(b.midrib);
  const int first = static_cast<int>(m.vertex_count());
  for (int r = 0; r < kRows; ++r) {
    const double s = double(r) / (kRows - 1);
    const double twist = b.twist_rad * s;
    const Eigen::Vector3d e = std::cos(twist) * e0 + std::sin(twist) * b.normal;
    const Eigen::Vector3d n = b.midrib.cross(e).normalized();
    const Eigen::Vector3d spine = b.base + b.midrib * (b.length * s) - b.normal * (b.bend * b.length * s * s);
    const double half = 0.5 * b.width * Ovate(s);
    for (int c = 0; c < kCols; ++c) {
      const double t = -1.0 + 2.0 * c / (kCols - 1);
      const Eigen::Vector3d p = spine + e * (half * t) + n * (b.cup * half * t * t);
      m.AddVertex(F(p), F(n), Eigen::Vector2f(static_cast<float>(half * t), static_cast<float>(b.length * s)));
    }
  }
  m.AddGrid(first, kRows, kCols, Label::kLeaf, id, Material::kLeaf);
}

// A random unit vector at `angle` from `axis`.
Eigen::Vector3d Around(const Eigen::Vector3d& axis, double angle, Rng& rng) {
  const Eigen::Vector3d u = axis.unitOrthogonal(), v = axis.cross(u);
  const double phi = rng.Uniform(0, 2 * kPi);
  return (std::cos(angle) * axis + std::sin(angle) * (std::cos(phi) * u + std::sin(phi) * v)).normalized();
}

struct Scene {
  Mesh mesh;
  std::vector<std::string> poses;  // per leaf id - 1
  std::vector<int> plant_of;       // per leaf id - 1
};

Scene BuildScene(const RgbdOptions& o, uint64_t seed, const Eigen::Vector3d& camera_position) {
  Rng rng(seed ^ 0x72676264ULL);  // "rgbd"
  Scene scene;
  Mesh& m = scene.mesh;
  // Ground, a wall behind the row, greenhouse posts and a heating pipe.
  AddPlane(m, {-2.5, -1.2, 0}, {5.0, 0, 0}, {0, 5.0, 0}, 40, Label::kGround, Material::kSoil);
  AddPlane(m, {-2.5, 2.4, 0}, {0, 0, 3.0}, {5.0, 0, 0}, 10, Label::kStructure, Material::kBackdrop);
  for (double x : {-0.62, 0.64}) AddBox(m, {x - 0.03, 0.55, 0}, {x + 0.03, 0.61, 2.2}, Label::kStructure, Material::kBench);
  AddTube(m, {-2.5, 0.32, 0.09}, {2.5, 0.32, 0.09}, 0.025, Label::kStructure, Material::kBench, 12);
  AddTube(m, {-2.5, 0.42, 0.09}, {2.5, 0.42, 0.09}, 0.025, Label::kStructure, Material::kBench, 12);
  AddTube(m, {-2.5, 0.58, 1.05}, {2.5, 0.58, 1.05}, 0.02, Label::kStructure, Material::kBench, 12);

  const int plants = o.plants_per_frame;
  const double spacing = 0.3;
  int next_id = 1;
  for (int p = 0; p < plants; ++p) {
    Rng pr = rng.Fork(10 + static_cast<uint64_t>(p));
    const Eigen::Vector3d base((p - 0.5 * (plants - 1)) * spacing + pr.Uniform(-0.04, 0.04), pr.Uniform(-0.05, 0.08), 0);
    const double pot_h = 0.2, pot_r = 0.085;
    {  // the pot: a tapered open cylinder with soil at the top
      const int sides = 24, first = static_cast<int>(m.vertex_count());
      for (int r = 0; r < 2; ++r)
        for (int c = 0; c < sides; ++c) {
          const double t = 2 * kPi * c / sides, rad = r ? pot_r : 0.8 * pot_r;
          const Eigen::Vector3d n(std::cos(t), std::sin(t), 0.15);
          m.AddVertex(F(base + Eigen::Vector3d(rad * std::cos(t), rad * std::sin(t), r ? pot_h : 0.0)), F(n.normalized()),
                      Eigen::Vector2f(static_cast<float>(t * rad), static_cast<float>(r * pot_h)));
        }
      m.AddGrid(first, 2, sides, Label::kStructure, 0, Material::kPot, true);
      AddPlane(m, base + Eigen::Vector3d(-0.07, -0.07, pot_h - 0.015), {0.14, 0, 0}, {0, 0.14, 0}, 2, Label::kGround, Material::kSoil);
    }
    const double height = pr.Uniform(0.38, 0.62);
    const Eigen::Vector3d stem0 = base + Eigen::Vector3d(0, 0, pot_h - 0.015), top = stem0 + Eigen::Vector3d(pr.Uniform(-0.03, 0.03), pr.Uniform(-0.03, 0.03), height);
    AddTube(m, stem0, top, 0.004, Label::kStem, Material::kStem);
    const int leaves = pr.UniformInt(o.leaves_min, o.leaves_max);
    double azimuth = pr.Uniform(0, 2 * kPi);
    for (int k = 0; k < leaves; ++k) {
      Rng lr = pr.Fork(100 + static_cast<uint64_t>(k));
      const double h = 0.25 + 0.75 * (k + lr.Uniform(0.0, 0.8)) / leaves;
      azimuth += Radians(137.5) + lr.Normal() * Radians(15);
      const Eigen::Vector3d node = stem0 + (top - stem0) * h;
      const Eigen::Vector3d out(std::cos(azimuth), std::sin(azimuth), 0);
      const double petiole = lr.Uniform(0.025, 0.06), rise = Radians(lr.Uniform(15, 45));
      const Eigen::Vector3d tip = node + petiole * (std::cos(rise) * out + Eigen::Vector3d(0, 0, std::sin(rise)));
      AddTube(m, node, tip, 0.0018, Label::kStem, Material::kStem, 6);

      LeafBuild b;
      b.base = tip;
      // Younger leaves at the top are smaller.
      b.length = lr.Uniform(o.leaf_length_min_m, o.leaf_length_max_m) * (1.1 - 0.3 * h);
      b.width = b.length * lr.Uniform(0.5, 0.62);
      const Eigen::Vector3d to_camera = (camera_position - tip).normalized();
      const double u = lr.Uniform();
      std::string pose;
      double tilt;
      if (u < 0.45) pose = "flat", tilt = lr.Uniform(0, 30);
      else if (u < 0.75) pose = "tilted", tilt = lr.Uniform(30, 52);
      else if (u < 0.88) pose = "twisted", tilt = lr.Uniform(5, 35), b.twist_rad = Radians(lr.Uniform(50, 90)) * (lr.Uniform() < 0.5 ? -1 : 1);
      else pose = "edge-on", tilt = lr.Uniform(62, 82);
      b.normal = Around(to_camera, Radians(tilt), lr);
      // The midrib: outwards and drooping, projected into the blade plane.
      const double droop = Radians(lr.Uniform(5, 40));
      Eigen::Vector3d g = std::cos(droop) * out - std::sin(droop) * Eigen::Vector3d::UnitZ();
      g -= g.dot(b.normal) * b.normal;
      if (g.norm() < 0.2) g = b.normal.unitOrthogonal();
      b.midrib = g.normalized();
      b.bend = lr.Uniform(0.0, 0.12);
      b.cup = lr.Uniform(0.0, 0.12);
      AddLeaf(m, b, next_id);
      scene.poses.push_back(pose);
      scene.plant_of.push_back(p + 1);
      ++next_id;
    }
  }
  return scene;
}

Eigen::Matrix4d LookAt(const Eigen::Vector3d& position, const Eigen::Vector3d& target) {
  const Eigen::Vector3d forward = (target - position).normalized();
  Eigen::Vector3d right = forward.cross(Eigen::Vector3d::UnitZ());
  if (right.norm() < 1e-6) right = Eigen::Vector3d::UnitX();
  right.normalize();
  const Eigen::Vector3d down = forward.cross(right);
  Eigen::Matrix4d t = Eigen::Matrix4d::Identity();
  t.block<3, 1>(0, 0) = right;
  t.block<3, 1>(0, 1) = down;
  t.block<3, 1>(0, 2) = forward;
  t.block<3, 1>(0, 3) = position;
  return t;
}

}  // namespace

Eigen::Matrix4d RgbdWorldFromCamera(const RgbdOptions& o) {
  const double pitch = Radians(o.pitch_deg);
  const Eigen::Vector3d position(0, -o.camera_distance_m, o.camera_height_m);
  return LookAt(position, position + Eigen::Vector3d(0, std::cos(pitch), -std::sin(pitch)));
}

RgbdFrameSim SimulateRgbdFrame(const RgbdOptions& o, uint64_t seed) {
  const Eigen::Matrix4d world_from_camera = RgbdWorldFromCamera(o);
  const Eigen::Vector3d camera_position = world_from_camera.block<3, 1>(0, 3);
  const Scene scene = BuildScene(o, seed, camera_position);
  RigCamera rig_camera = TurntableCamera(o.kinect);
  const CameraIntrinsics camera = IntrinsicsOf(rig_camera);
  Rng rng(seed ^ 0x6b696e65ULL);  // "kine"

  // Sun from behind the row, so the plants cast shadows towards the camera and on each other.
  const Eigen::Vector3d to_sun = Eigen::Vector3d(-0.35, 0.55, 0.76).normalized();
  RenderSettings settings;
  settings.supersample = 2;
  settings.appearance.seed = static_cast<uint32_t>(seed);
  settings.light.direction_to_light = F(to_sun);
  settings.light.intensity = 0.9f;
  settings.light.ambient = 0.3f;
  settings.background_top = settings.background_bottom = Eigen::Vector3f(0.5f, 0.55f, 0.6f);
  RenderResult render = Render(scene.mesh, camera, world_from_camera, settings);

  // Shadow map: a distant, narrow camera looking along the sun direction.
  CameraIntrinsics sun_camera;
  sun_camera.model = CameraModel::kPinhole;
  sun_camera.width = sun_camera.height = 900;
  const double sun_distance = 8.0;
  sun_camera.params = {450.0 / (1.6 / sun_distance), 450.0 / (1.6 / sun_distance), 450.0, 450.0};
  const Eigen::Vector3d sun_target(0, 0.2, 0.35);
  const Eigen::Matrix4d world_from_sun = LookAt(sun_target + sun_distance * to_sun, sun_target);
  RenderSettings shadow_settings = settings;
  shadow_settings.supersample = 1;
  const RenderResult sun_view = Render(scene.mesh, sun_camera, world_from_sun, shadow_settings);
  const Eigen::Matrix4d sun_from_world = world_from_sun.inverse();

  // Ground of a leaf-like colour (moss and algae on the greenhouse floor), varying in patches;
  // the sunlit patch; cast shadows.
  for (int y = 0; y < render.color.rows; ++y)
    for (int x = 0; x < render.color.cols; ++x) {
      const float z = render.depth.at<float>(y, x);
      if (z <= 0) continue;
      const Eigen::Vector3d ray = PixelToRay(camera, Eigen::Vector2d(x + 0.5, y + 0.5));
      const Eigen::Vector3d p = (world_from_camera * (ray * z).homogeneous()).head<3>();
      cv::Vec3f& c = render.color.at<cv::Vec3f>(y, x);
      const uint8_t label = render.label.at<uint8_t>(y, x);
      if (label == static_cast<uint8_t>(Label::kGround)) {
        const float moss = std::clamp(1.6f * FractalNoise2(static_cast<float>(p.x() * 3), static_cast<float>(p.y() * 3), 3,
                                                            static_cast<uint32_t>(seed) ^ 0x6d6fu) - 0.3f, 0.0f, 1.0f);
        const cv::Vec3f tint(0.75f + 0.1f * (1 - moss), 1.05f + 0.3f * moss, 0.55f);
        for (int k = 0; k < 3; ++k) c[k] *= tint[k];
      }
      const double dx = (p.x() - 0.25) / 0.45, dy = (p.y() - 0.9) / 0.3;
      if (p.z() < 0.3 && dx * dx + dy * dy < 1.0) c *= static_cast<float>(o.sun_patch_gain);
      const Eigen::Vector3d q = (sun_from_world * p.homogeneous()).head<3>();
      Eigen::Vector2d uv;
      if (ProjectToPixel(sun_camera, q, &uv)) {
        const int su = static_cast<int>(uv.x()), sv = static_cast<int>(uv.y());
        if (su >= 0 && sv >= 0 && su < sun_camera.width && sv < sun_camera.height) {
          const float blocker = sun_view.depth.at<float>(sv, su);
          if (blocker > 0 && blocker < q.z() - 0.012) c *= static_cast<float>(o.shadow_darkening);
        }
      }
    }

  RgbdFrameSim f;
  f.colour = ColourImage(render, o.kinect.noise_sigma_dn, rng);
  TurntableOptions kinect = o.kinect;
  kinect.grazing_limit_deg = o.grazing_limit_deg;
  f.depth = KinectDepth(render, kinect, camera, rng);
  // Thin stems and petioles: the Kinect's correlation window barely resolves them.
  for (int y = 0; y < f.depth.rows; ++y)
    for (int x = 0; x < f.depth.cols; ++x)
      if (render.label.at<uint8_t>(y, x) == static_cast<uint8_t>(Label::kStem) && rng.Uniform() < o.stem_dropout)
        f.depth.at<uint16_t>(y, x) = 0;
  f.labels = render.label.clone();
  f.instances = cv::Mat(render.label.size(), CV_16U, cv::Scalar(0));
  const int leaf_count = static_cast<int>(scene.poses.size());
  std::vector<int> visible(leaf_count + 1, 0);
  for (int y = 0; y < f.instances.rows; ++y)
    for (int x = 0; x < f.instances.cols; ++x)
      if (render.label.at<uint8_t>(y, x) == static_cast<uint8_t>(Label::kLeaf)) {
        const int id = render.phytomer.at<int32_t>(y, x);
        f.instances.at<uint16_t>(y, x) = static_cast<uint16_t>(id);
        if (id > 0 && id <= leaf_count) ++visible[id];
      }

  // Per leaf: its mesh truth, and its projection alone (eroded by a pixel so edge sampling does
  // not count as occlusion) to decide occlusion and overlap.
  const Eigen::Matrix4d camera_from_world = world_from_camera.inverse();
  std::vector<RgbdLeafTruth> truth(leaf_count + 1);
  std::vector<cv::Mat> alone(leaf_count + 1);
  for (int id = 1; id <= leaf_count; ++id) {
    truth[id].id = id;
    truth[id].plant = scene.plant_of[id - 1];
    truth[id].pose = scene.poses[id - 1];
    alone[id] = cv::Mat(f.instances.size(), CV_8U, cv::Scalar(0));
  }
  const Mesh& m = scene.mesh;
  std::vector<Eigen::Vector3d> normal_sum(leaf_count + 1, Eigen::Vector3d::Zero()), centroid_sum(leaf_count + 1, Eigen::Vector3d::Zero());
  for (size_t t = 0; t < m.triangle_count(); ++t) {
    const int id = m.triangle_phytomer[t];
    if (id <= 0 || m.triangle_label[t] != Label::kLeaf) continue;
    const Eigen::Vector3d a = m.positions[m.triangles[t][0]].cast<double>(), b = m.positions[m.triangles[t][1]].cast<double>(),
                          c = m.positions[m.triangles[t][2]].cast<double>();
    const Eigen::Vector3d cross = (b - a).cross(c - a);
    const double area = 0.5 * cross.norm();
    truth[id].area_m2 += area;
    normal_sum[id] += cross.dot(Eigen::Vector3d::UnitZ()) >= 0 ? cross : Eigen::Vector3d(-cross);
    centroid_sum[id] += area * (a + b + c) / 3.0;
    cv::Point pts[3];
    bool ok = true;
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector2d px;
      const Eigen::Vector3d pc = (camera_from_world * m.positions[m.triangles[t][k]].cast<double>().homogeneous()).head<3>();
      if (!ProjectToPixel(camera, pc, &px)) ok = false;
      pts[k] = cv::Point(static_cast<int>(std::lround((px.x() - 0.5) * 16)), static_cast<int>(std::lround((px.y() - 0.5) * 16)));
    }
    if (ok) cv::fillConvexPoly(alone[id], pts, 3, cv::Scalar(255), cv::LINE_8, 4);
  }
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, {3, 3});
  cv::Mat coverage(f.instances.size(), CV_8U, cv::Scalar(0));
  for (int id = 1; id <= leaf_count; ++id) {
    cv::erode(alone[id], alone[id], kernel);
    coverage += alone[id] / 255;
  }
  for (int id = 1; id <= leaf_count; ++id) {
    RgbdLeafTruth& lt = truth[id];
    const Eigen::Vector3d n = normal_sum[id].normalized();
    lt.normal_world = n;
    lt.angle_deg = std::acos(std::clamp(std::abs(n.z()), 0.0, 1.0)) * 180.0 / kPi;
    lt.centroid_world = centroid_sum[id] / std::max(lt.area_m2, 1e-12);
    lt.visible_px = visible[id];
    int projected = 0, hidden = 0, shared = 0;
    for (int y = 0; y < coverage.rows; ++y)
      for (int x = 0; x < coverage.cols; ++x) {
        if (!alone[id].at<uint8_t>(y, x)) continue;
        ++projected;
        if (f.instances.at<uint16_t>(y, x) != id) ++hidden;
        if (coverage.at<uint8_t>(y, x) > 1) ++shared;
      }
    lt.projected_px = projected;
    lt.occluded = hidden > 0.05 * std::max(projected, 1);
    lt.overlapping = lt.occluded || shared > 0.02 * std::max(projected, 1);
  }
  for (int id = 1; id <= leaf_count; ++id)
    if (truth[id].visible_px > 0) f.leaves.push_back(truth[id]);
  return f;
}

SimulatedScanSummary WriteRgbdScan(const RgbdOptions& o, uint64_t seed, const ScanIdentity& id, const fs::path& out,
                                   bool replace) {
  if (o.frames < 1) throw UsageError("--frames must be at least 1, got " + std::to_string(o.frames));
  ScanFolder folder(out, replace);
  const fs::path& staging = folder.path();

  const auto start = std::chrono::steady_clock::now();
  std::vector<RgbdFrameSim> frames(o.frames);
  Progress progress("rendering rgbd frames", static_cast<size_t>(o.frames));
  Rng seeds(seed ^ 0x66726d73ULL);  // "frms"
  std::vector<uint64_t> frame_seeds(o.frames);
  for (auto& s : frame_seeds) s = seeds.Next() >> 16;
  ParallelFor(o.frames, [&](int k) {
    frames[k] = SimulateRgbdFrame(o, frame_seeds[k]);
    progress.Tick();
  });
  progress.Finish();

  RigCamera camera = TurntableCamera(o.kinect);
  const Eigen::Matrix4d world_from_camera = RgbdWorldFromCamera(o);
  SimulatedScanSummary summary;
  Json captures = Json::array(), cameras_truth = Json::array();
  for (int k = 0; k < o.frames; ++k) {
    char name[16];
    std::snprintf(name, sizeof name, "f%02d", k);
    const std::string colour = std::string("color/") + name + ".png", depth = std::string("depth/") + name + ".png";
    WritePng(staging / colour, frames[k].colour);
    WritePng(staging / depth, frames[k].depth);
    WritePng(staging / "gt" / (std::string(name) + ".labels.png"), frames[k].labels);
    WritePng(staging / "gt" / (std::string(name) + ".instances.png"), frames[k].instances);
    Json leaves = Json::array();
    for (const auto& l : frames[k].leaves)
      leaves.push_back({{"id", l.id}, {"plant", l.plant}, {"pose", l.pose}, {"area_m2", l.area_m2},
                        {"normal_world", {l.normal_world.x(), l.normal_world.y(), l.normal_world.z()}},
                        {"angle_deg", l.angle_deg},
                        {"centroid_world", {l.centroid_world.x(), l.centroid_world.y(), l.centroid_world.z()}},
                        {"visible_px", l.visible_px}, {"projected_px", l.projected_px},
                        {"occluded", l.occluded}, {"overlapping", l.overlapping}});
    WriteJsonAtomic(staging / "gt" / (std::string(name) + ".leaves.json"),
                    {{"format", "phenopod.gt_leaves"}, {"version", 1}, {"capture", name}, {"seed", frame_seeds[k]},
                     {"world_from_camera", RowMajorFromMatrix(world_from_camera)}, {"leaves", leaves}});
    captures.push_back({{"id", name}, {"color", colour}, {"depth", depth}, {"depth_scale", 0.001}});
    cameras_truth.push_back({{"capture", name}, {"camera", camera.name}, {"image", "../" + colour},
                             {"model", CameraModelName(camera.model)}, {"width", camera.width}, {"height", camera.height},
                             {"params", *camera.params}, {"world_from_camera", RowMajorFromMatrix(world_from_camera)}});
    summary.images += 2;
    summary.phytomers += static_cast<int>(frames[k].leaves.size());
  }
  camera.pod_from_camera = world_from_camera;  // the rig frame is the world frame (z up)
  Json rig_camera = {{"name", camera.name}, {"model", CameraModelName(camera.model)}, {"width", camera.width},
                     {"height", camera.height}, {"params", *camera.params},
                     {"pod_from_camera", RowMajorFromMatrix(world_from_camera)}};
  Json rig = {{"format", "phenopod.rig"}, {"version", 1}};
  rig["cameras"] = Json::array({rig_camera});
  WriteJsonAtomic(staging / "rig.json", rig);
  WriteJsonAtomic(staging / "scan.json",
                  {{"format", "phenopod.scan"}, {"version", 1}, {"scan_id", id.scan_id}, {"plot", id.plot},
                   {"plant", id.plant}, {"date", id.date}, {"crop", "paprika"}, {"environment", "greenhouse"},
                   {"kind", "rgbd"}, {"rig", "rig.json"}, {"captures", captures}});
  WriteJsonAtomic(staging / "gt" / "cameras.json", {{"format", "phenopod.gt_cameras"}, {"version", 1}, {"images", cameras_truth}});
  summary.render_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  summary.folder = folder.Finish();
  return summary;
}

}  // namespace phenopod::sim
