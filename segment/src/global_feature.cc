#include "phenopod/segment/global_feature.h"

#include <algorithm>
#include <cmath>

#include "phenopod/core/error.h"

namespace phenopod {

Eigen::Vector2d SilvermanBandwidth2d(const std::vector<Eigen::Vector2d>& xy) {
  const double n = static_cast<double>(xy.size());
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& q : xy) mean += q;
  mean /= n;
  Eigen::Vector2d var = Eigen::Vector2d::Zero();
  for (const auto& q : xy) var += (q - mean).cwiseAbs2();
  var /= std::max(1.0, n - 1);
  Eigen::Vector2d h = var.cwiseSqrt() * std::pow(n, -1.0 / 6.0);
  // A degenerate axis (all samples on a line) still needs a positive kernel width.
  const double floor = std::max(1e-4, 1e-3 * h.maxCoeff());
  return h.cwiseMax(floor);
}

KdeMode FindKdeMode(const std::vector<Eigen::Vector2d>& xy, const Eigen::Vector2d* start,
                    const Eigen::Vector2d* bandwidth) {
  if (xy.empty()) throw InternalError("FindKdeMode: no samples");
  KdeMode out;
  out.samples = xy.size();
  out.bandwidth = bandwidth ? *bandwidth : SilvermanBandwidth2d(xy);
  const Eigen::Vector2d h = out.bandwidth;
  Eigen::Vector2d x;
  if (start != nullptr) {
    x = *start;
  } else {
    // Binned KDE: histogram with cells of h/4, separable Gaussian blur of sigma = h, argmax.
    Eigen::Vector2d lo = xy[0], hi = xy[0];
    for (const auto& q : xy) {
      lo = lo.cwiseMin(q);
      hi = hi.cwiseMax(q);
    }
    const Eigen::Vector2d cell = h / 4.0;
    const int nx = std::clamp(static_cast<int>((hi.x() - lo.x()) / cell.x()) + 1, 1, 2048);
    const int ny = std::clamp(static_cast<int>((hi.y() - lo.y()) / cell.y()) + 1, 1, 2048);
    // A degenerate extent (all samples on one line or point) keeps cells of h/4, not ~0.
    const Eigen::Vector2d step(std::max((hi.x() - lo.x()) / nx, cell.x()), std::max((hi.y() - lo.y()) / ny, cell.y()));
    std::vector<double> grid(static_cast<size_t>(nx) * ny, 0.0), tmp(grid.size(), 0.0);
    for (const auto& q : xy) {
      const int ix = std::min(nx - 1, static_cast<int>((q.x() - lo.x()) / step.x()));
      const int iy = std::min(ny - 1, static_cast<int>((q.y() - lo.y()) / step.y()));
      grid[static_cast<size_t>(iy) * nx + ix] += 1.0;
    }
    auto blur = [&](int axis) {
      const double sigma_cells = h[axis] / step[axis];
      const int r = std::min(static_cast<int>(std::ceil(3 * sigma_cells)), axis == 0 ? nx : ny);
      std::vector<double> kernel(2 * r + 1);
      for (int k = -r; k <= r; ++k) kernel[k + r] = std::exp(-0.5 * k * k / (sigma_cells * sigma_cells));
      for (int iy = 0; iy < ny; ++iy) {
        for (int ix = 0; ix < nx; ++ix) {
          double s = 0;
          for (int k = -r; k <= r; ++k) {
            const int jx = axis == 0 ? ix + k : ix, jy = axis == 1 ? iy + k : iy;
            if (jx < 0 || jy < 0 || jx >= nx || jy >= ny) continue;
            s += kernel[k + r] * grid[static_cast<size_t>(jy) * nx + jx];
          }
          tmp[static_cast<size_t>(iy) * nx + ix] = s;
        }
      }
      grid.swap(tmp);
    };
    blur(0);
    blur(1);
    const size_t best = static_cast<size_t>(std::max_element(grid.begin(), grid.end()) - grid.begin());
    x = lo + Eigen::Vector2d((best % nx + 0.5) * step.x(), (best / nx + 0.5) * step.y());
  }
  // Mean shift with the Gaussian kernel: x <- sum w_i q_i / sum w_i, w_i = K((x - q_i) / h).
  // Only samples within 4 h contribute measurably; the rest are skipped.
  const Eigen::Vector2d inv_h2 = h.cwiseAbs2().cwiseInverse();
  for (int it = 0; it < 200; ++it) {
    Eigen::Vector2d num = Eigen::Vector2d::Zero();
    double den = 0;
    for (const auto& q : xy) {
      const Eigen::Vector2d d = q - x;
      const double e = 0.5 * (d.cwiseAbs2().dot(inv_h2));
      if (e > 8.0) continue;
      const double w = std::exp(-e);
      num += w * q;
      den += w;
    }
    out.mean_shift_iterations = it + 1;
    if (den <= 0) break;
    const Eigen::Vector2d next = num / den;
    const double moved = ((next - x).array() / h.array()).matrix().norm();
    x = next;
    if (moved < 1e-5) break;
  }
  out.mode = x;
  return out;
}

GlobalFeatureResult ModeDistance(const std::vector<Eigen::Vector3f>& points, GlobalFeatureMode mode,
                                 double slice_height, int min_slice_points) {
  GlobalFeatureResult out;
  out.distance.assign(points.size(), 0.0f);
  if (mode == GlobalFeatureMode::kNone || points.empty()) return out;
  std::vector<Eigen::Vector2d> xy(points.size());
  for (size_t i = 0; i < points.size(); ++i) xy[i] = points[i].head<2>().cast<double>();
  out.whole = FindKdeMode(xy);
  if (mode == GlobalFeatureMode::kWhole) {
    for (size_t i = 0; i < points.size(); ++i)
      out.distance[i] = static_cast<float>((xy[i] - out.whole.mode).norm());
    return out;
  }
  double zmin = points[0].z(), zmax = points[0].z();
  for (const auto& p : points) {
    zmin = std::min<double>(zmin, p.z());
    zmax = std::max<double>(zmax, p.z());
  }
  out.slice_z0 = zmin;
  const int slices = std::max(1, static_cast<int>(std::ceil((zmax - zmin) / slice_height + 1e-9)));
  std::vector<std::vector<Eigen::Vector2d>> members(slices);
  std::vector<int> slice_of(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    slice_of[i] = std::min(slices - 1, static_cast<int>((points[i].z() - zmin) / slice_height));
    members[slice_of[i]].push_back(xy[i]);
  }
  out.slice_modes.assign(slices, out.whole.mode);
  // Each slice's own density peak (whole-plant bandwidth), unless it jumps more than three
  // bandwidths from the slice below: then mean shift from the slice below's mode, which follows
  // the stem instead of a dense leaf.
  const double max_jump = 3.0 * out.whole.bandwidth.maxCoeff();
  bool have_previous = false;
  Eigen::Vector2d previous = out.whole.mode;
  for (int s = 0; s < slices; ++s) {
    if (static_cast<int>(members[s].size()) >= min_slice_points) {
      Eigen::Vector2d m = FindKdeMode(members[s], nullptr, &out.whole.bandwidth).mode;
      if (have_previous && (m - previous).norm() > max_jump)
        m = FindKdeMode(members[s], &previous, &out.whole.bandwidth).mode;
      previous = m;
      have_previous = true;
    }
    out.slice_modes[s] = previous;
  }
  for (size_t i = 0; i < points.size(); ++i)
    out.distance[i] = static_cast<float>((xy[i] - out.slice_modes[slice_of[i]]).norm());
  return out;
}

}  // namespace phenopod
