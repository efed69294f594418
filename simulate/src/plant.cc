#include "phenopod/simulate/plant.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

namespace phenopod::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;
double Radians(double deg) { return deg * kPi / 180.0; }
double Degrees(double rad) { return rad * 180.0 / kPi; }

// Steps of the midrib integration; also the blade's rows. 10 % of the length is step 12.
constexpr int kMidribSteps = 120;
constexpr int kBladeColumns = 9;  // odd, so the midrib is a vertex column
constexpr int kStemColumns = 24;
constexpr double kStemRowSpacing = 0.005;
// The sheath flares slightly at its collar: +10 % diameter, decaying over about a centimetre.
constexpr double kCollarBulge = 0.10;
constexpr double kCollarBulgeWidth = 0.008;

Eigen::Vector3f F(const Eigen::Vector3d& v) { return v.cast<float>(); }

double Draw(Rng& rng, const Range& r) { return rng.Uniform(r.min, r.max); }

// Area-weighted vertex normals for the vertices and triangles added since the given counts.
void SmoothNormals(Mesh& mesh, size_t first_vertex, size_t first_triangle) {
  std::vector<Eigen::Vector3f> sum(mesh.positions.size() - first_vertex, Eigen::Vector3f::Zero());
  for (size_t t = first_triangle; t < mesh.triangles.size(); ++t) {
    const Eigen::Vector3i& tri = mesh.triangles[t];
    const Eigen::Vector3f n = (mesh.positions[tri[1]] - mesh.positions[tri[0]])
                                  .cross(mesh.positions[tri[2]] - mesh.positions[tri[0]]);
    for (int k = 0; k < 3; ++k)
      if (static_cast<size_t>(tri[k]) >= first_vertex) sum[tri[k] - first_vertex] += n;
  }
  for (size_t i = 0; i < sum.size(); ++i) {
    const float norm = sum[i].norm();
    if (norm > 0) mesh.normals[first_vertex + i] = sum[i] / norm;
  }
}

// Blade width profile: narrow at the collar, widest at 35 % of the length, zero at the tip.
double WidthProfile(double u) {
  constexpr double kBase = 0.3;
  constexpr double kWidest = 0.35;
  if (u <= kWidest) return kBase + (1 - kBase) * std::sin(0.5 * kPi * u / kWidest);
  return std::pow(std::cos(0.5 * kPi * (u - kWidest) / (1 - kWidest)), 0.7);
}

Eigen::Vector3d RotateAbout(const Eigen::Vector3d& v, const Eigen::Vector3d& axis, double angle) {
  return Eigen::AngleAxisd(angle, axis.normalized()) * v;
}

// One shoot (the main stem or a tiller): stem sheaths, blades, top. Appends to `plant.mesh`.
struct ShootSpec {
  StemAxis axis;
  std::vector<double> collars;  // heights above the base
  double base_diameter = 0;
  double top_ratio = 0.6;
  bool whorl = false;
  bool main = true;  // the main stem carries phytomer ids; a tiller's parts have phytomer 0
  Label stem_label = Label::kStem;
  Label leaf_label = Label::kLeaf;
};

double ShootDiameter(const ShootSpec& s, double z) {
  const double top = s.collars.empty() ? s.axis.height : s.collars.back();
  const double t = std::clamp(z / std::max(top, 1e-6), 0.0, 1.2);
  double d = s.base_diameter * (1.0 - (1.0 - s.top_ratio) * t);
  for (double c : s.collars) {
    const double x = (z - c) / kCollarBulgeWidth;
    if (std::abs(x) < 6) d *= 1.0 + kCollarBulge * std::exp(-x * x);
  }
  return std::max(d, 0.002);
}

// A frame perpendicular to the axis at z, continuous along the axis.
void AxisFrame(const StemAxis& axis, double z, Eigen::Vector3d* e1, Eigen::Vector3d* e2) {
  const Eigen::Vector3d t = axis.Tangent(z);
  Eigen::Vector3d x = Eigen::Vector3d::UnitX();
  *e1 = (x - x.dot(t) * t).normalized();
  *e2 = t.cross(*e1);
}

void AddTube(Mesh& mesh, const ShootSpec& s, double z0, double z1, int phytomer, Label label,
             Material material) {
  const int rows = std::max(4, static_cast<int>(std::ceil((z1 - z0) / kStemRowSpacing)) + 1);
  const size_t first_vertex = mesh.positions.size();
  for (int r = 0; r < rows; ++r) {
    const double z = z0 + (z1 - z0) * r / (rows - 1);
    const double radius = 0.5 * ShootDiameter(s, z);
    Eigen::Vector3d e1, e2;
    AxisFrame(s.axis, z, &e1, &e2);
    const Eigen::Vector3d centre = s.axis.At(z);
    for (int c = 0; c < kStemColumns; ++c) {
      const double phi = 2 * kPi * c / kStemColumns;
      const Eigen::Vector3d radial = std::cos(phi) * e1 + std::sin(phi) * e2;
      mesh.AddVertex(F(centre + radius * radial), F(radial), Eigen::Vector2f(z, phi * radius));
    }
  }
  mesh.AddGrid(static_cast<int>(first_vertex), rows, kStemColumns, label, phytomer, material, /*wrap_cols=*/true);
}

// A closing cone: the young whorl (rolled leaves) or the bare stem tip.
void AddCone(Mesh& mesh, const ShootSpec& s, double z0, double length, Label label, Material material) {
  const int rows = 12;
  const size_t first_vertex = mesh.positions.size();
  const size_t first_triangle = mesh.triangles.size();
  const Eigen::Vector3d t = s.axis.Tangent(z0);
  Eigen::Vector3d e1, e2;
  AxisFrame(s.axis, z0, &e1, &e2);
  const double r0 = 0.5 * ShootDiameter(s, z0);
  for (int r = 0; r < rows; ++r) {
    const double f = static_cast<double>(r) / (rows - 1);
    const Eigen::Vector3d centre = s.axis.At(z0) + t * (length * f);
    const double radius = std::max(0.0005, r0 * (1 - f) * (1 - 0.3 * f));
    const double twist = 0.8 * f;  // rolled leaves spiral
    for (int c = 0; c < kStemColumns; ++c) {
      const double phi = 2 * kPi * c / kStemColumns + twist;
      const Eigen::Vector3d radial = std::cos(phi) * e1 + std::sin(phi) * e2;
      mesh.AddVertex(F(centre + radius * radial), F(radial), Eigen::Vector2f(z0 + length * f, phi * radius));
    }
  }
  mesh.AddGrid(static_cast<int>(first_vertex), rows, kStemColumns, label, 0, material, true);
  SmoothNormals(mesh, first_vertex, first_triangle);
}

struct BladeSpec {
  double insertion_deg, azimuth_deg, length, max_width, droop_deg, twist_deg, curl_deg, fold;
};

// Midrib from the collar: the angle from the stem axis grows from the insertion angle by
// droop * u^2 towards the tip; unit-speed integration makes the arc length exactly `length`.
std::vector<Eigen::Vector3d> Midrib(const Eigen::Vector3d& collar, const Eigen::Vector3d& up,
                                    const Eigen::Vector3d& out, const BladeSpec& b) {
  const Eigen::Vector3d side = up.cross(out);
  std::vector<Eigen::Vector3d> points{collar};
  const double ds = b.length / kMidribSteps;
  for (int k = 0; k < kMidribSteps; ++k) {
    const double u = (k + 0.5) / kMidribSteps;
    const double phi = std::min(Radians(b.insertion_deg + b.droop_deg * u * u), Radians(170));
    const double psi = Radians(b.curl_deg) * u;
    const Eigen::Vector3d horizontal = std::cos(psi) * out + std::sin(psi) * side;
    points.push_back(points.back() + ds * (std::cos(phi) * up + std::sin(phi) * horizontal));
  }
  return points;
}

LeafTruth AddBlade(Mesh& mesh, const ShootSpec& s, double z, int phytomer, BladeSpec b) {
  LeafTruth leaf;
  const Eigen::Vector3d up = s.axis.Tangent(z);
  Eigen::Vector3d out(std::cos(Radians(b.azimuth_deg)), std::sin(Radians(b.azimuth_deg)), 0);
  out = (out - out.dot(up) * up).normalized();
  leaf.node = s.axis.At(z);
  leaf.collar = leaf.node + 0.5 * ShootDiameter(s, z) * out;

  // Low, drooping leaves must not go through the ground: lessen the droop until the blade clears.
  std::vector<Eigen::Vector3d> midrib = Midrib(leaf.collar, up, out, b);
  for (int tries = 0; tries < 20; ++tries) {
    double lowest = 1e9;
    for (const auto& p : midrib) lowest = std::min(lowest, p.z());
    if (lowest > s.axis.base.z() + 0.02) break;
    b.droop_deg *= 0.8;
    midrib = Midrib(leaf.collar, up, out, b);
  }

  const size_t first_vertex = mesh.positions.size();
  const size_t first_triangle = mesh.triangles.size();
  const Eigen::Vector3d side0 = up.cross(out).normalized();
  for (int k = 0; k <= kMidribSteps; ++k) {
    const double u = static_cast<double>(k) / kMidribSteps;
    const Eigen::Vector3d tangent =
        (midrib[std::min(k + 1, kMidribSteps)] - midrib[std::max(k - 1, 0)]).normalized();
    Eigen::Vector3d lateral = RotateAbout(side0, up, Radians(b.curl_deg) * u);
    lateral = (lateral - lateral.dot(tangent) * tangent).normalized();
    lateral = RotateAbout(lateral, tangent, Radians(b.twist_deg) * u);
    const Eigen::Vector3d normal = tangent.cross(lateral);
    const double half_width = 0.5 * b.max_width * WidthProfile(u);
    for (int c = 0; c < kBladeColumns; ++c) {
      const double v = -1.0 + 2.0 * c / (kBladeColumns - 1);
      const Eigen::Vector3d p = midrib[k] + v * half_width * lateral + b.fold * std::abs(v) * half_width * normal;
      mesh.AddVertex(F(p), F(normal), Eigen::Vector2f(u * b.length, v * half_width));
    }
  }
  const Label label = s.leaf_label;
  const int id = s.main ? phytomer : 0;
  mesh.AddGrid(static_cast<int>(first_vertex), kMidribSteps + 1, kBladeColumns, label, id, Material::kLeaf);
  SmoothNormals(mesh, first_vertex, first_triangle);

  leaf.phytomer = phytomer;
  leaf.insertion_angle_deg = b.insertion_deg;
  leaf.azimuth_param_deg = b.azimuth_deg;
  leaf.length_param_m = b.length;
  leaf.max_width_param_m = b.max_width;
  leaf.droop_deg = b.droop_deg;
  leaf.twist_deg = b.twist_deg;
  leaf.midrib = midrib;
  leaf.first_vertex = static_cast<int>(first_vertex);
  leaf.vertex_count = static_cast<int>(mesh.positions.size() - first_vertex);

  // Traits measured on the built geometry, with FORMATS.md's definitions.
  leaf.leaf_length_m = 0;
  for (size_t k = 1; k < midrib.size(); ++k) leaf.leaf_length_m += (midrib[k] - midrib[k - 1]).norm();
  leaf.leaf_max_width_m = 0;
  for (int k = 0; k <= kMidribSteps; ++k) {
    double across = 0;
    for (int c = 1; c < kBladeColumns; ++c)
      across += (mesh.positions[first_vertex + k * kBladeColumns + c] -
                 mesh.positions[first_vertex + k * kBladeColumns + c - 1]).cast<double>().norm();
    leaf.leaf_max_width_m = std::max(leaf.leaf_max_width_m, across);
  }
  leaf.leaf_area_m2 = 0;
  for (size_t t = first_triangle; t < mesh.triangles.size(); ++t) {
    const Eigen::Vector3i& tri = mesh.triangles[t];
    leaf.leaf_area_m2 += 0.5 * (mesh.positions[tri[1]] - mesh.positions[tri[0]]).cast<double>()
                                   .cross((mesh.positions[tri[2]] - mesh.positions[tri[0]]).cast<double>()).norm();
  }
  // The chord from the collar to the midrib point at 10 % of the length (step 12 of 120).
  const Eigen::Vector3d chord = midrib[kMidribSteps / 10] - leaf.collar;
  leaf.leaf_angle_deg = Degrees(std::acos(std::clamp(chord.normalized().dot(up), -1.0, 1.0)));
  double azimuth = Degrees(std::atan2(chord.y(), chord.x()));
  if (azimuth < 0) azimuth += 360;
  leaf.leaf_azimuth_deg = azimuth;
  return leaf;
}

std::vector<LeafTruth> BuildShoot(Mesh& mesh, const ShootSpec& s, const PlantOptions& o, Rng& rng,
                                  double first_azimuth, double size_scale) {
  std::vector<LeafTruth> leaves;
  double below = 0;
  for (size_t k = 0; k < s.collars.size(); ++k) {
    const int phytomer = s.main ? static_cast<int>(k) + 1 : 0;
    AddTube(mesh, s, below, s.collars[k], phytomer, s.stem_label, Material::kStem);
    below = s.collars[k];
  }
  for (size_t k = 0; k < s.collars.size(); ++k) {
    BladeSpec b;
    b.insertion_deg = Draw(rng, o.insertion_angle_deg);
    b.azimuth_deg = std::fmod(first_azimuth + 180.0 * k + rng.Normal(0, o.phyllotaxis_jitter_deg) + 720, 360);
    // Leaves grow longer up the stem, then shorter near the top, as in sorghum.
    const double position = static_cast<double>(k) / std::max<size_t>(1, s.collars.size() - 1);
    const double profile = 0.6 + 0.4 * std::sin(kPi * std::min(1.0, 0.3 + 0.9 * position));
    const double drawn_length = Draw(rng, o.leaf_length_m);
    b.length = std::clamp(drawn_length * profile * size_scale, o.leaf_length_m.min * size_scale, o.leaf_length_m.max);
    b.max_width = Draw(rng, o.leaf_max_width_m) * std::sqrt(size_scale);
    b.droop_deg = Draw(rng, o.droop_deg);
    b.twist_deg = Draw(rng, o.twist_deg) * (rng.Bernoulli(0.5) ? 1 : -1);
    b.curl_deg = rng.Normal(0, 8);
    b.fold = o.blade_fold;
    const int phytomer = static_cast<int>(k) + 1;
    leaves.push_back(AddBlade(mesh, s, s.collars[k], phytomer, b));
    if (!s.main) leaves.back().phytomer = 0;
  }
  const double top = s.collars.empty() ? 0 : s.collars.back();
  if (s.whorl) {
    AddCone(mesh, s, top, rng.Uniform(0.06, 0.15) * size_scale, s.leaf_label, Material::kLeaf);
  } else {
    AddCone(mesh, s, top, 0.02, s.stem_label, Material::kStem);
  }
  return leaves;
}

}  // namespace

Eigen::Vector3d StemAxis::At(double z) const {
  const double t = z / height;
  return base + Eigen::Vector3d(lean.x() * t * t, lean.y() * t * t, z);
}

Eigen::Vector3d StemAxis::Tangent(double z) const {
  const double t = z / height;
  return Eigen::Vector3d(2 * lean.x() * t / height, 2 * lean.y() * t / height, 1).normalized();
}

double StemAxis::ArcLength(double z0, double z1) const {
  constexpr int kSteps = 200;
  double length = 0;
  for (int i = 0; i < kSteps; ++i)
    length += (At(z0 + (z1 - z0) * (i + 1) / kSteps) - At(z0 + (z1 - z0) * i / kSteps)).norm();
  return length;
}

Plant BuildSorghum(const PlantOptions& o, uint64_t seed, const Eigen::Vector3d& base, Label label_override) {
  Rng rng(seed);
  Rng shape = rng.Fork(1), leaves_rng = rng.Fork(2), parts = rng.Fork(3);
  Plant plant;
  ShootSpec s;
  if (label_override != Label::kUnlabeled) {
    s.stem_label = label_override;
    s.leaf_label = label_override;
    s.main = false;
  }
  const int nodes = shape.UniformInt(o.node_count_min, o.node_count_max);
  const double first = Draw(shape, o.first_internode_m);
  const double growth = Draw(shape, o.internode_growth);
  double z = 0, internode = first;
  for (int k = 0; k < nodes; ++k) {
    z += internode;
    s.collars.push_back(z);
    internode *= growth;
  }
  s.base_diameter = Draw(shape, o.base_diameter_m);
  s.top_ratio = Draw(shape, o.top_diameter_ratio);
  s.axis.base = base;
  s.axis.height = z;
  const double lean_direction = shape.Uniform(0, 2 * kPi);
  const double lean = Draw(shape, o.stem_lean) * z;
  s.axis.lean = Eigen::Vector2d(std::cos(lean_direction), std::sin(lean_direction)) * lean;
  s.whorl = parts.Bernoulli(o.whorl_probability);

  plant.axis = s.axis;
  plant.collar_heights = s.collars;
  plant.base_diameter_m = s.base_diameter;
  plant.top_diameter_ratio = s.top_ratio;
  plant.has_whorl = s.whorl;
  plant.leaves = BuildShoot(plant.mesh, s, o, leaves_rng, shape.Uniform(0, 360), 1.0);
  if (label_override != Label::kUnlabeled) plant.leaves.clear();

  // A tiller: a smaller shoot from the base, leaning away from the main stem.
  plant.has_tiller = parts.Bernoulli(o.tiller_probability);
  if (plant.has_tiller) {
    ShootSpec t = s;
    t.main = false;
    t.whorl = true;
    const double direction = parts.Uniform(0, 2 * kPi);
    const Eigen::Vector2d away(std::cos(direction), std::sin(direction));
    t.axis.base = base + Eigen::Vector3d(away.x(), away.y(), 0) * (0.6 * s.base_diameter + 0.01);
    const int tiller_nodes = parts.UniformInt(2, 4);
    t.collars.clear();
    double tz = 0, ti = first * 0.8;
    for (int k = 0; k < tiller_nodes; ++k) {
      tz += ti;
      t.collars.push_back(tz);
      ti *= growth;
    }
    t.axis.height = tz;
    t.axis.lean = away * std::tan(Radians(parts.Uniform(12, 25))) * tz;
    t.base_diameter = 0.6 * s.base_diameter;
    BuildShoot(plant.mesh, t, o, parts, parts.Uniform(0, 360), 0.5);
  }

  // Phytomer truths of the main stem, FORMATS.md definitions.
  for (size_t k = 0; k < plant.leaves.size(); ++k) {
    LeafTruth& leaf = plant.leaves[k];
    const double z1 = s.collars[k];
    const double z0 = k == 0 ? 0.0 : s.collars[k - 1];
    leaf.node_height_m = leaf.node.z();
    leaf.internode_length_m = s.axis.ArcLength(z0, z1);
    leaf.stem_diameter_m = ShootDiameter(s, 0.5 * (z0 + z1));
  }
  plant.plant_height_m = -1e9;
  for (const auto& p : plant.mesh.positions) plant.plant_height_m = std::max(plant.plant_height_m, static_cast<double>(p.z()));
  return plant;
}

double StemDiameterAt(const Plant& plant, double z) {
  ShootSpec s;
  s.axis = plant.axis;
  s.collars = plant.collar_heights;
  s.base_diameter = plant.base_diameter_m;
  s.top_ratio = plant.top_diameter_ratio;
  return ShootDiameter(s, z);
}

Mesh WithWind(const Plant& plant, double sigma_deg, Rng& rng) {
  Mesh mesh = plant.mesh;
  for (const auto& leaf : plant.leaves) {
    const Eigen::Vector3d out = (leaf.midrib[1] - leaf.midrib[0]);
    const Eigen::Vector3d axis = Eigen::Vector3d::UnitZ().cross(out);
    if (axis.norm() < 1e-9) continue;
    const Eigen::Matrix3d r = Eigen::AngleAxisd(Radians(rng.Normal(0, sigma_deg)), axis.normalized()).toRotationMatrix();
    const Eigen::Matrix3d twist = Eigen::AngleAxisd(Radians(rng.Normal(0, sigma_deg)), out.normalized()).toRotationMatrix();
    const Eigen::Matrix3d m = r * twist;
    for (int i = leaf.first_vertex; i < leaf.first_vertex + leaf.vertex_count; ++i) {
      const Eigen::Vector3d p = mesh.positions[i].cast<double>() - leaf.collar;
      mesh.positions[i] = F(leaf.collar + m * p);
      mesh.normals[i] = F(m * mesh.normals[i].cast<double>());
    }
  }
  return mesh;
}

Json Plant::TruthJson() const {
  Json phytomers = Json::array();
  double area = 0, internode_sum = 0, diameter_sum = 0;
  for (const auto& l : leaves) {
    phytomers.push_back({{"phytomer", l.phytomer},
                         {"node", {l.node.x(), l.node.y(), l.node.z()}},
                         {"node_height_m", l.node_height_m},
                         {"internode_length_m", l.internode_length_m},
                         {"stem_diameter_m", l.stem_diameter_m},
                         {"leaf_length_m", l.leaf_length_m},
                         {"leaf_max_width_m", l.leaf_max_width_m},
                         {"leaf_area_m2", l.leaf_area_m2},
                         {"leaf_angle_deg", l.leaf_angle_deg},
                         {"leaf_azimuth_deg", l.leaf_azimuth_deg},
                         {"collar", {l.collar.x(), l.collar.y(), l.collar.z()}},
                         {"construction",
                          {{"insertion_angle_deg", l.insertion_angle_deg},
                           {"azimuth_deg", l.azimuth_param_deg},
                           {"length_m", l.length_param_m},
                           {"max_width_m", l.max_width_param_m},
                           {"droop_deg", l.droop_deg},
                           {"twist_deg", l.twist_deg}}}});
    area += l.leaf_area_m2;
    internode_sum += l.internode_length_m;
    diameter_sum += l.stem_diameter_m;
  }
  const double n = static_cast<double>(std::max<size_t>(1, leaves.size()));
  return {{"plant_height_m", plant_height_m},
          {"stem_base", {axis.base.x(), axis.base.y(), axis.base.z()}},
          {"node_count", leaves.size()},
          {"leaf_count", leaves.size()},
          {"leaf_area_total_m2", area},
          {"internode_length_mean_m", internode_sum / n},
          {"stem_diameter_mean_m", diameter_sum / n},
          {"stem_diameter_base_m", leaves.empty() ? 0.0 : leaves.front().stem_diameter_m},
          {"has_whorl", has_whorl},
          {"has_tiller", has_tiller},
          {"phytomers", phytomers}};
}

}  // namespace phenopod::sim
