// The leaf method itself (leaves.h). The mean shift filter is our one-channel version of
// cv::pyrMeanShiftFiltering (what the paper used; leaves_mean_shift.h says why), OpenCV's own
// stays selectable. OpenCV provides morphology, polygon filling and drawing. It
// has no gradient vector flow, no centre of divergence and no GVF snake (its old cvSnakeImage
// was a greedy snake on image energy and is gone from OpenCV 4), so those are written here.
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <map>
#include <numeric>
#include <opencv2/imgproc.hpp>
#ifdef __SSE2__
#include <emmintrin.h>
#endif

#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"
#include "phenopod/segment/leaves.h"
#include "phenopod/segment/leaves_mean_shift.h"

namespace phenopod {

void LeavesOptions::Declare(OptionSet& s) {
  s.Add("leaves.depth_min_m", &depth_min_m, "depth mapped to grey 0 for mean shift, m", GreaterThan(0.0));
  s.Add("leaves.depth_max_m", &depth_max_m, "depth mapped to grey 255 for mean shift, m", GreaterThan(0.0));
  s.AddOrdered("leaves.depth_min_m", &depth_min_m, "leaves.depth_max_m", &depth_max_m, true);
  s.Add("leaves.mean_shift.spatial_radius", &spatial_radius, "mean shift spatial radius s_p, px (paper: 12)", InRange(1, 64));
  s.Add("leaves.mean_shift.range_radius", &range_radius, "mean shift range radius s_r, 8-bit grey levels (paper: 6)", InRange(1, 128));
  s.AddChoice("leaves.mean_shift.impl", &mean_shift_impl, {{"grey", MeanShiftImpl::kGrey}, {"opencv", MeanShiftImpl::kOpenCv}},
              "mean shift filter: grey (ours, one channel, full resolution) or opencv (pyrMeanShiftFiltering)");
  s.Add("leaves.mean_shift.pyramid_levels", &pyramid_levels, "pyrMeanShiftFiltering maxLevel with impl opencv (0 = full resolution; grey is always full resolution)", InRange(0, 4));
  s.Add("leaves.mean_shift.scale", &mean_shift_scale, "grid of the mean shift filter relative to the image (1 = the paper's full resolution)", InRange(0.2, 1.0));
  s.Add("leaves.mean_shift.merge_levels", &segment_merge_levels, "filtered grey difference that still joins a segment", InRange(0, 32));
  s.AddChoice("leaves.vegetation.index", &index,
              {{"exg", VegetationIndex::kExG}, {"exgr", VegetationIndex::kExGR}, {"ngrdi", VegetationIndex::kNGRDI}},
              "colour index of the vegetation test (chromatic ExG, ExG-ExR, NGRDI)");
  s.Add("leaves.vegetation.segment_threshold", &segment_threshold, "a segment is vegetation when its mean index is >= this", InRange(-2.0, 3.0));
  s.Add("leaves.vegetation.pixel_threshold", &pixel_threshold, "a vegetation segment's pixel is kept when its index is >= this", InRange(-2.0, 3.0));
  s.Add("leaves.vegetation.hole_growth_px", &hole_growth_px, "vegetation grows this far into green pixels without depth", InRange(0, 20));
  s.Add("leaves.vegetation.hole_threshold", &hole_threshold, "colour index a pixel without depth needs to join the vegetation by hole growth", InRange(-2.0, 3.0));
  s.Add("leaves.depthless.enabled", &depthless_leaves, "green regions without any depth (leaves seen edge-on) are leaves of their own (beyond the paper)");
  s.Add("leaves.depthless.pixel_threshold", &depthless_threshold, "colour index a depthless pixel needs (stricter than vegetation.pixel_threshold: the ground beyond range has no depth either)", InRange(-2.0, 3.0));
  s.Add("leaves.depthless.green_blobs", &green_blobs, "green blobs with depth that failed the segment test join the vegetation");
  s.Add("leaves.depthless.width_px", &depthless_width_px, "opening diameter that separates a depthless leaf from the thin rims leaves lose, px", InRange(1, 31));
  s.Add("leaves.vegetation.min_segment_px", &min_segment_px, "smaller mean-shift segments are background", AtLeast(1));
  s.Add("leaves.gvf.edge_saturation_m", &edge_saturation_m, "depth step per pixel that is a full edge in the GVF edge map, m", GreaterThan(0.0));
  s.Add("leaves.gvf.mu", &gvf_mu, "Xu & Prince GVF regularisation mu (stable for <= 0.25)", InRange(0.01, 0.25));
  s.Add("leaves.gvf.iterations", &gvf_iterations, "GVF diffusion iterations", InRange(1, 2000));
  s.Add("leaves.gvf.scale", &gvf_scale, "GVF grid size relative to the image", InRange(0.25, 1.0));
  s.Add("leaves.cod.min_distance_px", &cod_min_distance_px, "centres of divergence closer than this are thinned, px", GreaterThan(0.0));
  s.Add("leaves.snake.points", &snake_points, "contour points of each active contour", InRange(8, 512));
  s.Add("leaves.snake.iterations", &snake_iterations, "active contour iterations", InRange(1, 1000));
  s.Add("leaves.snake.alpha", &snake_alpha, "active contour elasticity", InRange(0.0, 0.5));
  s.Add("leaves.snake.gvf_gain", &snake_gvf_gain, "GVF magnitude that moves a contour point one pixel per step is 1/gain", GreaterThan(0.0));
  s.Add("leaves.snake.balloon", &snake_balloon, "outward pressure, px per step (below the GVF at an edge)", InRange(0.0, 1.0));
  s.Add("leaves.snake.init_radius_px", &snake_init_radius_px, "radius of the initial circle, px", GreaterThan(0.0));
  s.Add("leaves.cod.reseed_uncovered", &reseed_uncovered, "seed vegetation regions no contour reached (beyond the paper)");
  s.Add("leaves.cod.reseed_width_px", &reseed_width_px, "opening of the uncovered vegetation before reseeding, px (1 = none)", InRange(1, 31));
  s.Add("leaves.cod.reseed_rounds", &reseed_rounds, "reseeding rounds at most", InRange(1, 10));
  s.Add("leaves.snake.fill_px", &fill_px, "rings of unclaimed vegetation that go to the adjacent leaf (0 = none)", InRange(0, 50));
  s.Add("leaves.snake.fill_depth_m", &fill_depth_m, "largest depth step across which unclaimed vegetation joins a leaf, m", GreaterThan(0.0));
  s.Add("leaves.snake.refill_small", &refill_small, "leaves under min_leaf_px after the splits and merge give their pixels back to the fill instead of being dropped");
  s.Add("leaves.merge_iou", &merge_iou, "contours overlapping at this IoU are one leaf", InRange(0.05, 1.0));
  s.Add("leaves.split.enabled", &split_depth_steps, "split a leaf whose depth pixels fall apart into parts of min_leaf_px across depth steps (beyond the paper)");
  s.Add("leaves.split.step_m", &split_step_m, "depth step between 4-neighbours that separates the parts, m", GreaterThan(0.0));
  s.Add("leaves.split.min_part_px", &split_min_part_px, "depth pixels each part needs for the depth-step split", AtLeast(1));
  s.Add("leaves.split.normals.enabled", &split_normals, "split a leaf whose normals form two orientations that one quadric cannot follow (touching leaves at one depth; beyond the paper)");
  s.Add("leaves.split.normals.min_px", &split_normal_min_px, "leaves with fewer pixels are not tested", AtLeast(1));
  s.Add("leaves.split.normals.step_px", &split_normal_step_px, "normals from central differences of the smoothed depth this many px apart", InRange(1, 10));
  s.Add("leaves.split.normals.smooth_px", &split_normal_smooth_px, "each normal is averaged with the leaf's normals in a square of this half-width before the 2-means, px (0 = none)", InRange(0, 10));
  s.Add("leaves.split.normals.min_angle_deg", &split_normal_min_angle_deg, "the two parts' mean normals differ by at least this, degrees", InRange(0.0, 90.0));
  s.Add("leaves.split.normals.min_part", &split_normal_min_part, "each part holds at least this fraction of the leaf's pixels with a normal", InRange(0.0, 0.5));
  s.Add("leaves.split.normals.min_ratio", &split_normal_min_ratio, "one quadric over both parts fits at least this many times worse (RMS) than the worse part alone", AtLeast(1.0));
  s.Add("leaves.merge.enabled", &merge_surfaces, "merge adjacent leaves that one quadric surface fits as well as each alone (beyond the paper)");
  s.Add("leaves.merge.max_rms_m", &merge_max_rms_m, "largest RMS residual of the joint quadric fit, m", GreaterThan(0.0));
  s.Add("leaves.merge.max_ratio", &merge_max_ratio, "joint fit RMS at most this times the worse fit of the two alone", GreaterThan(0.0));
  s.Add("leaves.merge.min_contact_px", &merge_min_contact_px, "4-neighbour pixel pairs two leaves must share to merge", AtLeast(1));
  s.Add("leaves.min_leaf_px", &min_leaf_px, "smaller leaves are dropped, px", AtLeast(1));
  s.AddChoice("leaves.area.surface", &area_surface, {{"quadric", AreaSurface::kQuadric}, {"mesh", AreaSurface::kMesh}},
              "surface whose area is the leaf's: quadric (fitted to the leaf's points, each pixel's ray meets it) or mesh (smoothed depth)");
  s.Add("leaves.area.smooth_sigma_px", &smooth_sigma_px, "depth smoothing inside a leaf before triangulation, px", InRange(0.0, 10.0));
  s.Add("leaves.area.max_stretch", &area_max_stretch, "a pixel's surface patch is at most this times its fronto-parallel footprint", AtLeast(1.0));
  s.Add("leaves.area.min_points", &area_min_points, "leaves with fewer depth points get no area (empty in leaves.csv)", AtLeast(3));
  s.Add("leaves.area.robust_passes", &area_robust_passes, "outlier-rejecting refits of the area's quadric, each in the PCA frame of the inliers (1 = one refit in the first frame)", InRange(1, 10));
  s.Add("leaves.camera_pitch_deg", &camera_pitch_deg, "camera pitch below horizontal (no roll), for angles to vertical", InRange(-90.0, 90.0));
}

namespace {

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point a) { return std::chrono::duration<double, std::milli>(Clock::now() - a).count(); }

float Index(VegetationIndex index, float r, float g, float b) {
  const float sum = r + g + b + 1e-3f;
  const float rn = r / sum, gn = g / sum, bn = b / sum;
  switch (index) {
    case VegetationIndex::kExG: return 2 * gn - rn - bn;
    case VegetationIndex::kExGR: return (2 * gn - rn - bn) - (1.4f * rn - gn);
    case VegetationIndex::kNGRDI: return (g - r) / (g + r + 1e-3f);
  }
  return 0;
}

// Depth mapped to 8 bits as the paper's OpenCV pipeline did (0 = no reading).
cv::Mat GreyDepth(const LeafFrame& f, const LeavesOptions& o) {
  cv::Mat grey(f.height, f.width, CV_8UC1);
  const double scale = 254.0 / (o.depth_max_m - o.depth_min_m);
  for (int r = 0; r < f.height; ++r) {
    uint8_t* row = grey.ptr<uint8_t>(r);
    for (int c = 0; c < f.width; ++c) {
      const float z = f.z[static_cast<size_t>(r) * f.width + c];
      uint8_t v = 0;
      if (z == z && z >= o.depth_min_m && z <= o.depth_max_m) v = static_cast<uint8_t>(1 + std::lround((z - o.depth_min_m) * scale));
      row[c] = v;
    }
  }
  return grey;
}

// cv::pyrMeanShiftFiltering takes CV_8UC3 only: the grey replicated, and the result back to one
// channel.
cv::Mat OpenCvMeanShift(const cv::Mat& grey, double sp, double sr, int levels) {
  cv::Mat bgr, filtered, out;
  cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
  cv::pyrMeanShiftFiltering(bgr, filtered, sp, sr, levels);
  cv::extractChannel(filtered, out, 0);
  return out;
}

// OpenCV compares colours by Euclidean distance over 3 channels; for a grey replicated 3 times
// that is sqrt(3) times the grey difference, so the paper's s_r on grey is s_r * sqrt(3) here.
double OpenCvRange(const LeavesOptions& o) { return o.range_radius * std::sqrt(3.0); }

// Segments: 4-connected components of equal filtered grey (within merge_levels). BFS with an
// explicit queue; labels from 1, 0 for pixels without depth.
int LabelSegments(const cv::Mat& filtered, int tolerance, cv::Mat* labels) {
  *labels = cv::Mat(filtered.size(), CV_32S, cv::Scalar(0));
  std::vector<int> queue;
  queue.reserve(static_cast<size_t>(filtered.total()));
  int next = 0;
  const int w = filtered.cols, h = filtered.rows;
  int* lab = labels->ptr<int>(0);
  const uint8_t* g = filtered.ptr<uint8_t>(0);
  for (int start = 0; start < w * h; ++start) {
    if (lab[start] || g[start] == 0) continue;
    lab[start] = ++next;
    queue.clear();
    queue.push_back(start);
    for (size_t q = 0; q < queue.size(); ++q) {
      const int p = queue[q], px = p % w, py = p / w;
      const int nb[4] = {px > 0 ? p - 1 : -1, px + 1 < w ? p + 1 : -1, py > 0 ? p - w : -1, py + 1 < h ? p + w : -1};
      for (int n : nb) {
        if (n < 0 || lab[n] || g[n] == 0) continue;
        if (std::abs(int(g[n]) - int(g[p])) > tolerance) continue;
        lab[n] = next;
        queue.push_back(n);
      }
    }
  }
  return next;
}

float Bilinear(const cv::Mat& m, float x, float y) {
  x = std::clamp(x, 0.0f, float(m.cols - 1.001f));
  y = std::clamp(y, 0.0f, float(m.rows - 1.001f));
  const int x0 = int(x), y0 = int(y);
  const float ax = x - x0, ay = y - y0;
  const float* r0 = m.ptr<float>(y0);
  const float* r1 = m.ptr<float>(y0 + 1);
  return (1 - ay) * ((1 - ax) * r0[x0] + ax * r0[x0 + 1]) + ay * ((1 - ax) * r1[x0] + ax * r1[x0 + 1]);
}

// Xu & Prince (1998) GVF: u_t = mu lap(u) - (u - f_x)(f_x^2 + f_y^2), explicit, dt = 1.
// Written here: OpenCV has no GVF. One pass over contiguous rows per iteration, borders clamped.
void Gvf(const cv::Mat& edge, double mu, int iterations, cv::Mat* u_out, cv::Mat* v_out) {
  cv::Mat fx, fy;
  cv::Sobel(edge, fx, CV_32F, 1, 0, 3, 1.0 / 8);
  cv::Sobel(edge, fy, CV_32F, 0, 1, 3, 1.0 / 8);
  cv::Mat mag = fx.mul(fx) + fy.mul(fy);
  cv::Mat u = fx.clone(), v = fy.clone(), un(u.size(), CV_32F), vn(v.size(), CV_32F);
  const int w = u.cols, h = u.rows;
  const float m = static_cast<float>(mu);
  // Interior columns without clamping, so the compiler vectorises the row; borders apart.
  auto update = [m](float uc, float lap, float f, float mg) { return uc + m * lap - (uc - f) * mg; };
  for (int it = 0; it < iterations; ++it) {
    for (int y = 0; y < h; ++y) {
      const float* __restrict uc = u.ptr<float>(y);
      const float* __restrict uu = u.ptr<float>(std::max(y - 1, 0));
      const float* __restrict ud = u.ptr<float>(std::min(y + 1, h - 1));
      const float* __restrict vc = v.ptr<float>(y);
      const float* __restrict vu = v.ptr<float>(std::max(y - 1, 0));
      const float* __restrict vd = v.ptr<float>(std::min(y + 1, h - 1));
      const float* __restrict fxr = fx.ptr<float>(y);
      const float* __restrict fyr = fy.ptr<float>(y);
      const float* __restrict mr = mag.ptr<float>(y);
      float* __restrict uo = un.ptr<float>(y);
      float* __restrict vo = vn.ptr<float>(y);
      int x = 1;
#ifdef __SSE2__
      // Four columns at a time, the same operations in the same order as the scalar line below
      // (no FMA), so the result does not depend on the path; GCC at -O2 leaves this loop scalar.
      const __m128 vm = _mm_set1_ps(m), four = _mm_set1_ps(4.0f);
      auto update4 = [&](const float* c, const float* up, const float* down, const float* f, float* out) {
        const __m128 cc = _mm_loadu_ps(c + x);
        const __m128 lap = _mm_sub_ps(_mm_add_ps(_mm_add_ps(_mm_add_ps(_mm_loadu_ps(c + x - 1), _mm_loadu_ps(c + x + 1)), _mm_loadu_ps(up + x)),
                                                 _mm_loadu_ps(down + x)),
                                      _mm_mul_ps(four, cc));
        _mm_storeu_ps(out + x, _mm_sub_ps(_mm_add_ps(cc, _mm_mul_ps(vm, lap)), _mm_mul_ps(_mm_sub_ps(cc, _mm_loadu_ps(f + x)), _mm_loadu_ps(mr + x))));
      };
      for (; x + 4 < w; x += 4) {
        update4(uc, uu, ud, fxr, uo);
        update4(vc, vu, vd, fyr, vo);
      }
#endif
      for (; x + 1 < w; ++x) {
        uo[x] = update(uc[x], uc[x - 1] + uc[x + 1] + uu[x] + ud[x] - 4 * uc[x], fxr[x], mr[x]);
        vo[x] = update(vc[x], vc[x - 1] + vc[x + 1] + vu[x] + vd[x] - 4 * vc[x], fyr[x], mr[x]);
      }
      for (int x : {0, w - 1}) {
        const int xl = x > 0 ? x - 1 : 0, xr = x + 1 < w ? x + 1 : w - 1;
        uo[x] = update(uc[x], uc[xl] + uc[xr] + uu[x] + ud[x] - 4 * uc[x], fxr[x], mr[x]);
        vo[x] = update(vc[x], vc[xl] + vc[xr] + vu[x] + vd[x] - 4 * vc[x], fyr[x], mr[x]);
      }
    }
    std::swap(u, un);
    std::swap(v, vn);
  }
  *u_out = u;
  *v_out = v;
}

int Sign(float x) { return (x > 0) - (x < 0); }

// A leaf's surface: its PCA frame (rows of `frame`: longest axis, second axis, normal; origin
// at the mean) and a height over the PCA plane h = c0 + c1 a + c2 b (+ c3 a^2 + c4 ab + c5 b^2).
// The plane of PCA alone flattens a cupped or twisted blade; a quadric follows midrib bend,
// cupping and a moderate twist, and noise averages out over the whole leaf instead of a few
// pixels. Eigen has the solvers; the model is ours (PCL's MLS fits local patches, not one leaf).
struct Surface {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Matrix3d frame = Eigen::Matrix3d::Identity();
  Eigen::Matrix<double, 6, 1> c = Eigen::Matrix<double, 6, 1>::Zero();
  double rms = 0;
  bool ok = false;
};

Surface FitSurface(const std::vector<Eigen::Vector3d>& pts, bool robust, int robust_passes = 1) {
  Surface s;
  if (pts.size() < 3) return s;
  const int terms = pts.size() >= 12 ? 6 : 3;  // too few points for curvature: the plane
  // Scratch kept across calls and frames (here and in the split and merge steps below): on the
  // bench machine the page faults of fresh buffers cost more than the arithmetic.
  thread_local std::vector<Eigen::Vector3d> local;
  thread_local std::vector<char> use;
  thread_local std::vector<double> res;
  use.assign(pts.size(), 1);
  const int passes = robust ? 1 + std::max(robust_passes, 1) : 1;
  for (int pass = 0; pass < passes; ++pass) {
    // The PCA frame of the points in use: the first pass all of them; with area.robust_passes
    // above 1 it is redone without the outliers (a strip of a leaf behind tilts the frame).
    if (pass == 0 || robust_passes > 1) {
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      int m = 0;
      for (size_t k = 0; k < pts.size(); ++k)
        if (use[k]) mean += pts[k], ++m;
      if (m < 3) break;
      mean /= double(m);
      Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
      for (size_t k = 0; k < pts.size(); ++k)
        if (use[k]) cov += (pts[k] - mean) * (pts[k] - mean).transpose();
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
      s.mean = mean;
      s.frame.row(0) = eig.eigenvectors().col(2).transpose();
      s.frame.row(1) = eig.eigenvectors().col(1).transpose();
      s.frame.row(2) = eig.eigenvectors().col(0).transpose();
      local.resize(pts.size());
      for (size_t k = 0; k < pts.size(); ++k) local[k] = s.frame * (pts[k] - s.mean);
    }
    // The upper triangle only (21 of the 36 sums), mirrored after: each sum is the same
    // products added in the same order, so the fit is bit-identical to the full outer product.
    double up[21] = {0}, rhs[6] = {0};
    for (size_t k = 0; k < local.size(); ++k) {
      if (!use[k]) continue;
      const double a = local[k].x(), b = local[k].y(), z = local[k].z();
      const double row[6] = {1, a, b, a * a, a * b, b * b};
      int e = 0;
      for (int i = 0; i < 6; ++i) {
        for (int j = i; j < 6; ++j) up[e++] += row[i] * row[j];
        rhs[i] += row[i] * z;
      }
    }
    Eigen::Matrix<double, 6, 6> ata;
    Eigen::Matrix<double, 6, 1> atb;
    for (int i = 0, e = 0; i < 6; ++i) {
      for (int j = i; j < 6; ++j, ++e) ata(i, j) = ata(j, i) = up[e];
      atb(i) = rhs[i];
    }
    const Eigen::Matrix<double, 6, 1> c = [&] {
      Eigen::Matrix<double, 6, 1> out = Eigen::Matrix<double, 6, 1>::Zero();
      out.head(terms) = ata.topLeftCorner(terms, terms).ldlt().solve(atb.head(terms));
      return out;
    }();
    if (!c.allFinite()) return s;
    s.c = c;
    double ss = 0;
    int m = 0;
    res.resize(local.size());
    for (size_t k = 0; k < local.size(); ++k) {
      const double a = local[k].x(), b = local[k].y();
      res[k] = local[k].z() - (c(0) + c(1) * a + c(2) * b + c(3) * a * a + c(4) * a * b + c(5) * b * b);
      if (use[k]) ss += res[k] * res[k], ++m;
    }
    s.rms = std::sqrt(ss / std::max(m, 1));
    s.ok = true;
    // A refit without the points over 2.5 RMS off (mixed-depth rim pixels, a strip of the leaf
    // behind): they pull a least-squares surface towards them.
    if (pass + 1 < passes)
      for (size_t k = 0; k < local.size(); ++k) use[k] = std::abs(res[k]) <= 2.5 * s.rms;
  }
  return s;
}

// Depth along the ray (x/z, y/z, 1) where it meets the surface, by Newton from the PCA plane;
// `cos_incidence` gets |cos| of the angle between the ray and the surface normal there.
double RayDepth(const Surface& s, const Eigen::Vector3d& ray, double* cos_incidence) {
  const Eigen::Vector3d o = s.frame * (-s.mean), l = s.frame * ray;
  const auto& c = s.c;
  double t = s.mean.z();
  const double den = l.z() - c(1) * l.x() - c(2) * l.y();
  if (std::abs(den) > 1e-6) t = (c(0) + c(1) * o.x() + c(2) * o.y() - o.z()) / den;
  double ga = c(1), gb = c(2);
  for (int it = 0; it < 6; ++it) {
    const double a = o.x() + t * l.x(), b = o.y() + t * l.y(), hh = o.z() + t * l.z();
    ga = c(1) + 2 * c(3) * a + c(4) * b;
    gb = c(2) + c(4) * a + 2 * c(5) * b;
    const double g = hh - (c(0) + c(1) * a + c(2) * b + c(3) * a * a + c(4) * a * b + c(5) * b * b);
    const double dg = l.z() - ga * l.x() - gb * l.y();
    if (std::abs(dg) < 1e-9) break;
    t -= g / dg;
  }
  const Eigen::Vector3d normal = Eigen::Vector3d(-ga, -gb, 1).normalized();
  *cos_incidence = std::abs(normal.dot(l.normalized()));
  return t;
}

// The 4-neighbours of pixel i in a w x h frame; -1 where off the frame.
inline std::array<int, 4> Adjacent4(int i, int w, int h) {
  const int x = i % w, y = i / w;
  return {x > 0 ? i - 1 : -1, x + 1 < w ? i + 1 : -1, y > 0 ? i - w : -1, y + 1 < h ? i + w : -1};
}

// Breadth-first from the pixels in `queue`, each already given a part (part[i] >= 0), over the
// unassigned (-1) 4-neighbours within the same leaf (`own`): each pixel joins the part that
// reaches it first. The depth-step and the normal split hand the pixels between their parts on
// this way.
void GrowPartsOverLeaf(const int* own, int w, int h, std::vector<int>& queue, int* part) {
  for (size_t q = 0; q < queue.size(); ++q) {
    const int i = queue[q];
    for (const int j : Adjacent4(i, w, h))
      if (j >= 0 && own[j] == own[i] && part[j] < 0) part[j] = part[i], queue.push_back(j);
  }
}

}  // namespace

LeafResult SegmentLeaves(const LeafFrame& f, const LeavesOptions& o) {
  const int w = f.width, h = f.height;
  const size_t n = static_cast<size_t>(w) * h;
  if (w < 16 || h < 16 || f.z.size() != n || f.red.size() != n)
    throw InputError(f.id, "frame is " + std::to_string(w) + "x" + std::to_string(h) + " with inconsistent channels");
  size_t valid = 0;
  for (float z : f.z) valid += (z == z && z > 0);
  if (valid == 0) throw InputError(f.id, "no valid depth pixel in the frame");
  LeafResult res;

  // 1. Mean shift on the 8-bit depth, segments, vegetation test per segment.
  auto t = Clock::now();
  const cv::Mat grey = GreyDepth(f, o);
  // Ours by default: the one-channel filter, identical to OpenCV's at maxLevel 0 and about 20
  // times faster (leaves_mean_shift.h); OpenCV's own stays selectable for the bench baseline.
  auto filter = [&](const cv::Mat& g, double sp) {
    if (o.mean_shift_impl == MeanShiftImpl::kGrey) return MeanShiftGrey(g, std::max(1, int(std::lround(sp))), o.range_radius, true);
    return OpenCvMeanShift(g, std::max(1.0, sp), OpenCvRange(o), o.pyramid_levels);
  };
  cv::Mat filtered;
  if (o.mean_shift_scale < 1.0) {
    // Speed: the filter on a reduced grid with s_p scaled alike, its modes carried back to
    // full resolution (nearest). The paper ran it at full resolution; scripts/bench-leaves
    // measures both.
    cv::Mat small_grey;
    cv::resize(grey, small_grey, {}, o.mean_shift_scale, o.mean_shift_scale, cv::INTER_NEAREST);
    cv::resize(filter(small_grey, o.spatial_radius * o.mean_shift_scale), filtered, grey.size(), 0, 0, cv::INTER_NEAREST);
  } else {
    filtered = filter(grey, o.spatial_radius);
  }
  filtered.setTo(0, grey == 0);  // pixels without depth stay background
  cv::Mat seg;
  const int segments = LabelSegments(filtered, o.segment_merge_levels, &seg);
  res.times.mean_shift_ms = Ms(t);

  t = Clock::now();
  std::vector<float> pixel_index(n);
  std::vector<double> sum(segments + 1, 0.0);
  std::vector<int> count(segments + 1, 0);
  const int* sl = seg.ptr<int>(0);
  for (size_t i = 0; i < n; ++i) {
    pixel_index[i] = Index(o.index, f.red[i], f.green[i], f.blue[i]);
    sum[sl[i]] += pixel_index[i];
    ++count[sl[i]];
  }
  res.vegetation = cv::Mat(h, w, CV_8U, cv::Scalar(0));
  uint8_t* veg = res.vegetation.ptr<uint8_t>(0);
  for (size_t i = 0; i < n; ++i) {
    const int s = sl[i];
    if (s == 0 || count[s] < o.min_segment_px) continue;
    if (sum[s] / count[s] >= o.segment_threshold && pixel_index[i] >= o.pixel_threshold) veg[i] = 255;
  }
  cv::morphologyEx(res.vegetation, res.vegetation, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, {3, 3}));
  // Beyond the paper: a leaf seen edge-on (steeper than the Kinect's ~60 degree limit to the
  // ray) returns no depth at all, so mean shift on depth never sees it, yet it is plainly green.
  // Green pixels without depth, opened by a disc of depthless.width_px (which removes the thin
  // rims every leaf loses at its silhouette), form components; each one of at least min_leaf_px
  // that passes the segment colour test is a leaf of its own. They are kept out of the hole
  // growth below, so the neighbouring leaves do not take them, and out of the snakes' vegetation.
  cv::Mat depthless_comp;
  int depthless_count = 0;
  if (o.depthless_leaves) {
    cv::Mat green_no_depth(h, w, CV_8U, cv::Scalar(0));
    uint8_t* gd = green_no_depth.ptr<uint8_t>(0);
    for (size_t i = 0; i < n; ++i) gd[i] = !veg[i] && (o.green_blobs || !(f.z[i] > 0)) && pixel_index[i] >= o.depthless_threshold ? 255 : 0;
    cv::morphologyEx(green_no_depth, green_no_depth, cv::MORPH_OPEN,
                     cv::getStructuringElement(cv::MORPH_ELLIPSE, {o.depthless_width_px, o.depthless_width_px}));
    cv::Mat stats, centroids;
    const int ncomp = cv::connectedComponentsWithStats(green_no_depth, depthless_comp, stats, centroids, 8, CV_32S);
    // The segments' vegetation test applies too: the ground beyond the Kinect's range has no
    // depth either and a leaf-like tint, but its mean index stays below the segment threshold.
    std::vector<double> index_sum(ncomp, 0.0);
    std::vector<int> with_depth(ncomp, 0);
    int* dc = depthless_comp.ptr<int>(0);
    for (size_t i = 0; i < n; ++i) index_sum[dc[i]] += pixel_index[i], with_depth[dc[i]] += f.z[i] > 0;
    std::vector<int> renumber(ncomp, 0);
    for (int k = 1; k < ncomp; ++k) {
      const int area = stats.at<int>(k, cv::CC_STAT_AREA);
      if (area < o.min_leaf_px || index_sum[k] / area < o.segment_threshold) continue;
      // A green blob with depth (a leaf whose mean-shift segment also held ground at its depth,
      // so the segment failed the colour test) joins the vegetation.
      renumber[k] = with_depth[k] > area / 4 ? -1 : ++depthless_count;
    }
    for (size_t i = 0; i < n; ++i)
      if (renumber[dc[i]] < 0) veg[i] = 255;
    for (size_t i = 0; i < n; ++i) dc[i] = std::max(renumber[dc[i]], 0);
  } else {
    depthless_comp = cv::Mat(h, w, CV_32S, cv::Scalar(0));
  }
  const int* depthless = depthless_comp.ptr<int>(0);
  // Beyond the paper: the Kinect loses silhouette edges and steep parts of leaves, so pixels
  // without depth that have vegetation colour and touch the vegetation join it (geodesic growth,
  // a few steps); otherwise every leaf shrinks by its missing rim.
  {
    cv::Mat grown;
    const cv::Mat k3 = cv::getStructuringElement(cv::MORPH_RECT, {3, 3});
    for (int step = 0; step < o.hole_growth_px; ++step) {
      cv::dilate(res.vegetation, grown, k3);
      const uint8_t* gr = grown.ptr<uint8_t>(0);
      for (size_t i = 0; i < n; ++i)
        if (gr[i] && !veg[i] && !(f.z[i] > 0) && !depthless[i] && pixel_index[i] >= o.hole_threshold) veg[i] = 255;
    }
  }
  res.times.vegetation_ms = Ms(t);

  // 2. Filtered depth (background removed, holes inside the plant filled by normalised
  // convolution) -> edge map -> GVF on a reduced grid.
  t = Clock::now();
  cv::Mat depth(h, w, CV_32F, cv::Scalar(0)), weight(h, w, CV_32F, cv::Scalar(0));
  float far = 0;
  for (size_t i = 0; i < n; ++i)
    if (veg[i] && f.z[i] == f.z[i]) {
      depth.ptr<float>(0)[i] = f.z[i];
      weight.ptr<float>(0)[i] = 1;
      far = std::max(far, f.z[i]);
    }
  cv::Mat dsum, wsum;
  cv::GaussianBlur(depth, dsum, {0, 0}, 2.0);
  cv::GaussianBlur(weight, wsum, {0, 0}, 2.0);
  cv::Mat filled(h, w, CV_32F);
  far += 0.15f;  // the background as a far plane: the plant's silhouette is a full edge
  for (size_t i = 0; i < n; ++i) {
    const float ws = wsum.ptr<float>(0)[i];
    filled.ptr<float>(0)[i] = veg[i] && ws > 1e-3f ? dsum.ptr<float>(0)[i] / ws : far;
  }
  cv::Mat small;
  cv::resize(filled, small, {}, o.gvf_scale, o.gvf_scale, cv::INTER_AREA);
  cv::Mat gx, gy;
  cv::Sobel(small, gx, CV_32F, 1, 0, 3, 1.0 / 8);
  cv::Sobel(small, gy, CV_32F, 0, 1, 3, 1.0 / 8);
  cv::Mat edge(small.size(), CV_32F);
  const float sat = static_cast<float>(o.edge_saturation_m / o.gvf_scale);
  for (size_t i = 0; i < edge.total(); ++i) {
    const float g = std::hypot(gx.ptr<float>(0)[i], gy.ptr<float>(0)[i]);
    edge.ptr<float>(0)[i] = std::min(g / sat, 1.0f);
  }
  cv::Mat u, v;
  Gvf(edge, o.gvf_mu, o.gvf_iterations, &u, &v);
  res.times.gvf_ms = Ms(t);

  // Intrinsics from the organized cloud itself: x/z is linear in the column, y/z in the row.
  double sxx = 0, sx = 0, sxy = 0, sy = 0, cnt = 0, tyy = 0, ty = 0, tyz = 0, tz = 0;
  for (int r = 0; r < h; r += 4)
    for (int c = 0; c < w; c += 4) {
      const size_t i = static_cast<size_t>(r) * w + c;
      if (!(f.z[i] > 0)) continue;
      const double a = c + 0.5, b = f.x[i] / f.z[i], e = r + 0.5, g = f.y[i] / f.z[i];
      sxx += a * a, sx += a, sxy += a * b, sy += b, tyy += e * e, ty += e, tyz += e * g, tz += g, cnt += 1;
    }
  const double kx = (cnt * sxy - sx * sy) / (cnt * sxx - sx * sx), ky = (cnt * tyz - ty * tz) / (cnt * tyy - ty * ty);
  const double fx = 1.0 / kx, cx = -(sy - kx * sx) / cnt * fx, fy = 1.0 / ky, cy = -(tz - ky * ty) / cnt * fy;
  spdlog::debug("{}: intrinsics from the cloud fx {:.2f} fy {:.2f} cx {:.2f} cy {:.2f}", f.id, fx, fy, cx, cy);
  auto ray = [&](double col, double row) -> Eigen::Vector3d { return Eigen::Vector3d((col - cx) / fx, (row - cy) / fy, 1.0); };

  // 3. Centres of divergence, Eqs. 4-6 on the GVF grid, inside the vegetation.
  t = Clock::now();
  cv::Mat veg_small;
  cv::resize(res.vegetation, veg_small, small.size(), 0, 0, cv::INTER_NEAREST);
  struct Candidate {
    float x, y, divergence;
  };
  std::vector<Candidate> candidates;
  for (int y = 0; y + 1 < u.rows; ++y)
    for (int x = 0; x + 1 < u.cols; ++x) {
      if (!veg_small.at<uint8_t>(y, x)) continue;
      const float x0 = u.at<float>(y, x), x1 = u.at<float>(y, x + 1);
      const float y0 = v.at<float>(y, x), y1 = v.at<float>(y + 1, x);
      // Eq. 5 as printed compares sign(y(i, j)) with sign(y(i+1, j)); the y neighbour (i, j+1)
      // is what the first condition uses and what a divergence in y means, so we use it.
      const bool sx = x0 <= x1 && std::abs(Sign(x0) + Sign(x1)) <= 1;
      const bool sy = y0 <= y1 && std::abs(Sign(y0) + Sign(y1)) <= 1;
      if (sx && sy) candidates.push_back({(x + 1.0f) / float(o.gvf_scale), (y + 1.0f) / float(o.gvf_scale), (x1 - x0) + (y1 - y0)});
    }
  // The paper: "if the distance of any two points in P_s is larger than the threshold, one of
  // the two points is removed" - read as *smaller* (thinning; the literal reading would keep at
  // most one point). Strongest divergence first.
  std::sort(candidates.begin(), candidates.end(), [](const Candidate& a, const Candidate& b) { return a.divergence > b.divergence; });
  const float d2 = static_cast<float>(o.cod_min_distance_px * o.cod_min_distance_px);
  for (const auto& c : candidates) {
    bool near = false;
    for (const auto& s : res.seeds)
      if ((s.x - c.x) * (s.x - c.x) + (s.y - c.y) * (s.y - c.y) < d2) {
        near = true;
        break;
      }
    if (!near) res.seeds.emplace_back(c.x, c.y);
  }
  res.times.cod_ms = Ms(t);

  // 4. One GVF snake per seed: a small circle pushed by the normalised GVF (which points from
  // the centre of divergence towards the nearest depth edge) with elasticity, kept inside the
  // vegetation; converged where the flows from both sides of an edge meet.
  t = Clock::now();
  std::vector<cv::Mat> masks;
  std::vector<int> mask_area;
  std::vector<cv::Rect> boxes;
  const float scale = static_cast<float>(o.gvf_scale);
  auto run_snake = [&](const cv::Point2f& seed) {
    const int np = o.snake_points;
    std::vector<cv::Point2f> p(np), q(np);
    for (int k = 0; k < np; ++k) {
      const double a = 2 * M_PI * k / np;
      p[k] = seed + cv::Point2f(float(o.snake_init_radius_px * std::cos(a)), float(o.snake_init_radius_px * std::sin(a)));
    }
    for (int it = 0; it < o.snake_iterations; ++it) {
      for (int k = 0; k < np; ++k) {
        const cv::Point2f& a = p[(k + np - 1) % np];
        const cv::Point2f& b = p[(k + 1) % np];
        const float gu = Bilinear(u, p[k].x * scale - 0.5f, p[k].y * scale - 0.5f);
        const float gv = Bilinear(v, p[k].x * scale - 0.5f, p[k].y * scale - 0.5f);
        // GVF (clipped to one pixel a step) plus a small balloon along the outward normal: the
        // diffused GVF is weak inside a leaf, where depth noise would otherwise stall the contour,
        // and at an edge the GVF from beyond it points back and outweighs the balloon.
        const float mag = std::hypot(gu, gv) * float(o.snake_gvf_gain);
        cv::Point2f step = mag > 1e-6f ? cv::Point2f(gu, gv) * (std::min(mag, 1.0f) / std::hypot(gu, gv)) : cv::Point2f(0, 0);
        cv::Point2f tangent = b - a;
        const float tl = std::hypot(tangent.x, tangent.y) + 1e-6f;
        step += float(o.snake_balloon) * cv::Point2f(tangent.y / tl, -tangent.x / tl);
        step += float(o.snake_alpha) * (a + b - 2 * p[k]);
        cv::Point2f next = p[k] + step;
        next.x = std::clamp(next.x, 0.0f, float(w - 1));
        next.y = std::clamp(next.y, 0.0f, float(h - 1));
        if (!veg[static_cast<size_t>(next.y) * w + static_cast<size_t>(next.x)]) next = p[k];
        q[k] = next;
      }
      std::swap(p, q);
    }
    std::vector<cv::Point> poly(np);
    for (int k = 0; k < np; ++k) poly[k] = cv::Point(int(std::lround(p[k].x * 16)), int(std::lround(p[k].y * 16)));
    cv::Rect box = cv::boundingRect(poly);
    box = cv::Rect(box.x / 16 - 1, box.y / 16 - 1, box.width / 16 + 3, box.height / 16 + 3) & cv::Rect(0, 0, w, h);
    // The mask lives in the contour's box only: a full-frame mask per seed cost more than the
    // contour itself.
    for (auto& q16 : poly) q16 -= box.tl() * 16;
    cv::Mat mask(box.size(), CV_8U, cv::Scalar(0));
    cv::fillPoly(mask, std::vector<std::vector<cv::Point>>{poly}, cv::Scalar(255), cv::LINE_8, 4);
    cv::bitwise_and(mask, res.vegetation(box), mask);
    const int area = cv::countNonZero(mask);
    if (area < o.min_leaf_px) return;
    masks.push_back(mask);
    mask_area.push_back(area);
    boxes.push_back(box);
  };
  for (const auto& seed : res.seeds) run_snake(seed);
  // Beyond the paper: a vegetation region that no contour reached (its leaf had no centre of
  // divergence, e.g. a small or noisy one) gets a seed at its distance-transform maximum.
  // The uncovered vegetation is opened first (reseed.width_px): the thin strips that contours
  // leave along every leaf boundary would otherwise join the missed leaves into one web with a
  // single seed. Rounds repeat while they add contours (reseed.rounds).
  for (int round = 0; o.reseed_uncovered && round < o.reseed_rounds; ++round) {
    cv::Mat uncovered = res.vegetation.clone();
    for (size_t k = 0; k < masks.size(); ++k) uncovered(boxes[k]).setTo(0, masks[k]);
    if (o.reseed_width_px > 1)
      cv::morphologyEx(uncovered, uncovered, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, {o.reseed_width_px, o.reseed_width_px}));
    cv::Mat comp, stats, centroids, dist;
    const int ncomp = cv::connectedComponentsWithStats(uncovered, comp, stats, centroids, 8, CV_32S);
    cv::distanceTransform(uncovered, dist, cv::DIST_L2, 3);
    std::vector<float> best(ncomp, 0.0f);
    std::vector<cv::Point2f> where(ncomp);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const int k = comp.at<int>(y, x);
        if (k > 0 && dist.at<float>(y, x) > best[k]) best[k] = dist.at<float>(y, x), where[k] = cv::Point2f(x + 0.5f, y + 0.5f);
      }
    const size_t before = masks.size();
    for (int k = 1; k < ncomp; ++k)
      if (stats.at<int>(k, cv::CC_STAT_AREA) >= o.min_leaf_px && best[k] >= 2.0f) {
        res.seeds.push_back(where[k]);
        run_snake(where[k]);
      }
    if (masks.size() == before) break;
  }
  // Merge contours that found the same leaf; then every pixel goes to the smallest contour that
  // holds it (a contour that leaked over an edge is the larger one).
  std::vector<int> parent(masks.size());
  std::iota(parent.begin(), parent.end(), 0);
  for (size_t a = 0; a < masks.size(); ++a)
    for (size_t b = a + 1; b < masks.size(); ++b) {
      const cv::Rect common = boxes[a] & boxes[b];
      if (common.area() == 0) continue;
      cv::Mat both;
      cv::bitwise_and(masks[a](common - boxes[a].tl()), masks[b](common - boxes[b].tl()), both);
      const int inter = cv::countNonZero(both);
      const double iou = double(inter) / (mask_area[a] + mask_area[b] - inter);
      if (iou >= o.merge_iou) {
        int ra = int(a), rb = int(b);
        while (parent[ra] != ra) ra = parent[ra];
        while (parent[rb] != rb) rb = parent[rb];
        parent[std::max(ra, rb)] = std::min(ra, rb);
      }
    }
  std::vector<int> order(masks.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) { return mask_area[a] > mask_area[b]; });
  cv::Mat owner(h, w, CV_32S, cv::Scalar(-1));
  for (int k : order) {  // largest first, so smaller ones overwrite
    int root = k;
    while (parent[root] != root) root = parent[root];
    owner(boxes[k]).setTo(root, masks[k]);
  }
  // Beyond the paper: contours stop a little short of their leaf's boundary and lose its rim, so
  // vegetation no contour holds goes to the adjacent leaf, a pixel ring at a time
  // (snake.fill_px rings), where the depth is continuous (within snake.fill_depth_m) or unknown.
  auto fill_unowned = [&] {
    int* own = owner.ptr<int>(0);
    const float step = static_cast<float>(o.fill_depth_m);
    // The candidates (unclaimed vegetation, off the frame border) are listed once and each ring
    // walks only them; every ring reads the owners of the ring before, as a full-frame copy per
    // ring did (same result), at a fraction of its cost (runs twice a frame with the refill).
    thread_local std::vector<int> todo, taken;  // kept across frames: fresh pages cost more than the pass
    todo.clear();
    for (int r = 1; r + 1 < h; ++r)
      for (int c = 1; c + 1 < w; ++c) {
        const int i = r * w + c;
        if (own[i] < 0 && veg[i] && !depthless[i]) todo.push_back(i);
      }
    for (int ring = 0; ring < o.fill_px && !todo.empty(); ++ring) {
      taken.clear();
      for (const int i : todo)
        for (int j : {i - 1, i + 1, i - w, i + w}) {
          if (own[j] < 0) continue;
          if (f.z[i] > 0 && f.z[j] > 0 && std::abs(f.z[i] - f.z[j]) > step) continue;
          taken.push_back(i), taken.push_back(own[j]);
          break;
        }
      if (taken.empty()) break;
      for (size_t k = 0; k < taken.size(); k += 2) own[taken[k]] = taken[k + 1];
      todo.erase(std::remove_if(todo.begin(), todo.end(), [&](int i) { return own[i] >= 0; }), todo.end());
    }
  };
  fill_unowned();
  // Beyond the paper: a contour that crossed a depth edge holds part of another leaf, most often
  // a small leaf behind whose own rim lost its depth (then no GVF edge stops the contour).
  // Within each leaf, depth pixels are joined across 4-neighbour steps of at most
  // split.step_m; when two or more of the parts have min_leaf_px each, every pixel of the leaf
  // goes to the part nearest to it inside the leaf (geodesic), and each part is a leaf.
  // The leaves hold about 6 % of a frame's pixels: the split, merge and measure passes walk
  // this ascending list of them instead of the whole image (same order, same results). Their
  // per-pixel scratch is set at these pixels only and never read elsewhere.
  thread_local std::vector<int> owned;
  owned.clear();
  {
    const int* own = owner.ptr<int>(0);
    for (size_t i = 0; i < n; ++i)
      if (own[i] >= 0) owned.push_back(int(i));
  }
  if (o.split_depth_steps) {
    int* own = owner.ptr<int>(0);
    thread_local std::vector<int> part, uf, size, label, queue;
    part.resize(n);
    uf.resize(n);
    size.resize(n);
    label.resize(n);
    for (int i : owned) part[i] = -1, uf[i] = i, size[i] = 0, label[i] = -1;
    auto find = [&](int x) {
      while (uf[x] != x) x = uf[x] = uf[uf[x]];
      return x;
    };
    const float step = static_cast<float>(o.split_step_m);
    for (const int ii : owned) {
      const size_t i = size_t(ii);
      const int r = ii / w, c = ii % w;
      if (!(f.z[i] > 0)) continue;
      if (c + 1 < w && own[i + 1] == own[i] && f.z[i + 1] > 0 && std::abs(f.z[i + 1] - f.z[i]) <= step) uf[find(int(i + 1))] = find(int(i));
      if (r + 1 < h && own[i + w] == own[i] && f.z[i + w] > 0 && std::abs(f.z[i + w] - f.z[i]) <= step) uf[find(int(i + w))] = find(int(i));
    }
    // Each depth pixel's root, once (the passes below read it three times).
    for (const int i : owned)
      if (f.z[i] > 0) ++size[uf[i] = find(i)];
    // Large parts per leaf; a leaf with two or more is split.
    std::map<int, std::vector<int>> large;  // leaf -> roots of its large parts
    for (const int i : owned)
      if (f.z[i] > 0 && uf[i] == i && size[i] >= o.split_min_part_px) large[own[i]].push_back(i);
    queue.clear();
    for (const auto& [leaf, roots] : large) {
      if (roots.size() < 2) continue;
      for (size_t k = 0; k < roots.size(); ++k) {
        // The largest part keeps the leaf's index; the others become new leaves.
        int group = leaf;
        if (k > 0) {
          group = static_cast<int>(masks.size());
          masks.emplace_back();
          mask_area.push_back(0);
          boxes.emplace_back();
          parent.push_back(group);
        }
        part[roots[k]] = group;
      }
    }
    for (const int i : owned)
      if (f.z[i] > 0 && part[uf[i]] >= 0) label[i] = part[uf[i]], queue.push_back(i);
    // Breadth-first from the parts over the rest of their leaf.
    GrowPartsOverLeaf(own, w, h, queue, label.data());
    for (const int i : owned)
      if (label[i] >= 0) own[i] = label[i];
  }
  // Beyond the paper, normal split: two leaves that touch with no depth step between them (one
  // lying on the other) give no GVF edge, and one contour takes both. They almost always differ
  // in orientation (tuning frames: 30-70 degrees between the two GT normals in 17 of 19 such
  // pairs), while one leaf's normal turns smoothly. Each leaf of split.normals.min_px or more
  // gets a normal per depth pixel from the smoothed depth (central differences
  // split.normals.step_px apart, all four inside the leaf); 2-means on the normals, and the
  // largest 4-connected part of each cluster. The leaf is split when both parts hold at least
  // split.normals.min_part of its normal pixels (and min_leaf_px), their mean normals differ by
  // split.normals.min_angle_deg, and one quadric over both fits at least split.normals.min_ratio
  // times worse than the worse part alone (a twisted or cupped leaf is one quadric; the surface
  // merge below tests the same thing the other way round). The leaf's other pixels go to the
  // part nearest inside the leaf, as in the depth-step split.
  if (o.split_normals) {
    int* own = owner.ptr<int>(0);
    const int groups = static_cast<int>(masks.size());
    thread_local std::vector<std::vector<int>> members;
    if (int(members.size()) < groups) members.resize(groups);
    for (auto& m : members) m.clear();
    for (const int i : owned) members[own[i]].push_back(i);
    thread_local std::vector<Eigen::Vector3f> normal, smoothed;
    thread_local std::vector<char> has_normal;
    thread_local std::vector<int> cluster, label, queue;
    normal.resize(n);
    if (o.split_normal_smooth_px > 0) smoothed.resize(n), has_normal.resize(n, 0);
    cluster.resize(n);
    label.resize(n);
    const int k = o.split_normal_step_px;
    const float* fz = filled.ptr<float>(0);
    auto point = [&](int i) -> Eigen::Vector3d { return ray(i % w + 0.5, i / w + 0.5) * double(fz[i]); };
    const double cos_min = std::cos(o.split_normal_min_angle_deg * M_PI / 180.0);
    std::vector<int> with_normal;
    std::vector<Eigen::Vector3d> pa, pb, pab;
    for (int g = 0; g < groups; ++g) {
      const auto& mem = members[g];
      if (int(mem.size()) < o.split_normal_min_px) continue;
      with_normal.clear();
      for (const int i : mem) {
        cluster[i] = -1, label[i] = -1;
        const int r = i / w, c = i % w;
        if (!(f.z[i] > 0) || r < k || c < k || r + k >= h || c + k >= w) continue;
        const int left = i - k, right = i + k, up = i - k * w, down = i + k * w;
        if (own[left] != g || own[right] != g || own[up] != g || own[down] != g) continue;
        Eigen::Vector3d nn = (point(right) - point(left)).cross(point(down) - point(up));
        const double len = nn.norm();
        if (!(len > 0)) continue;
        nn /= len;
        if (nn.z() > 0) nn = -nn;  // towards the camera
        normal[i] = nn.cast<float>();
        with_normal.push_back(i);
      }
      // Normals of central differences are noisy from pixel to pixel, so the 2-means clusters
      // came out fragmented: on the tuning frames most touching pairs that stayed one leaf
      // failed because the smaller leaf's largest 4-connected part held 10-50 normal pixels.
      // Each normal is first averaged over the leaf's own normals in a (2r+1)^2 square (none
      // from across its outline). has_normal is set for this leaf's pixels only, and cleared.
      if (const int r = o.split_normal_smooth_px; r > 0) {
        for (const int i : with_normal) has_normal[i] = 1;
        for (const int i : with_normal) {
          const int y = i / w, x = i % w;
          Eigen::Vector3f acc = Eigen::Vector3f::Zero();
          for (int yy = std::max(y - r, 0); yy <= std::min(y + r, h - 1); ++yy)
            for (int xx = std::max(x - r, 0); xx <= std::min(x + r, w - 1); ++xx)
              if (has_normal[yy * w + xx]) acc += normal[yy * w + xx];
          smoothed[i] = acc.normalized();
        }
        for (const int i : with_normal) has_normal[i] = 0, normal[i] = smoothed[i];
      }
      const int min_part = std::max(o.min_leaf_px, int(std::ceil(o.split_normal_min_part * with_normal.size())));
      if (int(with_normal.size()) < 2 * min_part) continue;
      // 2-means on the unit normals, seeded by the normal farthest from the mean and the one
      // farthest from that.
      Eigen::Vector3f mean = Eigen::Vector3f::Zero();
      for (const int i : with_normal) mean += normal[i];
      mean.normalize();
      Eigen::Vector3f c0 = mean, c1 = mean;
      float lo = 2;
      for (const int i : with_normal)
        if (normal[i].dot(mean) < lo) lo = normal[i].dot(mean), c0 = normal[i];
      lo = 2;
      for (const int i : with_normal)
        if (normal[i].dot(c0) < lo) lo = normal[i].dot(c0), c1 = normal[i];
      if (c0.dot(c1) > cos_min) continue;  // no two directions that far apart
      for (int it = 0; it < 8; ++it) {
        Eigen::Vector3f s0 = Eigen::Vector3f::Zero(), s1 = Eigen::Vector3f::Zero();
        for (const int i : with_normal) {
          cluster[i] = normal[i].dot(c1) > normal[i].dot(c0);
          (cluster[i] ? s1 : s0) += normal[i];
        }
        if (s0.norm() == 0 || s1.norm() == 0) break;
        c0 = s0.normalized(), c1 = s1.normalized();
      }
      if (c0.dot(c1) > cos_min) continue;
      // The largest 4-connected part of each cluster (breadth-first over the leaf's normal pixels).
      int best[2] = {-1, -1}, best_size[2] = {0, 0}, next = 0;
      for (const int s : with_normal) {
        if (label[s] >= 0) continue;
        const int id = next++;
        queue.clear();
        queue.push_back(s);
        label[s] = id;
        for (size_t q = 0; q < queue.size(); ++q)
          for (const int j : Adjacent4(queue[q], w, h))
            if (j >= 0 && own[j] == g && label[j] < 0 && cluster[j] == cluster[s]) label[j] = id, queue.push_back(j);
        const int cl = cluster[s];
        if (int(queue.size()) > best_size[cl]) best_size[cl] = int(queue.size()), best[cl] = id;
      }
      if (std::min(best_size[0], best_size[1]) < min_part) continue;
      pa.clear(), pb.clear();
      for (const int i : with_normal) {
        if (label[i] == best[0]) pa.emplace_back(f.x[i], f.y[i], f.z[i]);
        if (label[i] == best[1]) pb.emplace_back(f.x[i], f.y[i], f.z[i]);
      }
      const double ra = FitSurface(pa, false).rms, rb = FitSurface(pb, false).rms;
      pab.assign(pa.begin(), pa.end());
      pab.insert(pab.end(), pb.begin(), pb.end());
      const double joint = FitSurface(pab, false).rms;
      if (!(joint >= o.split_normal_min_ratio * std::max({ra, rb, 1e-4}))) continue;
      // Split: the larger part keeps the leaf's index.
      const int big = best_size[0] >= best_size[1] ? 0 : 1;
      const int added = static_cast<int>(masks.size());
      masks.emplace_back();
      mask_area.push_back(0);
      boxes.emplace_back();
      parent.push_back(added);
      queue.clear();
      for (const int i : mem) cluster[i] = -1;  // reused: the part each pixel goes to
      for (const int i : with_normal)
        if (label[i] == best[0] || label[i] == best[1]) cluster[i] = (label[i] == best[big]) ? g : added, queue.push_back(i);
      GrowPartsOverLeaf(own, w, h, queue, cluster.data());  // every queued pixel is still leaf g's
      for (const int i : mem)
        if (cluster[i] >= 0) own[i] = cluster[i];
    }
  }
  // Beyond the paper: a leaf that got two centres of divergence (a fold, a twist, a petiole's
  // shadow in the depth) can end up as two contours that meet without a depth edge between them.
  // Adjacent leaves merge when one quadric surface fits their joint points about as well as the
  // worse of the two alone (merge.max_ratio) and well in absolute terms (merge.max_rms_m); two
  // different leaves that touch meet at an angle or a step, which a single quadric cannot follow.
  // Best pair first, then the fits are redone for the merged leaf.
  if (o.merge_surfaces) {
    int* own = owner.ptr<int>(0);
    const int groups = static_cast<int>(masks.size());
    std::map<std::pair<int, int>, int> contact;
    for (const int ii : owned) {
      const size_t i = size_t(ii);
      if (ii / w + 1 >= h || ii % w + 1 >= w) continue;
      for (size_t j : {i + 1, i + w}) {
        const int a = own[i], b = own[j];
        if (b >= 0 && b != a) ++contact[{std::min(a, b), std::max(a, b)}];
      }
    }
    thread_local std::vector<std::vector<Eigen::Vector3d>> pts;
    thread_local std::vector<Eigen::Vector3d> both;
    if (int(pts.size()) < groups) pts.resize(groups);
    for (auto& p : pts) p.clear();
    for (const int i : owned)
      if (f.z[i] > 0) pts[own[i]].emplace_back(f.x[i], f.y[i], f.z[i]);
    std::vector<double> rms(groups, -1);
    constexpr size_t kMinPoints = 12;  // fewer leave the quadric's six terms undetermined
    for (int k = 0; k < groups; ++k)
      if (pts[k].size() >= kMinPoints) rms[k] = FitSurface(pts[k], false).rms;
    std::map<std::pair<int, int>, double> joint;  // cache of joint fits
    std::vector<int> merged_into(groups);
    std::iota(merged_into.begin(), merged_into.end(), 0);
    for (;;) {
      double best_score = 0;
      std::pair<int, int> best{-1, -1};
      for (const auto& [key, count] : contact) {
        const auto [a, b] = key;
        if (count < o.merge_min_contact_px || rms[a] < 0 || rms[b] < 0) continue;
        auto it = joint.find(key);
        if (it == joint.end()) {
          both.assign(pts[a].begin(), pts[a].end());
          both.insert(both.end(), pts[b].begin(), pts[b].end());
          it = joint.emplace(key, FitSurface(both, false).rms).first;
        }
        const double score = it->second / std::max({rms[a], rms[b], 1e-4});
        if (it->second <= o.merge_max_rms_m && score <= o.merge_max_ratio && (best.first < 0 || score < best_score)) best_score = score, best = key;
      }
      if (best.first < 0) break;
      const auto [a, b] = best;
      pts[a].insert(pts[a].end(), pts[b].begin(), pts[b].end());
      pts[b].clear();
      rms[a] = joint[best];
      rms[b] = -1;
      merged_into[b] = a;
      parent[b] = a;
      std::map<std::pair<int, int>, int> next;
      for (const auto& [key, count] : contact) {
        int x = key.first == b ? a : key.first, y = key.second == b ? a : key.second;
        if (x == y) continue;
        next[{std::min(x, y), std::max(x, y)}] += count;
      }
      contact.swap(next);
      for (auto it = joint.begin(); it != joint.end();)
        it = (it->first.first == a || it->first.second == a || it->first.first == b || it->first.second == b) ? joint.erase(it) : std::next(it);
    }
    for (const int i : owned) {
      int k = own[i];
      while (merged_into[k] != k) k = merged_into[k];
      own[i] = k;
    }
  }
  // Beyond the paper: the splits leave small parts (split.min_part_px is far below min_leaf_px:
  // the strip of a leaf behind that a front contour took often has only 20-60 depth pixels, its
  // rim having lost depth). A leaf still under min_leaf_px after the merge would be dropped; with
  // snake.refill_small its pixels are released and the fill above runs again, so that they join
  // the adjacent leaf they are continuous with (most often the rest of the leaf behind).
  if (o.refill_small) {
    int* own = owner.ptr<int>(0);
    std::vector<int> pixels(masks.size(), 0);
    for (const int i : owned) ++pixels[own[i]];
    bool released = false;
    for (const int i : owned)
      if (pixels[own[i]] < o.min_leaf_px) own[i] = -1, released = true;
    if (released) fill_unowned();
  }
  // The depthless leaves, each its own instance, and part of the vegetation from here on.
  if (depthless_count > 0) {
    const int first = static_cast<int>(masks.size());
    masks.resize(first + depthless_count);
    parent.resize(first + depthless_count);
    std::iota(parent.begin() + first, parent.end(), first);
    int* own = owner.ptr<int>(0);
    for (size_t i = 0; i < n; ++i)
      if (depthless[i] && own[i] < 0) own[i] = first + depthless[i] - 1, veg[i] = 255;
  }
  res.times.snakes_ms = Ms(t);

  // 5. Instances and per-leaf measures.
  t = Clock::now();
  std::vector<int> roots;
  for (size_t k = 0; k < masks.size(); ++k)
    if (parent[k] == int(k)) roots.push_back(int(k));
  std::vector<int> pixels(masks.size(), 0);
  const int* own = owner.ptr<int>(0);
  owned.clear();  // the depthless leaves joined since
  for (size_t i = 0; i < n; ++i)
    if (own[i] >= 0) owned.push_back(int(i)), ++pixels[own[i]];
  std::vector<int> id_of(masks.size(), 0);
  int next_id = 0;
  for (int r : roots)
    if (pixels[r] >= o.min_leaf_px) id_of[r] = ++next_id;
  res.instances = cv::Mat(h, w, CV_16U, cv::Scalar(0));
  uint16_t* inst = res.instances.ptr<uint16_t>(0);
  for (const int i : owned) inst[i] = static_cast<uint16_t>(id_of[own[i]]);

  const double pitch = o.camera_pitch_deg * M_PI / 180.0;
  // Camera -> gravity frame (z up): x right, camera y down, camera z forward and pitched down.
  Eigen::Matrix3d world_from_camera;
  world_from_camera.col(0) = Eigen::Vector3d(1, 0, 0);
  world_from_camera.col(2) = Eigen::Vector3d(0, std::cos(pitch), -std::sin(pitch));
  world_from_camera.col(1) = world_from_camera.col(2).cross(world_from_camera.col(0));

  res.leaves.resize(next_id);
  std::vector<std::vector<int>> members(next_id + 1);
  std::vector<cv::Rect> leaf_box(next_id + 1);
  for (const int i : owned)
    if (inst[i]) members[inst[i]].push_back(i);
  for (int id = 1; id <= next_id; ++id) {
    LeafMeasure& L = res.leaves[id - 1];
    L.id = id;
    const auto& mem = members[id];
    L.pixels = static_cast<int>(mem.size());
    int r0 = h, r1 = 0, c0 = w, c1 = 0;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    double su = 0, sv = 0;
    for (int i : mem) {
      const int r = i / w, c = i % w;
      r0 = std::min(r0, r), r1 = std::max(r1, r), c0 = std::min(c0, c), c1 = std::max(c1, c);
      su += c + 0.5, sv += r + 0.5;
      if (f.z[i] > 0) mean += Eigen::Vector3d(f.x[i], f.y[i], f.z[i]), ++L.points;
    }
    L.u_px = su / mem.size();
    L.v_px = sv / mem.size();
    leaf_box[id] = cv::Rect(c0, r0, c1 - c0 + 1, r1 - r0 + 1);
    if (L.points < 3) continue;
    mean /= L.points;
    // Too few depth points (a leaf seen almost edge-on) to tell its area: left empty, as for a
    // leaf without depth, rather than a surface guessed from a handful of points.
    const bool area_known = L.points >= o.area_min_points;
    if (!area_known) L.area_cm2 = std::nan("");
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (int i : mem)
      if (f.z[i] > 0) {
        const Eigen::Vector3d d = Eigen::Vector3d(f.x[i], f.y[i], f.z[i]) - mean;
        cov += d * d.transpose();
      }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
    Eigen::Vector3d normal = eig.eigenvectors().col(0);
    const Eigen::Vector3d nw = world_from_camera * normal;
    L.angle_deg = std::acos(std::clamp(std::abs(nw.z()), 0.0, 1.0)) * 180.0 / M_PI;

    if (!area_known) continue;
    if (o.area_surface == AreaSurface::kQuadric) {
      // Area: a quadric fitted to the leaf's points; each pixel of the mask, with depth or
      // without, is the patch its ray cuts from that surface: the fronto-parallel footprint
      // (z/fx)(z/fy) times cos(ray to optical axis) / cos(ray to surface normal). Holes and
      // rims without depth count at the fitted depth instead of a neighbour's, and the noise of
      // single pixels averages out over the whole leaf.
      thread_local std::vector<Eigen::Vector3d> pts;
      pts.clear();
      float zmin = 1e9f, zmax = 0;
      for (int i : mem)
        if (f.z[i] > 0) pts.emplace_back(f.x[i], f.y[i], f.z[i]), zmin = std::min(zmin, f.z[i]), zmax = std::max(zmax, f.z[i]);
      const Surface sf = FitSurface(pts, true, o.area_robust_passes);
      double area = 0;
      for (int i : mem) {
        const Eigen::Vector3d d = ray(i % w + 0.5, i / w + 0.5);
        double cos_incidence = 1;
        double z = sf.ok ? RayDepth(sf, d, &cos_incidence) : mean.z();
        if (!std::isfinite(z) || !std::isfinite(cos_incidence)) z = mean.z(), cos_incidence = 1;
        // A ray nearly parallel to a steep leaf meets the surface far away: keep the depth
        // within the depths the leaf was seen at.
        z = std::clamp(z, double(zmin), double(zmax));
        // The patch is capped at area.max_stretch times its footprint, as for the mesh.
        const double stretch = std::min(1.0 / (d.norm() * std::max(cos_incidence, 1e-6)), o.area_max_stretch);
        area += (z / fx) * (z / fy) * stretch;
      }
      L.area_cm2 = area * 1e4;
      continue;
    }
    // Area: depth inside the leaf smoothed by normalised convolution (holes filled from their
    // neighbours, or from the PCA plane where none is near), then each pixel's square footprint,
    // its four corners back-projected at the averaged depth of the pixels that share them, is
    // two triangles of a surface over exactly the leaf's pixels.
    const cv::Rect box(c0, r0, c1 - c0 + 1, r1 - r0 + 1);
    const cv::Rect pad = cv::Rect(box.x - 6, box.y - 6, box.width + 12, box.height + 12) & cv::Rect(0, 0, w, h);
    cv::Mat zb(pad.size(), CV_32F, cv::Scalar(0)), wb(pad.size(), CV_32F, cv::Scalar(0)), in(pad.size(), CV_8U, cv::Scalar(0));
    for (int i : mem) {
      const int r = i / w - pad.y, c = i % w - pad.x;
      in.at<uint8_t>(r, c) = 1;
      if (f.z[i] > 0) zb.at<float>(r, c) = f.z[i], wb.at<float>(r, c) = 1;
    }
    if (o.smooth_sigma_px > 0) {
      cv::GaussianBlur(zb, zb, {0, 0}, o.smooth_sigma_px);
      cv::GaussianBlur(wb, wb, {0, 0}, o.smooth_sigma_px);
    }
    const double plane_d = normal.dot(mean);
    float zmin = 1e9f, zmax = 0;
    for (int i : mem)
      if (f.z[i] > 0) zmin = std::min(zmin, f.z[i]), zmax = std::max(zmax, f.z[i]);
    cv::Mat zs(pad.size(), CV_32F, cv::Scalar(0));
    for (int r = 0; r < pad.height; ++r)
      for (int c = 0; c < pad.width; ++c) {
        if (!in.at<uint8_t>(r, c)) continue;
        const float ww = wb.at<float>(r, c);
        double z = ww > 0.05f ? zb.at<float>(r, c) / ww : 0.0;
        if (z <= 0) {
          const Eigen::Vector3d d = ray(c + pad.x + 0.5, r + pad.y + 0.5);
          z = std::abs(normal.dot(d)) > 1e-3 ? plane_d / normal.dot(d) : mean.z();
          // A ray nearly parallel to a steep leaf's plane meets it far away: keep the fill
          // within the depths the leaf was seen at.
          z = std::clamp(z, double(zmin), double(zmax));
        }
        zs.at<float>(r, c) = static_cast<float>(z);
      }
    auto corner = [&](int r, int c) -> Eigen::Vector3d {  // corner at the top-left of pixel (r, c), pad coordinates
      double s = 0;
      int k = 0;
      for (int dr = -1; dr <= 0; ++dr)
        for (int dc = -1; dc <= 0; ++dc) {
          const int rr = r + dr, cc = c + dc;
          if (rr >= 0 && cc >= 0 && rr < pad.height && cc < pad.width && in.at<uint8_t>(rr, cc)) s += zs.at<float>(rr, cc), ++k;
        }
      return ray(c + pad.x, r + pad.y) * (s / k);
    };
    double area = 0;
    for (int r = 0; r < pad.height; ++r)
      for (int c = 0; c < pad.width; ++c) {
        if (!in.at<uint8_t>(r, c)) continue;
        const Eigen::Vector3d a = corner(r, c), b = corner(r, c + 1), cc = corner(r + 1, c + 1), d = corner(r + 1, c);
        const double quad = 0.5 * ((b - a).cross(cc - a).norm() + (cc - a).cross(d - a).norm());
        // A mask that strays over a depth step (onto the leaf behind, or the ground) would add
        // one long sliver per pixel: a pixel's patch is capped at area.max_stretch times its
        // fronto-parallel footprint. 2 is a surface at 60 degrees to the ray, the steepest the
        // Kinect returns depth from at all.
        const double z = zs.at<float>(r, c);
        area += std::min(quad, o.area_max_stretch * (z / fx) * (z / fy));
      }
    L.area_cm2 = area * 1e4;
  }
  // Occlusion guess and contours.
  std::vector<int> nearer(next_id + 1, 0);
  for (const int ii : owned) {
    const size_t i = size_t(ii);
    const int r = ii / w, c = ii % w;
    if (r < 1 || r + 1 >= h || c < 1 || c + 1 >= w) continue;
    if (!inst[i] || !(f.z[i] > 0)) continue;
    for (size_t j : {i + 1, i + w, i - 1, i - w})
      if (inst[j] && inst[j] != inst[i] && f.z[j] > 0 && f.z[j] < f.z[i] - 0.004f) {
        ++nearer[inst[i]];
        break;
      }
  }
  for (auto& L : res.leaves) {
    L.occluded = nearer[L.id] >= 4;
    const cv::Rect roi = cv::Rect(leaf_box[L.id].x - 1, leaf_box[L.id].y - 1, leaf_box[L.id].width + 2, leaf_box[L.id].height + 2) & cv::Rect(0, 0, w, h);
    cv::Mat m = res.instances(roi) == L.id;
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(m, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE, roi.tl());
    size_t best = 0;
    for (size_t k = 0; k < contours.size(); ++k)
      if (contours[k].size() > contours[best].size()) best = k;
    if (!contours.empty()) L.contour = contours[best];
  }
  res.times.measure_ms = Ms(t);
  return res;
}

}  // namespace phenopod
