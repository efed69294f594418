// Leaf traits from a blade's points (FORMATS.md definitions):
// - the midrib is a principal curve: centroids of bands across the blade, first banded by the
//   geodesic distance from the collar, then (twice) by arc length along the curve itself, with
//   the collar prepended and the farthest point as the tip; its arc length is the leaf length;
// - the width of each band is the spread of the points across the curve, corrected for the
//   expected gap between the outermost samples and the edge, and for the blade's V fold;
// - the area is the sum of a local Delaunay triangulation in the blade's own (arc length,
//   across) parameter plane (OpenCV Subdiv2D), long edges dropped, plus the strip of half a
//   sample spacing that a sampled edge loses along the boundary;
// - angle and azimuth from the chord collar -> midrib point at 10 % of the length.
#include <opencv2/imgproc.hpp>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <unordered_map>

#include "phenopod/phenotype/method.h"

namespace phenopod {

namespace {

constexpr double kPi = 3.14159265358979323846;

struct Projection {
  double t = 0;             // arc length of the foot
  Eigen::Vector3d foot;     // on the polyline
  Eigen::Vector3d tangent;  // of the segment
};

std::vector<double> Cumulative(const std::vector<Eigen::Vector3d>& poly) {
  std::vector<double> s(poly.size(), 0.0);
  for (size_t i = 1; i < poly.size(); ++i) s[i] = s[i - 1] + (poly[i] - poly[i - 1]).norm();
  return s;
}

Projection Project(const std::vector<Eigen::Vector3d>& poly, const std::vector<double>& cum, const Eigen::Vector3d& p) {
  Projection best;
  double best_d = 1e300;
  for (size_t i = 0; i + 1 < poly.size(); ++i) {
    const Eigen::Vector3d ab = poly[i + 1] - poly[i];
    const double len2 = ab.squaredNorm();
    if (len2 < 1e-18) continue;
    const double f = std::clamp((p - poly[i]).dot(ab) / len2, 0.0, 1.0);
    const Eigen::Vector3d foot = poly[i] + f * ab;
    const double d = (p - foot).squaredNorm();
    if (d < best_d) {
      best_d = d;
      best.t = cum[i] + f * std::sqrt(len2);
      best.foot = foot;
      best.tangent = ab / std::sqrt(len2);
    }
  }
  if (best_d == 1e300) {
    best.foot = poly.front();
    best.tangent = Eigen::Vector3d::UnitZ();
  }
  return best;
}

// Centroids of the points banded by `key`, in band order.
std::vector<Eigen::Vector3d> BandCentroids(const std::vector<Eigen::Vector3d>& points, const std::vector<double>& key,
                                           double band) {
  std::map<long, std::pair<Eigen::Vector3d, int>> bins;
  for (size_t i = 0; i < points.size(); ++i) {
    auto& b = bins[static_cast<long>(std::floor(key[i] / band))];
    if (b.second == 0) b.first.setZero();
    b.first += points[i];
    ++b.second;
  }
  // Trailing bands much sparser than the blade's middle are its tip, or one corner of a blunt
  // end; their centroids would bend the curve sideways. The tip extension below recovers them.
  std::vector<int> counts;
  for (const auto& [index, b] : bins) counts.push_back(b.second);
  std::vector<int> sorted = counts;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 2), sorted.end());
  const int median = sorted.empty() ? 0 : sorted[sorted.size() / 2];
  size_t end = counts.size();
  while (end > 1 && counts[end - 1] < 0.3 * median) --end;
  std::vector<Eigen::Vector3d> out;
  size_t k = 0;
  for (const auto& [index, b] : bins) {
    if (k++ >= end) break;
    if (b.second >= 2) out.push_back(b.first / b.second);
  }
  return out;
}

std::vector<Eigen::Vector3d> Smooth(const std::vector<Eigen::Vector3d>& poly) {
  if (poly.size() < 4) return poly;
  std::vector<Eigen::Vector3d> out = poly;
  for (size_t i = 1; i + 1 < poly.size(); ++i) out[i] = 0.25 * poly[i - 1] + 0.5 * poly[i] + 0.25 * poly[i + 1];
  return out;
}

Eigen::Vector3d PointAtArcLength(const std::vector<Eigen::Vector3d>& poly, double s) {
  double acc = 0;
  for (size_t i = 0; i + 1 < poly.size(); ++i) {
    const double len = (poly[i + 1] - poly[i]).norm();
    if (acc + len >= s && len > 0) return poly[i] + (poly[i + 1] - poly[i]) * ((s - acc) / len);
    acc += len;
  }
  return poly.back();
}

uint64_t Key(float x, float y) {
  uint32_t a, b;
  std::memcpy(&a, &x, 4);
  std::memcpy(&b, &y, 4);
  return (static_cast<uint64_t>(a) << 32) | b;
}

// Area of a surface sampled by `xyz`, triangulated by Delaunay in the parameter plane `uv`.
double TriangulatedArea(const std::vector<Eigen::Vector2d>& uv, const std::vector<Eigen::Vector3d>& xyz) {
  const size_t n = uv.size();
  if (n < 3) return 0;
  // Millimetres, so the integer bounding rectangle Subdiv2D wants is not degenerate.
  constexpr double kScale = 1000.0;
  double minx = 1e300, miny = 1e300, maxx = -1e300, maxy = -1e300;
  for (const auto& p : uv) {
    minx = std::min(minx, p.x() * kScale);
    miny = std::min(miny, p.y() * kScale);
    maxx = std::max(maxx, p.x() * kScale);
    maxy = std::max(maxy, p.y() * kScale);
  }
  const cv::Rect rect(static_cast<int>(std::floor(minx)) - 2, static_cast<int>(std::floor(miny)) - 2,
                      static_cast<int>(std::ceil(maxx - minx)) + 5, static_cast<int>(std::ceil(maxy - miny)) + 5);
  cv::Subdiv2D subdiv(rect);
  std::unordered_map<uint64_t, size_t> index;
  index.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    const cv::Point2f q(static_cast<float>(uv[i].x() * kScale), static_cast<float>(uv[i].y() * kScale));
    if (!index.emplace(Key(q.x, q.y), i).second) continue;  // a duplicate site
    subdiv.insert(q);
  }
  std::vector<cv::Vec6f> tris;
  subdiv.getTriangleList(tris);
  struct Tri {
    size_t a, b, c;
    double longest;
  };
  std::vector<Tri> kept;
  std::vector<double> edges;
  for (const auto& t : tris) {
    size_t id[3];
    bool ok = true;
    for (int k = 0; k < 3 && ok; ++k) {
      const auto it = index.find(Key(t[2 * k], t[2 * k + 1]));
      if (it == index.end()) ok = false;  // a corner of Subdiv2D's outer triangle
      else id[k] = it->second;
    }
    if (!ok) continue;
    const double l0 = (xyz[id[0]] - xyz[id[1]]).norm(), l1 = (xyz[id[1]] - xyz[id[2]]).norm(), l2 = (xyz[id[2]] - xyz[id[0]]).norm();
    kept.push_back({id[0], id[1], id[2], std::max({l0, l1, l2})});
    edges.push_back(l0);
    edges.push_back(l1);
    edges.push_back(l2);
  }
  if (kept.empty()) return 0;
  std::nth_element(edges.begin(), edges.begin() + static_cast<long>(edges.size() / 2), edges.end());
  const double cutoff = 3.0 * edges[edges.size() / 2];
  double area = 0;
  std::map<std::pair<size_t, size_t>, int> edge_use;
  for (const auto& t : kept) {
    if (t.longest > cutoff) continue;  // spans a gap or the concave outline
    area += 0.5 * (xyz[t.b] - xyz[t.a]).cross(xyz[t.c] - xyz[t.a]).norm();
    for (auto [p, q] : {std::pair{t.a, t.b}, std::pair{t.b, t.c}, std::pair{t.c, t.a}}) ++edge_use[std::minmax(p, q)];
  }
  double boundary = 0;
  for (const auto& [e, uses] : edge_use)
    if (uses == 1) boundary += (xyz[e.first] - xyz[e.second]).norm();
  // The outermost samples lie on average half a spacing inside the true edge (for a regular
  // grid exactly; for uniform random samples the chain of boundary points does the same).
  const double spacing = std::sqrt(area / static_cast<double>(n));
  return area + 0.5 * spacing * boundary;
}

}  // namespace

double PatchArea(const std::vector<Eigen::Vector3d>& points) {
  if (points.size() < 3) return 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : points) mean += p;
  mean /= static_cast<double>(points.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : points) cov += (p - mean) * (p - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  const Eigen::Vector3d a = eig.eigenvectors().col(2), b = eig.eigenvectors().col(1);
  std::vector<Eigen::Vector2d> uv;
  uv.reserve(points.size());
  for (const auto& p : points) uv.emplace_back((p - mean).dot(a), (p - mean).dot(b));
  return TriangulatedArea(uv, points);
}

LeafTraits MeasureLeaf(const std::vector<Eigen::Vector3d>& points, const std::vector<double>& geodesic,
                       const Eigen::Vector3d& collar, const Eigen::Vector3d& stem_up) {
  LeafTraits out;
  out.points = static_cast<int>(points.size());
  if (points.size() < 3) {
    out.midrib = {collar};
    return out;
  }
  size_t tip_index = 0;
  for (size_t i = 1; i < points.size(); ++i)
    if (geodesic[i] > geodesic[tip_index]) tip_index = i;
  const Eigen::Vector3d tip = points[tip_index];
  const double rough_length = std::max(geodesic[tip_index], (tip - collar).norm());
  // Bands about as long as a blade is wide: narrower ones let the centroids of a wide blade
  // wander across it, and the projection onto such a curve folds.
  const double band = std::clamp(rough_length / 25.0, 0.008, 0.02);

  // The tip: the curve continues along its last direction as far as the blade reaches. For a
  // pointed sorghum blade that is the farthest point; for a blunt one it stays on the midrib
  // instead of running to a corner.
  auto assemble = [&](const std::vector<Eigen::Vector3d>& centroids) {
    std::vector<Eigen::Vector3d> poly{collar};
    for (const auto& c : centroids) poly.push_back(c);
    if (poly.size() < 3) {
      if ((tip - poly.back()).norm() > 1e-6) poly.push_back(tip);
      return poly;
    }
    poly = Smooth(Smooth(poly));
    const Eigen::Vector3d last = poly.back();
    const Eigen::Vector3d d = (last - poly[poly.size() - 2]).normalized();
    double reach = 0;
    for (const auto& p : points) reach = std::max(reach, (p - last).dot(d));
    if (reach > 1e-6) poly.push_back(last + reach * d);
    return poly;
  };
  std::vector<Eigen::Vector3d> poly = assemble(BandCentroids(points, geodesic, band));
  std::vector<Projection> proj(points.size());
  std::vector<double> t(points.size());
  {
    const std::vector<double> cum = Cumulative(poly);
    for (size_t i = 0; i < points.size(); ++i) {
      proj[i] = Project(poly, cum, points[i]);
      t[i] = proj[i].t;
    }
    poly = assemble(BandCentroids(points, t, band));
  }
  const std::vector<double> cum = Cumulative(poly);
  out.length_m = cum.back();
  out.midrib = poly;

  // Across the midrib, band by band.
  for (size_t i = 0; i < points.size(); ++i) {
    proj[i] = Project(poly, cum, points[i]);
    t[i] = proj[i].t;
  }
  const double wband = std::clamp(out.length_m / 30.0, 0.005, 0.02);
  const int nb = std::max(1, static_cast<int>(std::ceil(out.length_m / wband)) + 1);
  std::vector<std::vector<size_t>> bins(static_cast<size_t>(nb));
  for (size_t i = 0; i < points.size(); ++i)
    bins[static_cast<size_t>(std::clamp(static_cast<int>(t[i] / wband), 0, nb - 1))].push_back(i);
  std::vector<Eigen::Vector2d> uv(points.size());
  std::vector<double> widths(static_cast<size_t>(nb), 0.0);
  Eigen::Vector3d previous_across = Eigen::Vector3d::Zero();
  for (int b = 0; b < nb; ++b) {
    const auto& ids = bins[static_cast<size_t>(b)];
    std::vector<Eigen::Vector3d> lateral;
    for (size_t i : ids) {
      const Eigen::Vector3d o = points[i] - proj[i].foot;
      lateral.push_back(o - o.dot(proj[i].tangent) * proj[i].tangent);
    }
    Eigen::Vector3d across = previous_across, normal = Eigen::Vector3d::Zero();
    if (ids.size() >= 3) {
      Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      for (const auto& l : lateral) mean += l;
      mean /= static_cast<double>(lateral.size());
      for (const auto& l : lateral) cov += (l - mean) * (l - mean).transpose();
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
      across = eig.eigenvectors().col(2);
      normal = eig.eigenvectors().col(1);
      if (previous_across.squaredNorm() > 0 && across.dot(previous_across) < 0) across = -across;
      previous_across = across;
    } else if (across.squaredNorm() == 0) {
      across = Eigen::Vector3d::UnitX();
    }
    double lo = 1e300, hi = -1e300;
    std::vector<double> us;
    for (size_t k = 0; k < ids.size(); ++k) {
      const double u = lateral[k].dot(across);
      uv[ids[k]] = Eigen::Vector2d(t[ids[k]], u);
      us.push_back(u);
      lo = std::min(lo, u);
      hi = std::max(hi, u);
    }
    const double m = static_cast<double>(ids.size());
    if (ids.size() < 5) continue;
    // Expected range of m uniform samples is (m-1)/(m+1) of the interval.
    double w = (hi - lo) * (m + 1) / (m - 1);
    // The V fold: v = a + k |u - c| across the band; the surface is sqrt(1 + k^2) wider.
    const double c = 0.5 * (hi + lo);
    Eigen::Matrix2d ata = Eigen::Matrix2d::Zero();
    Eigen::Vector2d atb = Eigen::Vector2d::Zero();
    for (size_t k = 0; k < ids.size(); ++k) {
      const Eigen::Vector2d row(1.0, std::abs(us[k] - c));
      const double v = lateral[k].dot(normal);
      ata += row * row.transpose();
      atb += row * v;
    }
    if (std::abs(ata.determinant()) > 1e-18) {
      const Eigen::Vector2d x = ata.ldlt().solve(atb);
      if (std::abs(x.y()) < 1.0) w *= std::sqrt(1 + x.y() * x.y());
    }
    widths[static_cast<size_t>(b)] = w;
  }
  for (int b = 0; b < nb; ++b) {
    double s = 0;
    int c = 0;
    for (int d = -1; d <= 1; ++d) {
      const int j = b + d;
      if (j < 0 || j >= nb || widths[static_cast<size_t>(j)] <= 0) continue;
      s += widths[static_cast<size_t>(j)];
      ++c;
    }
    if (c == 3) out.max_width_m = std::max(out.max_width_m, s / c);
  }
  if (out.max_width_m == 0)
    for (double w : widths) out.max_width_m = std::max(out.max_width_m, w);

  out.area_m2 = TriangulatedArea(uv, points);

  const Eigen::Vector3d chord = PointAtArcLength(poly, 0.1 * out.length_m) - collar;
  if (chord.norm() > 0) {
    out.angle_deg = std::acos(std::clamp(chord.normalized().dot(stem_up.normalized()), -1.0, 1.0)) * 180.0 / kPi;
    double az = std::atan2(chord.y(), chord.x()) * 180.0 / kPi;
    if (az < 0) az += 360;
    out.azimuth_deg = az;
  }
  return out;
}

}  // namespace phenopod
