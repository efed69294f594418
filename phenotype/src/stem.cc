// Stem: piecewise cylinders along the axis. Each piece is found by PCL's RANSAC cylinder
// (SACSegmentationFromNormals, SACMODEL_CYLINDER, axis prior and both radius limits set) and
// refined by Ceres with a Huber loss on the point-to-surface distance. Overlapping pieces blend
// into one continuous centre line and radius profile, so a tapering, bending stem has a
// diameter at every height.
#include <ceres/ceres.h>
#include <pcl/features/normal_3d_omp.h>
#include <pcl/ModelCoefficients.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "phenopod/core/error.h"
#include "phenopod/core/labels.h"
#include "phenopod/core/logging.h"
#include "pcl_cloud.h"
#include "phenopod/phenotype/method.h"

namespace phenopod {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kSampleStep = 0.002;  // centre-line sampling along the height
constexpr int kMinSegmentPoints = 20;

// Point-to-surface distance of a cylinder whose axis passes (cx, cy, zc) with direction
// (dx, dy, 1): a parametrisation without gauge freedom for any axis that is not horizontal,
// which the axis prior guarantees.
struct CylinderResidual {
  CylinderResidual(const Eigen::Vector3d& p, double zc) : p_(p), zc_(zc) {}
  template <class T>
  bool operator()(const T* line, const T* radius, T* residual) const {
    const T n = ceres::sqrt(line[2] * line[2] + line[3] * line[3] + T(1));
    const T d[3] = {line[2] / n, line[3] / n, T(1) / n};
    const T v[3] = {T(p_.x()) - line[0], T(p_.y()) - line[1], T(p_.z() - zc_)};
    const T along = v[0] * d[0] + v[1] * d[1] + v[2] * d[2];
    const T perp2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2] - along * along;
    residual[0] = ceres::sqrt(perp2 + T(1e-12)) - radius[0];
    return true;
  }
  Eigen::Vector3d p_;
  double zc_;
};

// The same distance with the axis direction fixed: centre offset (a, b) in the plane spanned
// by e1, e2 through c0, and the radius.
struct CircleResidual {
  CircleResidual(const Eigen::Vector3d& v, const Eigen::Vector3d& e1, const Eigen::Vector3d& e2)
      : u_(v.dot(e1)), w_(v.dot(e2)) {}
  template <class T>
  bool operator()(const T* centre, const T* radius, T* residual) const {
    const T du = T(u_) - centre[0], dw = T(w_) - centre[1];
    residual[0] = ceres::sqrt(du * du + dw * dw + T(1e-12)) - radius[0];
    return true;
  }
  double u_, w_;
};

ceres::Solver::Options SolverOptions() {
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::DENSE_QR;
  o.max_num_iterations = 50;
  o.logging_type = ceres::SILENT;
  o.num_threads = 1;
  return o;
}

double DistanceToLine(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& d) {
  const Eigen::Vector3d v = p - a;
  return (v - v.dot(d) * d).norm();
}

Eigen::Vector3d LineAt(const StemSegment& s, double z) {
  return s.point + s.axis * ((z - s.point.z()) / s.axis.z());
}

// One piece: RANSAC on the window's stem points, then Ceres on the points near that surface.
std::optional<StemSegment> FitSegment(const PlantPoints& pts, const std::vector<size_t>& ids, double z0, double z1,
                                      const PhenotypeOptions& o) {
  if (static_cast<int>(ids.size()) < kMinSegmentPoints) return std::nullopt;
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
  for (size_t i : ids) {
    const Eigen::Vector3d& p = pts.position[i];
    const Eigen::Vector3d& n = pts.normal[i];
    cloud->push_back(ToPcl(p));
    pcl::Normal pn;
    pn.normal_x = static_cast<float>(n.x());
    pn.normal_y = static_cast<float>(n.y());
    pn.normal_z = static_cast<float>(n.z());
    normals->push_back(pn);
  }
  pcl::SACSegmentationFromNormals<pcl::PointXYZ, pcl::Normal> seg;
  seg.setOptimizeCoefficients(false);  // Ceres refines with a robust loss below
  seg.setModelType(pcl::SACMODEL_CYLINDER);
  seg.setMethodType(pcl::SAC_RANSAC);
  seg.setNormalDistanceWeight(o.stem_normal_weight);
  seg.setMaxIterations(o.stem_ransac_iterations);
  seg.setDistanceThreshold(o.stem_distance_threshold_m);
  seg.setRadiusLimits(o.stem_radius_min_m, o.stem_radius_max_m);  // both, or PCL ignores them
  seg.setAxis(Eigen::Vector3f::UnitZ());
  seg.setEpsAngle(o.stem_axis_prior_deg * kPi / 180.0);
  seg.setInputCloud(cloud);
  seg.setInputNormals(normals);
  pcl::PointIndices inliers;
  pcl::ModelCoefficients coefficients;
  seg.segment(inliers, coefficients);
  if (inliers.indices.size() < static_cast<size_t>(kMinSegmentPoints / 2) || coefficients.values.size() != 7)
    return std::nullopt;

  Eigen::Vector3d a(coefficients.values[0], coefficients.values[1], coefficients.values[2]);
  Eigen::Vector3d d(coefficients.values[3], coefficients.values[4], coefficients.values[5]);
  if (d.norm() < 1e-9) return std::nullopt;
  d.normalize();
  if (d.z() < 0) d = -d;
  if (d.z() < 0.05) return std::nullopt;
  double r = coefficients.values[6];
  const double zc = 0.5 * (z0 + z1);
  const Eigen::Vector3d c = a + d * ((zc - a.z()) / d.z());

  // Refinement set: every window point near the RANSAC surface (not only its inliers, whose
  // normal term can drop good points on a noisy partial arc).
  const double band = std::max(3 * o.stem_distance_threshold_m, 0.3 * r);
  std::vector<Eigen::Vector3d> near;
  for (size_t i : ids)
    if (std::abs(DistanceToLine(pts.position[i], c, d) - r) < band) near.push_back(pts.position[i]);
  if (static_cast<int>(near.size()) < kMinSegmentPoints / 2) return std::nullopt;

  double line[4] = {c.x(), c.y(), d.x() / d.z(), d.y() / d.z()};
  ceres::Problem problem;
  for (const auto& p : near)
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<CylinderResidual, 1, 4, 1>(new CylinderResidual(p, zc)),
                             new ceres::HuberLoss(o.stem_robust_loss_m), line, &r);
  problem.SetParameterLowerBound(&r, 0, 0.5 * o.stem_radius_min_m);
  problem.SetParameterUpperBound(&r, 0, 1.5 * o.stem_radius_max_m);
  ceres::Solver::Summary summary;
  ceres::Solve(SolverOptions(), &problem, &summary);

  StemSegment s;
  s.point = Eigen::Vector3d(line[0], line[1], zc);
  s.axis = Eigen::Vector3d(line[2], line[3], 1).normalized();
  s.radius = r;
  s.z0 = z0;
  s.z1 = z1;
  double sum = 0;
  int count = 0;
  for (const auto& p : near) {
    const double e = DistanceToLine(p, s.point, s.axis) - r;
    if (std::abs(e) < band) {
      sum += e * e;
      ++count;
    }
  }
  s.inliers = count;
  s.rms_m = count > 0 ? std::sqrt(sum / count) : 0;
  if (r < o.stem_radius_min_m || r > o.stem_radius_max_m) return std::nullopt;
  if (std::acos(std::clamp(s.axis.z(), -1.0, 1.0)) > o.stem_axis_prior_deg * kPi / 180.0 + 0.05) return std::nullopt;
  return s;
}

}  // namespace

void EstimateNormalsAndCurvature(PlantPoints& points, int k, bool have_normals) {
  const size_t n = points.position.size();
  points.curvature.assign(n, 0.0);
  if (!have_normals) points.normal.assign(n, Eigen::Vector3d::UnitZ());
  if (n < 3) return;
  const pcl::PointCloud<pcl::PointXYZ>::Ptr cloud = ToPclCloud(points.position);
  // With normals given, only the leaf points need the PCA (their curvature drives Algorithm 1).
  pcl::IndicesPtr which(new std::vector<int>);
  for (size_t i = 0; i < n; ++i)
    if (!have_normals || points.label[i] == LabelValue(Label::kLeaf)) which->push_back(static_cast<int>(i));
  if (which->size() < 3) return;
  pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> ne;
  ne.setInputCloud(cloud);
  ne.setIndices(which);
  ne.setKSearch(std::min<int>(k, static_cast<int>(n)));
  pcl::PointCloud<pcl::Normal> normals;
  ne.compute(normals);
  for (size_t w = 0; w < which->size(); ++w) {
    const size_t i = static_cast<size_t>((*which)[w]);
    const auto& pn = normals[w];
    if (!std::isfinite(pn.normal_x) || !std::isfinite(pn.curvature)) continue;
    points.curvature[i] = pn.curvature;
    if (!have_normals) points.normal[i] = Eigen::Vector3d(pn.normal_x, pn.normal_y, pn.normal_z).normalized();
  }
}

Eigen::Vector3d StemModel::CentreAt(double height) const {
  if (z.size() == 1) return centre.front();
  if (height <= z.front()) {
    const Eigen::Vector3d t = (centre[1] - centre[0]) / (z[1] - z[0]);
    return centre.front() + t * (height - z.front());
  }
  if (height >= z.back()) {
    const size_t m = z.size() - 1;
    const Eigen::Vector3d t = (centre[m] - centre[m - 1]) / (z[m] - z[m - 1]);
    return centre.back() + t * (height - z.back());
  }
  const size_t i = std::upper_bound(z.begin(), z.end(), height) - z.begin();
  const double f = (height - z[i - 1]) / (z[i] - z[i - 1]);
  return (1 - f) * centre[i - 1] + f * centre[i];
}

double StemModel::RadiusAt(double height) const {
  if (height <= z.front()) return radius.front();
  if (height >= z.back()) return radius.back();
  const size_t i = std::upper_bound(z.begin(), z.end(), height) - z.begin();
  const double f = (height - z[i - 1]) / (z[i] - z[i - 1]);
  return (1 - f) * radius[i - 1] + f * radius[i];
}

Eigen::Vector3d StemModel::TangentAt(double height) const {
  if (z.size() < 2) return Eigen::Vector3d::UnitZ();
  const double h = 0.01;
  return (CentreAt(height + h) - CentreAt(height - h)).normalized();
}

double StemModel::ArcLength(double a, double b) const {
  if (b < a) std::swap(a, b);
  const int steps = std::max(1, static_cast<int>(std::ceil((b - a) / kSampleStep)));
  double length = 0;
  Eigen::Vector3d prev = CentreAt(a);
  for (int i = 1; i <= steps; ++i) {
    const Eigen::Vector3d next = CentreAt(a + (b - a) * i / steps);
    length += (next - prev).norm();
    prev = next;
  }
  return length;
}

std::optional<std::pair<double, double>> StemModel::Project(const Eigen::Vector3d& p, double margin) const {
  if (z.empty() || p.z() < z.front() - margin || p.z() > z.back() + margin) return std::nullopt;
  // The axis is within the prior angle of vertical, so the foot of p lies within a few
  // centimetres of height of p itself: search only the samples there.
  constexpr double kSearch = 0.05;
  const size_t lo = std::lower_bound(z.begin(), z.end(), p.z() - kSearch) - z.begin();
  const size_t hi = std::min(z.size() - 1, static_cast<size_t>(std::upper_bound(z.begin(), z.end(), p.z() + kSearch) - z.begin()));
  double best = 1e300, best_z = p.z();
  auto consider = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b, double za, double zb) {
    const Eigen::Vector3d ab = b - a;
    const double t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-18), 0.0, 1.0);
    const double dist = (p - (a + t * ab)).norm();
    if (dist < best) {
      best = dist;
      best_z = za + t * (zb - za);
    }
  };
  if (z.size() == 1) return std::make_pair((p - centre[0]).norm(), z[0]);
  // Beyond the ends the line continues straight (for points within `margin`).
  const Eigen::Vector3d below = CentreAt(z.front() - margin), above = CentreAt(z.back() + margin);
  if (lo == 0) consider(below, centre[0], z.front() - margin, z.front());
  if (hi >= z.size() - 1) consider(centre.back(), above, z.back(), z.back() + margin);
  for (size_t i = (lo > 0 ? lo - 1 : 0); i < hi && i + 1 < z.size(); ++i) consider(centre[i], centre[i + 1], z[i], z[i + 1]);
  return std::make_pair(best, best_z);
}

StemModel FitStem(const PlantPoints& pts, const PhenotypeOptions& o, const std::string& source) {
  std::vector<size_t> stem;
  for (size_t i = 0; i < pts.position.size(); ++i)
    if (pts.label[i] == LabelValue(Label::kStem)) stem.push_back(i);
  if (static_cast<int>(stem.size()) < o.stem_min_points)
    throw StemNotMeasured(source, std::to_string(stem.size()) + " stem-labelled point(s) (label 1); fitting the stem needs at least " +
                                 std::to_string(o.stem_min_points) + " (phenotype.stem.min_points)");
  std::sort(stem.begin(), stem.end(), [&](size_t a, size_t b) { return pts.position[a].z() < pts.position[b].z(); });
  const double zmin = pts.position[stem.front()].z(), zmax = pts.position[stem.back()].z();

  StemModel model;
  const double length = o.stem_segment_length_m;
  const double step = std::max(0.005, length * (1 - o.stem_segment_overlap));
  const int pieces = std::max(1, static_cast<int>(std::ceil((zmax - zmin - length) / step)) + 1);
  std::vector<std::optional<StemSegment>> fits(static_cast<size_t>(pieces));
  for (int k = 0; k < pieces; ++k) {
    double z0 = zmin + k * step, z1 = z0 + length;
    if (k == pieces - 1 && pieces > 1) {  // the last piece ends at the top
      z1 = std::max(z1, zmax);
      z0 = std::min(z0, z1 - length);
    }
    const auto first = std::lower_bound(stem.begin(), stem.end(), z0, [&](size_t i, double v) { return pts.position[i].z() < v; });
    const auto last = std::upper_bound(stem.begin(), stem.end(), z1, [&](double v, size_t i) { return v < pts.position[i].z(); });
    const std::vector<size_t> window(first, last);
    fits[static_cast<size_t>(k)] = FitSegment(pts, window, z0, z1, o);
    // Reconstructed clouds carry noisy normals on thin stems (|n_z| about 0.35 on the sample
    // turntable's vertical stem, where 0 is right), and the normal-weighted RANSAC then finds
    // no cylinder at all. Retry such a piece on distance alone.
    if (!fits[static_cast<size_t>(k)] && o.stem_normal_weight > 0) {
      PhenotypeOptions distance_only = o;
      distance_only.stem_normal_weight = 0;
      fits[static_cast<size_t>(k)] = FitSegment(pts, window, z0, z1, distance_only);
    }
  }
  std::vector<StemSegment> segs;
  for (const auto& f : fits)
    if (f) segs.push_back(*f);
  if (segs.empty())
    throw StemNotMeasured(source, "no stem cylinder fits the " + std::to_string(stem.size()) +
                                 " stem-labelled points (radius limits [" + std::to_string(o.stem_radius_min_m) + ", " +
                                 std::to_string(o.stem_radius_max_m) + "] m, axis within " +
                                 std::to_string(o.stem_axis_prior_deg) + " deg of +z)");
  // A piece whose centre is far from where both neighbours put it caught something else (a
  // tiller, a leaf sheath pulled away): drop it.
  if (segs.size() >= 3) {
    std::vector<bool> keep(segs.size(), true);
    for (size_t k = 0; k < segs.size(); ++k) {
      const double zc = segs[k].point.z();
      const double limit = std::max(0.01, 2 * segs[k].radius);
      int far = 0, neighbours = 0;
      for (int dk : {-1, 1}) {
        const long j = static_cast<long>(k) + dk;
        if (j < 0 || j >= static_cast<long>(segs.size())) continue;
        ++neighbours;
        if ((LineAt(segs[static_cast<size_t>(j)], zc) - segs[k].point).norm() > limit) ++far;
      }
      if (neighbours > 0 && far == neighbours) keep[k] = false;
    }
    std::vector<StemSegment> kept;
    for (size_t k = 0; k < segs.size(); ++k)
      if (keep[k]) kept.push_back(segs[k]);
    if (kept.size() < segs.size())
      model.warnings.push_back("stem fit: " + std::to_string(segs.size() - kept.size()) + " cylinder piece(s) off the axis dropped");
    if (!kept.empty()) segs = kept;
  }
  const int missing = pieces - static_cast<int>(segs.size());
  if (missing > 0 && missing * 2 >= pieces)
    model.warnings.push_back("broken stem fit: " + std::to_string(missing) + " of " + std::to_string(pieces) + " cylinder pieces failed");
  model.segments = segs;

  // Blend: each height takes the pieces covering it, weighted by a hat peaking at the piece's
  // middle, so the centre line and radius change continuously from piece to piece.
  auto blend = [&](double z, Eigen::Vector3d* c, double* r) {
    double wsum = 0;
    Eigen::Vector3d cs = Eigen::Vector3d::Zero();
    double rs = 0;
    for (const auto& s : segs) {
      const double half = 0.5 * (s.z1 - s.z0);
      const double w = 1.0 - std::abs(z - s.point.z()) / (half + 1e-9);
      if (w <= 0) continue;
      wsum += w;
      cs += w * LineAt(s, z);
      rs += w * s.radius;
    }
    if (wsum <= 0) {  // a gap or beyond the ends: the nearest piece continues
      const StemSegment* near = &segs.front();
      for (const auto& s : segs)
        if (std::abs(s.point.z() - z) < std::abs(near->point.z() - z)) near = &s;
      *c = LineAt(*near, z);
      *r = near->radius;
      return;
    }
    *c = cs / wsum;
    *r = rs / wsum;
  };
  auto sample = [&](double lo, double hi) {
    model.z.clear();
    model.centre.clear();
    model.radius.clear();
    const int n = std::max(2, static_cast<int>(std::ceil((hi - lo) / kSampleStep)) + 1);
    for (int i = 0; i < n; ++i) {
      const double z = lo + (hi - lo) * i / (n - 1);
      Eigen::Vector3d c;
      double r;
      blend(z, &c, &r);
      model.z.push_back(z);
      model.centre.push_back(c);
      model.radius.push_back(r);
    }
  };
  sample(zmin, std::max(zmax, zmin + 2 * kSampleStep));
  // The main stem's extent: stem points on this surface (a tiller's base or stray labels are not).
  double base = 1e300, top = -1e300;
  for (size_t i : stem) {
    const auto proj = model.Project(pts.position[i], 0.0);
    if (!proj) continue;
    const double r = model.RadiusAt(proj->second);
    if (proj->first < 1.5 * r + 2 * o.stem_distance_threshold_m) {
      base = std::min(base, proj->second);
      top = std::max(top, proj->second);
    }
  }
  if (base < top) sample(base, top);
  model.base_z = model.z.front();
  model.top_z = model.z.back();
  return model;
}

std::optional<double> StemDiameterAt(const StemModel& stem, const PlantPoints& pts, double z, double half,
                                     const PhenotypeOptions& o) {
  if (stem.empty()) return std::nullopt;
  const Eigen::Vector3d c0 = stem.CentreAt(z), t = stem.TangentAt(z);
  const double r0 = stem.RadiusAt(z);
  Eigen::Vector3d e1 = Eigen::Vector3d::UnitX() - t.x() * t;
  if (e1.norm() < 1e-6) e1 = Eigen::Vector3d::UnitY() - t.y() * t;
  e1.normalize();
  const Eigen::Vector3d e2 = t.cross(e1);
  std::vector<Eigen::Vector3d> slab;
  for (size_t i = 0; i < pts.position.size(); ++i) {
    if (pts.label[i] != LabelValue(Label::kStem)) continue;
    const Eigen::Vector3d v = pts.position[i] - c0;
    const double along = v.dot(t);
    if (std::abs(along) > half) continue;
    const Eigen::Vector3d perp = v - along * t;
    if (std::abs(perp.norm() - r0) > std::max(0.5 * r0, 3 * o.stem_distance_threshold_m)) continue;
    slab.push_back(perp);
  }
  if (slab.size() < 10) return std::nullopt;
  double centre[2] = {0, 0};
  double r = r0;
  ceres::Problem problem;
  for (const auto& v : slab)
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<CircleResidual, 1, 2, 1>(new CircleResidual(v, e1, e2)),
                             new ceres::HuberLoss(o.stem_robust_loss_m), centre, &r);
  problem.SetParameterLowerBound(&r, 0, 0.5 * o.stem_radius_min_m);
  problem.SetParameterUpperBound(&r, 0, 1.5 * o.stem_radius_max_m);
  ceres::Solver::Summary summary;
  ceres::Solve(SolverOptions(), &problem, &summary);
  if (!summary.IsSolutionUsable() || std::hypot(centre[0], centre[1]) > r0) return std::nullopt;
  return 2 * r;
}

}  // namespace phenopod
