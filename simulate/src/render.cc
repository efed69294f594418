#include "phenopod/simulate/render.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "phenopod/core/error.h"

// How a frame is made (render.h has the outline):
//  1. Vertices go to the camera frame; triangles crossing the near plane or the guard band are
//     clipped (Sutherland-Hodgman) and fan-triangulated.
//  2. One serial pass over the triangles, in index order, fills two z-buffers (on 1/z, which
//     orders like camera z and is affine in screen space): the supersampled canvas, for colour,
//     and the output pixels' own centres (PixelCentres), for depth, label, phytomer, normal and
//     incidence. Both use the same fixed-point edge functions and top-left rule. Serial and in
//     index order is what makes the result independent of the thread count.
//  3. Per canvas sample (OpenMP over rows): the ray is intersected with its triangle, which gives
//     perspective-correct barycentrics without storing any; albedo per sample, lighting once per
//     pixel and triangle; the ss x ss block is box-filtered into a canvas pixel.
//  4. Per output pixel (OpenMP over rows): colour bilinear from the canvas at the pixel centre's
//     undistorted position; the geometric outputs from its pixel-centre triangle, intersected
//     with the pixel's exact ray, so they are ground truth at the pixel centre.
// Working memory is kept per calling thread between calls, and the per-camera tables (the
// undistortion map, the pixel-centre buckets) are reused while the intrinsics stay the same.

namespace phenopod::sim {
namespace {

// Coverage is decided in fixed point so that two triangles sharing an edge compute bit-exactly
// opposite edge functions; with the top-left rule every sample on a shared edge then belongs to
// exactly one of them (no cracks, no double hits), which floating point cannot guarantee.
constexpr int kSubpixelBits = 8;
constexpr int64_t kSubpixelOne = int64_t{1} << kSubpixelBits;
constexpr int64_t kSubpixelHalf = kSubpixelOne / 2;

// Canvas pixels around the undistorted image's extent, so that the bilinear colour lookup of a
// border pixel has both neighbours.
constexpr double kCanvasMargin = 2.0;
// A distortion model that undistorts the border absurdly far (a diverged Newton iteration)
// must not allocate an absurd canvas: its extent is capped at this multiple of the image.
constexpr double kMaxCanvasScale = 4.0;
// Triangles are clipped to a guard band this many canvas sizes beyond each side, which bounds
// fixed-point coordinates (and the int64 edge functions) whatever the geometry does.
constexpr double kGuardBandScale = 1.0;
// Blinn-Phong exponent, applied by repeated squaring: 2^5.
constexpr int kShininessSquarings = 5;

// The undistorted pinhole canvas. fx, fy equal the camera's; cx, cy place the image inside.
struct Canvas {
  int width = 0, height = 0;                  // canvas pixels (1x)
  double cx = 0, cy = 0;                      // principal point in canvas pixels
  int ss = 1;                                 // supersampling factor
  int sw = 0, sh = 0;                         // samples
  double sfx = 0, sfy = 0, scx = 0, scy = 0;  // intrinsics in sample units
};

// Where each output pixel looks in the canvas: its undistorted normalised ray (x/z, y/z).
struct PixelMap {
  std::vector<Eigen::Vector2d> ray;  // row-major, width x height; empty for pinhole models
  // The camera the map was made for and the canvas it implies (supersample not yet applied),
  // so that the next call with the same intrinsics reuses it.
  CameraModel model = CameraModel::kPinhole;
  int width = 0, height = 0;
  std::vector<double> params;
  Canvas canvas;
  bool Matches(const CameraIntrinsics& camera) const {
    return !ray.empty() && model == camera.model && width == camera.width &&
           height == camera.height && params == camera.params;
  }
};

// Clipping planes in the camera frame, inside where the value is >= 0: the near plane, then
// the four guard-band planes through the camera centre.
struct ClipPlanes {
  double near_m;
  double x_lo, x_hi, y_lo, y_hi;  // normalised coordinates of the guard band
  double Distance(int plane, const Eigen::Vector3d& p) const {
    switch (plane) {
      case 0:
        return p.z() - near_m;
      case 1:
        return p.x() - x_lo * p.z();
      case 2:
        return x_hi * p.z() - p.x();
      case 3:
        return p.y() - y_lo * p.z();
      default:
        return y_hi * p.z() - p.y();
    }
  }
  uint8_t Outcode(const Eigen::Vector3d& p) const {
    uint8_t code = 0;
    for (int k = 0; k < 5; ++k)
      if (Distance(k, p) < 0) code |= static_cast<uint8_t>(1u << k);
    return code;
  }
};

constexpr uint8_t kInvalidVertex = 0x80;  // outcode bit beyond the five planes

struct FixedPoint {
  int64_t x, y;
};

inline FixedPoint Project(const Canvas& canvas, const Eigen::Vector3d& p) {
  const double X = canvas.sfx * p.x() / p.z() + canvas.scx;
  const double Y = canvas.sfy * p.y() / p.z() + canvas.scy;
  return {std::llround(X * kSubpixelOne), std::llround(Y * kSubpixelOne)};
}

// floor(a / 2^kSubpixelBits): GCC (and C++20) shift negative values arithmetically, and the
// shift avoids a 64-bit division per bounding-box edge of 300k triangles.
inline int64_t FloorSubpixel(int64_t a) {
  return a >> kSubpixelBits;
}
inline int64_t CeilSubpixel(int64_t a) {
  return -((-a) >> kSubpixelBits);
}

struct DepthBuffer {
  int sw = 0, sh = 0;
  std::vector<float> inv_z;  // 1/z; 0 = nothing
  std::vector<int32_t> id;   // triangle index; -1 = nothing
};

// 1/z of a triangle's plane as an affine function of sample coordinates.
struct InverseDepthPlane {
  double a, b, c;
  float lo, hi;  // range of 1/z over the (clipped) triangle's vertices, against extrapolation
};

// Edge a->b: E(p) = (b.x - a.x)(p.y - a.y) - (b.y - a.y)(p.x - a.x), > 0 inside. The top-left
// rule keeps E == 0 only for edges with d.y < 0, or d.y == 0 and d.x > 0; the same edge seen
// from the neighbouring triangle runs the other way, so exactly one of the two keeps it. The
// rule is folded into a bias of -1, so "inside" is E + bias >= 0.
struct Edge {
  int64_t dx, dy, bias;
  FixedPoint a;
  int64_t At(int64_t px, int64_t py) const { return dx * (py - a.y) - dy * (px - a.x) + bias; }
};

inline Edge MakeEdge(FixedPoint a, FixedPoint b) {
  const int64_t dx = b.x - a.x, dy = b.y - a.y;
  const bool top_left = dy < 0 || (dy == 0 && dx > 0);
  return {dx, dy, top_left ? 0 : -1, a};
}

// A triangle oriented for the edge functions (surfaces are two-sided: every triangle is turned
// one way), with its bounding box in fixed point. False if it has no area.
struct ScreenTriangle {
  Edge e0, e1, e2;
  int64_t min_x, max_x, min_y, max_y;
};

inline bool SetUpTriangle(FixedPoint v0, FixedPoint v1, FixedPoint v2, ScreenTriangle* t) {
  const int64_t area = (v1.x - v0.x) * (v2.y - v0.y) - (v1.y - v0.y) * (v2.x - v0.x);
  if (area == 0) return false;
  if (area < 0) std::swap(v1, v2);
  t->e0 = MakeEdge(v1, v2);
  t->e1 = MakeEdge(v2, v0);
  t->e2 = MakeEdge(v0, v1);
  t->min_x = std::min({v0.x, v1.x, v2.x});
  t->max_x = std::max({v0.x, v1.x, v2.x});
  t->min_y = std::min({v0.y, v1.y, v2.y});
  t->max_y = std::max({v0.y, v1.y, v2.y});
  return true;
}

// Into the supersampled canvas: every sample centre (i + 0.5) inside the triangle.
void RasterTriangle(const ScreenTriangle& t, const InverseDepthPlane& plane, int32_t id,
                    DepthBuffer* buffer) {
  const int64_t i0 = std::max<int64_t>(0, CeilSubpixel(t.min_x - kSubpixelHalf));
  const int64_t i1 = std::min<int64_t>(buffer->sw - 1, FloorSubpixel(t.max_x - kSubpixelHalf));
  const int64_t j0 = std::max<int64_t>(0, CeilSubpixel(t.min_y - kSubpixelHalf));
  const int64_t j1 = std::min<int64_t>(buffer->sh - 1, FloorSubpixel(t.max_y - kSubpixelHalf));
  if (i0 > i1 || j0 > j1) return;
  const int64_t px = i0 * kSubpixelOne + kSubpixelHalf, py = j0 * kSubpixelOne + kSubpixelHalf;
  int64_t r0 = t.e0.At(px, py), r1 = t.e1.At(px, py), r2 = t.e2.At(px, py);
  const int64_t sx0 = -t.e0.dy * kSubpixelOne, sx1 = -t.e1.dy * kSubpixelOne,
                sx2 = -t.e2.dy * kSubpixelOne;
  const int64_t sy0 = t.e0.dx * kSubpixelOne, sy1 = t.e1.dx * kSubpixelOne,
                sy2 = t.e2.dx * kSubpixelOne;

  const int sw = buffer->sw;
  float* inv_z = buffer->inv_z.data();
  int32_t* ids = buffer->id.data();
  for (int64_t j = j0; j <= j1; ++j) {
    int64_t w0 = r0, w1 = r1, w2 = r2;
    const double row_value = plane.b * (static_cast<double>(j) + 0.5) + plane.c;
    const size_t row_offset = static_cast<size_t>(j) * sw;
    for (int64_t i = i0; i <= i1; ++i) {
      if ((w0 | w1 | w2) >= 0) {
        const float z =
            std::clamp(static_cast<float>(plane.a * (static_cast<double>(i) + 0.5) + row_value),
                       plane.lo, plane.hi);
        const size_t k = row_offset + static_cast<size_t>(i);
        // Strictly nearer wins, so on exact ties the lower triangle index stays: deterministic.
        if (z > inv_z[k]) {
          inv_z[k] = z;
          ids[k] = id;
        }
      }
      w0 += sx0;
      w1 += sx1;
      w2 += sx2;
    }
    r0 += sy0;
    r1 += sy1;
    r2 += sy2;
  }
}

// The output pixels' centres, at their (undistorted) canvas positions, bucketed by canvas
// pixel so that a triangle finds the centres inside its bounding box. Rasterising these points
// with the same fixed-point edge functions as the canvas gives every output pixel the
// front-most triangle exactly under its centre: depth, label and normals are then ground truth
// at the pixel centre, even where triangles are smaller than a sample.
struct PixelCentres {
  int cells_x = 0, cells_y = 0;     // canvas pixels
  std::vector<int32_t> cell_start;  // cells_x * cells_y + 1 offsets into the lists below
  std::vector<int32_t> pixel;       // output pixel index (row-major), in cell order
  // Its centre in fixed-point sample units; int32 suffices (a canvas under 2^23 samples wide)
  // and halves the table.
  std::vector<std::array<int32_t, 2>> position;
  // The z-buffer of the output pixels.
  std::vector<float> inv_z;
  std::vector<int32_t> id;
  // What the buckets were made for: they depend on the intrinsics and the supersampling only,
  // and are reused by the next call with the same ones.
  CameraModel model = CameraModel::kPinhole;
  int width = 0, height = 0, ss = 0;
  std::vector<double> params;
  bool Matches(const CameraIntrinsics& camera, int supersample) const {
    return ss == supersample && model == camera.model && width == camera.width &&
           height == camera.height && params == camera.params;
  }
};

// Canvas pixel (cell) of a non-negative fixed-point coordinate: cells are ss samples wide. A
// shift for the usual power-of-two supersampling, a 64-bit division per triangle otherwise.
struct CellSize {
  int64_t units;  // fixed-point units per cell
  int shift;      // log2(units), or -1
  int64_t Of(int64_t v) const { return shift >= 0 ? v >> shift : v / units; }
};

// Cells overlapping a triangle's bounding box, clamped to the canvas; false if none.
inline bool CellRange(const ScreenTriangle& t, const CellSize& cell, const PixelCentres& c,
                      int64_t* cx0, int64_t* cx1, int64_t* cy0, int64_t* cy1) {
  if (t.max_x < 0 || t.max_y < 0) return false;
  *cx0 = t.min_x < 0 ? 0 : cell.Of(t.min_x);
  *cy0 = t.min_y < 0 ? 0 : cell.Of(t.min_y);
  *cx1 = std::min<int64_t>(c.cells_x - 1, cell.Of(t.max_x));
  *cy1 = std::min<int64_t>(c.cells_y - 1, cell.Of(t.max_y));
  return *cx0 <= *cx1 && *cy0 <= *cy1;
}

void RasterPixelCentres(const ScreenTriangle& t, const InverseDepthPlane& plane, int32_t id,
                        const CellSize& cell, PixelCentres* centres) {
  int64_t cx0 = 0, cx1 = 0, cy0 = 0, cy1 = 0;
  if (!CellRange(t, cell, *centres, &cx0, &cx1, &cy0, &cy1)) return;
  const int32_t* start = centres->cell_start.data();
  for (int64_t cy = cy0; cy <= cy1; ++cy) {
    const size_t row = static_cast<size_t>(cy) * centres->cells_x;
    const int32_t k1 = start[row + cx1 + 1];
    for (int32_t k = start[row + cx0]; k < k1; ++k) {
      const FixedPoint q{centres->position[k][0], centres->position[k][1]};
      if ((t.e0.At(q.x, q.y) | t.e1.At(q.x, q.y) | t.e2.At(q.x, q.y)) < 0) continue;
      const double X = static_cast<double>(q.x) / kSubpixelOne,
                   Y = static_cast<double>(q.y) / kSubpixelOne;
      const float z =
          std::clamp(static_cast<float>(plane.a * X + plane.b * Y + plane.c), plane.lo, plane.hi);
      const int32_t p = centres->pixel[k];
      if (z > centres->inv_z[p]) {
        centres->inv_z[p] = z;
        centres->id[p] = id;
      }
    }
  }
}

// Sutherland-Hodgman against the near and guard-band planes. The intersection on an edge is
// always computed from its inside end to its outside end, so two triangles sharing that edge
// get bit-identical new vertices and stay crack-free after clipping.
int ClipPolygon(const ClipPlanes& planes, uint8_t outcodes, std::array<Eigen::Vector3d, 12>* poly,
                int n) {
  std::array<Eigen::Vector3d, 12> out;
  for (int plane = 0; plane < 5 && n >= 3; ++plane) {
    if (!(outcodes & (1u << plane))) continue;
    int m = 0;
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector3d& cur = (*poly)[k];
      const Eigen::Vector3d& next = (*poly)[(k + 1) % n];
      const double dc = planes.Distance(plane, cur), dn = planes.Distance(plane, next);
      const bool cur_in = dc >= 0, next_in = dn >= 0;
      if (cur_in) out[m++] = cur;
      if (cur_in != next_in) {
        const Eigen::Vector3d& in = cur_in ? cur : next;
        const Eigen::Vector3d& outside = cur_in ? next : cur;
        const double d_in = cur_in ? dc : dn, d_out = cur_in ? dn : dc;
        const double t = d_in / (d_in - d_out);
        out[m++] = in + t * (outside - in);
      }
      if (m >= 11) break;  // cannot happen for a triangle and five planes; guards the array
    }
    n = m;
    std::copy(out.begin(), out.begin() + n, poly->begin());
  }
  return n;
}

Canvas MakePinholeCanvas(const CameraIntrinsics& camera, int ss) {
  Canvas c;
  c.width = camera.width;
  c.height = camera.height;
  c.cx = camera.cx();
  c.cy = camera.cy();
  c.ss = ss;
  return c;
}

void FinishCanvas(const CameraIntrinsics& camera, Canvas* c) {
  c->sw = c->width * c->ss;
  c->sh = c->height * c->ss;
  c->sfx = camera.fx() * c->ss;
  c->sfy = camera.fy() * c->ss;
  c->scx = c->cx * c->ss;
  c->scy = c->cy * c->ss;
}

// Jacobian of Distort (core/camera_model.h) at normalised point p, in closed form for each
// COLMAP model.
Eigen::Matrix2d DistortJacobian(const CameraIntrinsics& camera, const Eigen::Vector2d& p) {
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0;
  switch (camera.model) {
    case CameraModel::kSimplePinhole:
    case CameraModel::kPinhole:
      return Eigen::Matrix2d::Identity();
    case CameraModel::kSimpleRadial:
      k1 = camera.params.at(3);
      break;
    case CameraModel::kRadial:
      k1 = camera.params.at(3);
      k2 = camera.params.at(4);
      break;
    case CameraModel::kOpenCV:
      k1 = camera.params.at(4);
      k2 = camera.params.at(5);
      p1 = camera.params.at(6);
      p2 = camera.params.at(7);
      break;
  }
  const double x = p.x(), y = p.y(), r2 = x * x + y * y;
  const double radial = 1 + k1 * r2 + k2 * r2 * r2;
  const double d_radial_d_r2 = k1 + 2 * k2 * r2;  // d radial / d x = d_radial_d_r2 * 2x
  Eigen::Matrix2d J;
  J(0, 0) = radial + 2 * x * x * d_radial_d_r2 + 2 * p1 * y + 6 * p2 * x;
  J(0, 1) = 2 * x * y * d_radial_d_r2 + 2 * p1 * x + 2 * p2 * y;
  J(1, 0) = 2 * x * y * d_radial_d_r2 + 2 * p1 * x + 2 * p2 * y;
  J(1, 1) = radial + 2 * y * y * d_radial_d_r2 + 6 * p1 * y + 2 * p2 * x;
  return J;
}

// Undistort of core/camera_model.h, by Newton from a given start with a closed-form Jacobian.
// The residual is core's own Distort, so the root is core's: a Jacobian that drifted from the
// model would only slow convergence, and a failure falls back to core's Undistort.
Eigen::Vector2d UndistortFrom(const CameraIntrinsics& camera, const Eigen::Vector2d& distorted,
                              Eigen::Vector2d x) {
  constexpr int kMaxIterations = 20;
  for (int i = 0; i < kMaxIterations; ++i) {
    const Eigen::Vector2d f = Distort(camera, x) - distorted;
    if (f.squaredNorm() < 1e-30) return x;
    const Eigen::Matrix2d J = DistortJacobian(camera, x);
    const double det = J.determinant();
    if (det == 0 || !std::isfinite(det)) break;
    const Eigen::Vector2d dx = J.inverse() * f;
    x -= dx;
    if (dx.squaredNorm() < 1e-30) return x;
  }
  return Undistort(camera, distorted);
}

// Undistorts every output pixel centre, and sizes the canvas to hold all of them. Using every
// pixel rather than the border costs nothing extra (the map is needed anyway) and stays right
// for distortions that are not monotonic in the radius.
Canvas MakeDistortedCanvas(const CameraIntrinsics& camera, PixelMap* map) {
  const int w = camera.width, h = camera.height;
  const double fx = camera.fx(), fy = camera.fy(), cx = camera.cx(), cy = camera.cy();
  map->ray.resize(static_cast<size_t>(w) * h);  // every entry is written below
#pragma omp parallel for schedule(dynamic, 8)
  for (int y = 0; y < h; ++y) {
    Eigen::Vector2d* row = &map->ray[static_cast<size_t>(y) * w];
    for (int x = 0; x < w; ++x) {
      const Eigen::Vector2d distorted((x + 0.5 - cx) / fx, (y + 0.5 - cy) / fy);
      if (x < 2) {
        row[x] = Undistort(camera, distorted);
      } else {
        // Start from the line through the two previous pixels' solutions: within ~1e-7 of the
        // root, so Newton needs one or two steps instead of Undistort's four or five.
        row[x] = UndistortFrom(camera, distorted, 2 * row[x - 1] - row[x - 2]);
      }
    }
  }
  // Image-pixel coordinates of the undistorted points, capped against a diverged Undistort.
  const double cap_x = kMaxCanvasScale * w, cap_y = kMaxCanvasScale * h;
  double min_x = 0, max_x = w, min_y = 0, max_y = h;
  for (Eigen::Vector2d& r : map->ray) {
    double px = fx * r.x() + cx, py = fy * r.y() + cy;
    if (!std::isfinite(px) || !std::isfinite(py)) px = py = 0;
    px = std::clamp(px, -cap_x, w + cap_x);
    py = std::clamp(py, -cap_y, h + cap_y);
    r = Eigen::Vector2d((px - cx) / fx, (py - cy) / fy);
    min_x = std::min(min_x, px);
    max_x = std::max(max_x, px);
    min_y = std::min(min_y, py);
    max_y = std::max(max_y, py);
  }
  // Shift the principal point by whole pixels, so that near the image centre (where the
  // distortion vanishes) output pixel centres land on canvas pixel centres and the bilinear
  // lookup does not blur.
  Canvas c;
  const double shift_x = std::ceil(kCanvasMargin - min_x),
               shift_y = std::ceil(kCanvasMargin - min_y);
  c.cx = cx + shift_x;
  c.cy = cy + shift_y;
  c.width = static_cast<int>(std::ceil(max_x + shift_x + kCanvasMargin));
  c.height = static_cast<int>(std::ceil(max_y + shift_y + kCanvasMargin));
  return c;
}

struct RayHit {
  double b0, b1, b2;  // barycentrics of the triangle's vertices
  double z;           // camera-frame depth
  bool ok;
};

// Ray (x, y, 1) from the camera centre against a camera-frame triangle (Moller-Trumbore). Since
// the ray's z is 1, the ray parameter is the camera-frame depth. Barycentrics from the exact
// intersection are perspective-correct by construction and need no per-sample storage.
inline RayHit IntersectRay(const Eigen::Vector3d& d, const Eigen::Vector3d& v0,
                           const Eigen::Vector3d& v1, const Eigen::Vector3d& v2) {
  const Eigen::Vector3d e1 = v1 - v0, e2 = v2 - v0;
  const Eigen::Vector3d p = d.cross(e2);
  const double det = e1.dot(p);
  if (det == 0 || !std::isfinite(det)) return {1.0 / 3, 1.0 / 3, 1.0 / 3, 0, false};
  const double inv = 1.0 / det;
  const Eigen::Vector3d s = -v0;
  const double b1 = s.dot(p) * inv;
  const Eigen::Vector3d q = s.cross(e1);
  const double b2 = d.dot(q) * inv;
  const double z = e2.dot(q) * inv;
  return {1.0 - b1 - b2, b1, b2, z, std::isfinite(z) && z > 0};
}

// Barycentrics clamped into the triangle, for attributes: a sample on the triangle's edge must
// not extrapolate normals or texture.
inline void ClampBarycentrics(RayHit* h) {
  double b0 = std::max(h->b0, 0.0), b1 = std::max(h->b1, 0.0), b2 = std::max(h->b2, 0.0);
  const double s = b0 + b1 + b2;
  if (s <= 0) {
    b0 = b1 = b2 = 1.0 / 3;
  } else {
    b0 /= s;
    b1 /= s;
    b2 /= s;
  }
  h->b0 = b0;
  h->b1 = b1;
  h->b2 = b2;
}

// Per-call working memory (~75 MB for a 1280 x 960 OPENCV camera at supersample 2), kept per
// calling thread between calls: allocating it afresh each call costs more in page faults than
// rasterising 300k triangles. Every buffer is fully rewritten by each call.
struct Scratch {
  PixelMap map;
  std::vector<Eigen::Vector3d> vertex_camera;
  std::vector<Eigen::Vector3f> vertex_camera_f;
  std::vector<FixedPoint> vertex_fixed;
  std::vector<uint8_t> vertex_outcode;
  DepthBuffer depth;
  PixelCentres centres;
  std::vector<Eigen::Vector3f> color;
  std::vector<uint8_t> needed;
};

class Renderer {
 public:
  Renderer(const Mesh& mesh, const CameraIntrinsics& camera,
           const Eigen::Matrix4d& world_from_camera, const RenderSettings& settings,
           Scratch* scratch)
      : mesh_(mesh),
        camera_(camera),
        settings_(settings),
        map_(scratch->map),
        vertex_camera_(scratch->vertex_camera),
        vertex_camera_f_(scratch->vertex_camera_f),
        vertex_fixed_(scratch->vertex_fixed),
        vertex_outcode_(scratch->vertex_outcode),
        depth_(scratch->depth),
        centres_(scratch->centres),
        color_(scratch->color),
        needed_(scratch->needed) {
    const Eigen::Matrix4d camera_from_world = world_from_camera.inverse();
    camera_from_world_r_ = camera_from_world.topLeftCorner<3, 3>();
    camera_from_world_t_ = camera_from_world.topRightCorner<3, 1>();
    world_from_camera_r_ = world_from_camera.topLeftCorner<3, 3>();
    camera_centre_ = world_from_camera.topRightCorner<3, 1>();
    has_normals_ = mesh.normals.size() == mesh.positions.size();
    has_uvs_ = mesh.uvs.size() == mesh.positions.size();
    const Light& light = settings.light;
    light_direction_ = light.direction_to_light.cast<double>();
    if (light_direction_.norm() > 0) light_direction_.normalize();
    light_direction_f_ = light_direction_.cast<float>();
    camera_centre_f_ = camera_centre_.cast<float>();
  }

  RenderResult Run() {
    // At most 8: ShadeCanvas' per-row arrays are sized for it, and 64 samples a pixel is far
    // beyond any use.
    const int ss = std::clamp(settings_.supersample, 1, 8);
    if (camera_.has_distortion()) {
      // The map is the costliest per-camera setup (a Newton solve per pixel) and depends on
      // the intrinsics only; sensors with one camera render many frames with the same one.
      if (!map_.Matches(camera_)) {
        map_.canvas = MakeDistortedCanvas(camera_, &map_);
        map_.model = camera_.model;
        map_.width = camera_.width;
        map_.height = camera_.height;
        map_.params = camera_.params;
      }
      canvas_ = map_.canvas;
      canvas_.ss = ss;
    } else {
      map_.ray.clear();
      canvas_ = MakePinholeCanvas(camera_, ss);
    }
    FinishCanvas(camera_, &canvas_);
    TransformVertices();
    Rasterise();
    ShadeCanvas();
    return Resample();
  }

 private:
  void TransformVertices() {
    const size_t n = mesh_.positions.size();
    vertex_camera_.resize(n);
    vertex_camera_f_.resize(n);
    vertex_fixed_.resize(n);
    vertex_outcode_.resize(n);
    const double gx = kGuardBandScale * canvas_.sw, gy = kGuardBandScale * canvas_.sh;
    planes_.near_m = std::max(static_cast<double>(settings_.near_m), 1e-6);
    planes_.x_lo = (-gx - canvas_.scx) / canvas_.sfx;
    planes_.x_hi = (canvas_.sw + gx - canvas_.scx) / canvas_.sfx;
    planes_.y_lo = (-gy - canvas_.scy) / canvas_.sfy;
    planes_.y_hi = (canvas_.sh + gy - canvas_.scy) / canvas_.sfy;
#pragma omp parallel for schedule(static)
    for (long i = 0; i < static_cast<long>(n); ++i) {
      const Eigen::Vector3d p =
          camera_from_world_r_ * mesh_.positions[i].cast<double>() + camera_from_world_t_;
      vertex_camera_[i] = p;
      vertex_camera_f_[i] = p.cast<float>();
      // A non-finite vertex gets its own flag, so that its triangles are skipped rather than
      // rasterised from garbage coordinates.
      vertex_outcode_[i] = p.allFinite() ? planes_.Outcode(p) : kInvalidVertex;
      vertex_fixed_[i] = vertex_outcode_[i] == 0 ? Project(canvas_, p) : FixedPoint{0, 0};
    }
  }

  // Where each output pixel's centre lies in the canvas, in canvas pixel units.
  Eigen::Vector2d CanvasPosition(int x, int y) const {
    if (map_.ray.empty())
      return {x + 0.5 + canvas_.cx - camera_.cx(), y + 0.5 + canvas_.cy - camera_.cy()};
    const Eigen::Vector2d& r = map_.ray[static_cast<size_t>(y) * camera_.width + x];
    return {camera_.fx() * r.x() + canvas_.cx, camera_.fy() * r.y() + canvas_.cy};
  }

  // Buckets the output pixel centres by canvas pixel (a counting sort, so the order within a
  // cell is the pixel order) and clears their z-buffer.
  void PreparePixelCentres() {
    const int w = camera_.width, h = camera_.height;
    PixelCentres& c = centres_;
    const size_t pixels = static_cast<size_t>(w) * h;
    c.inv_z.assign(pixels, 0.0f);
    c.id.assign(pixels, -1);
    cell_.units = static_cast<int64_t>(canvas_.ss) * kSubpixelOne;
    cell_.shift = -1;
    for (int b = 0; b < 62; ++b)
      if ((int64_t{1} << b) == cell_.units) cell_.shift = b;
    if (c.Matches(camera_, canvas_.ss)) return;
    c.ss = 0;  // invalid until rebuilt
    c.cells_x = canvas_.width;
    c.cells_y = canvas_.height;
    const size_t cells = static_cast<size_t>(c.cells_x) * c.cells_y;
    c.cell_start.assign(cells + 1, 0);
    c.pixel.resize(pixels);
    c.position.resize(pixels);
    std::vector<int32_t>& start = c.cell_start;
    const auto cell_of = [&](const Eigen::Vector2d& q) {
      const int cx = std::clamp(static_cast<int>(std::floor(q.x())), 0, c.cells_x - 1);
      const int cy = std::clamp(static_cast<int>(std::floor(q.y())), 0, c.cells_y - 1);
      return static_cast<size_t>(cy) * c.cells_x + cx;
    };
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) ++start[cell_of(CanvasPosition(x, y)) + 1];
    for (size_t k = 0; k < cells; ++k) start[k + 1] += start[k];
    std::vector<int32_t> fill(start.begin(), start.end() - 1);
    const double scale = static_cast<double>(canvas_.ss) * kSubpixelOne;
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const Eigen::Vector2d q = CanvasPosition(x, y);
        const int32_t k = fill[cell_of(q)]++;
        c.pixel[k] = y * w + x;
        c.position[k] = {static_cast<int32_t>(std::lround(q.x() * scale)),
                         static_cast<int32_t>(std::lround(q.y() * scale))};
      }
    c.model = camera_.model;
    c.width = camera_.width;
    c.height = camera_.height;
    c.params = camera_.params;
    c.ss = canvas_.ss;
  }

  // Serial over triangles in index order: both z-buffers see the same sequence of writes
  // whatever the thread count.
  void Rasterise() {
    depth_.sw = canvas_.sw;
    depth_.sh = canvas_.sh;
    depth_.inv_z.assign(static_cast<size_t>(canvas_.sw) * canvas_.sh, 0.0f);
    depth_.id.assign(static_cast<size_t>(canvas_.sw) * canvas_.sh, -1);
    PreparePixelCentres();
    const int32_t count = static_cast<int32_t>(mesh_.triangles.size());
    for (int32_t t = 0; t < count; ++t) {
      const Eigen::Vector3i& tri = mesh_.triangles[t];
      const uint8_t o0 = vertex_outcode_[tri[0]], o1 = vertex_outcode_[tri[1]],
                    o2 = vertex_outcode_[tri[2]];
      if ((o0 & o1 & o2) || ((o0 | o1 | o2) & kInvalidVertex)) continue;  // wholly outside a plane
      const Eigen::Vector3d& p0 = vertex_camera_[tri[0]];
      const Eigen::Vector3d& p1 = vertex_camera_[tri[1]];
      const Eigen::Vector3d& p2 = vertex_camera_[tri[2]];
      if ((o0 | o1 | o2) == 0) {
        ScreenTriangle screen;
        if (!SetUpTriangle(vertex_fixed_[tri[0]], vertex_fixed_[tri[1]], vertex_fixed_[tri[2]],
                           &screen))
          continue;
        // Most triangles of a plant are a sample or less: skip those that hold neither a sample
        // centre nor a pixel centre before any floating-point setup.
        const bool samples = FloorSubpixel(screen.max_x - kSubpixelHalf) >=
                                 CeilSubpixel(screen.min_x - kSubpixelHalf) &&
                             FloorSubpixel(screen.max_y - kSubpixelHalf) >=
                                 CeilSubpixel(screen.min_y - kSubpixelHalf);
        if (!samples && !AnyPixelCentre(screen)) continue;
        InverseDepthPlane plane;
        if (!MakePlane(p0, p1, p2, &plane)) continue;
        const float iz0 = static_cast<float>(1.0 / p0.z()), iz1 = static_cast<float>(1.0 / p1.z()),
                    iz2 = static_cast<float>(1.0 / p2.z());
        plane.lo = std::min({iz0, iz1, iz2});
        plane.hi = std::max({iz0, iz1, iz2});
        if (samples) RasterTriangle(screen, plane, t, &depth_);
        RasterPixelCentres(screen, plane, t, cell_, &centres_);
        continue;
      }
      InverseDepthPlane plane;
      if (!MakePlane(p0, p1, p2, &plane)) continue;
      std::array<Eigen::Vector3d, 12> poly;
      poly[0] = p0;
      poly[1] = p1;
      poly[2] = p2;
      const int n = ClipPolygon(planes_, o0 | o1 | o2, &poly, 3);
      if (n < 3) continue;
      std::array<FixedPoint, 12> fixed;
      float lo = std::numeric_limits<float>::max(), hi = 0;
      for (int k = 0; k < n; ++k) {
        fixed[k] = Project(canvas_, poly[k]);
        const float iz = static_cast<float>(1.0 / poly[k].z());
        lo = std::min(lo, iz);
        hi = std::max(hi, iz);
      }
      plane.lo = lo;
      plane.hi = hi;
      for (int k = 1; k + 1 < n; ++k) {
        ScreenTriangle screen;
        if (!SetUpTriangle(fixed[0], fixed[k], fixed[k + 1], &screen)) continue;
        RasterTriangle(screen, plane, t, &depth_);
        RasterPixelCentres(screen, plane, t, cell_, &centres_);
      }
    }
  }

  bool AnyPixelCentre(const ScreenTriangle& t) const {
    int64_t cx0 = 0, cx1 = 0, cy0 = 0, cy1 = 0;
    if (!CellRange(t, cell_, centres_, &cx0, &cx1, &cy0, &cy1)) return false;
    for (int64_t cy = cy0; cy <= cy1; ++cy) {
      const size_t row = static_cast<size_t>(cy) * centres_.cells_x;
      if (centres_.cell_start[row + cx1 + 1] > centres_.cell_start[row + cx0]) return true;
    }
    return false;
  }

  bool MakePlane(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1, const Eigen::Vector3d& p2,
                 InverseDepthPlane* plane) const {
    // Plane n.p = d; along the ray z (x_n, y_n, 1): 1/z = n.(x_n, y_n, 1) / d.
    const Eigen::Vector3d n = (p1 - p0).cross(p2 - p0);
    const double d = n.dot(p0);
    if (d == 0 || !std::isfinite(d)) return false;  // seen edge-on through the camera centre
    plane->a = n.x() / (canvas_.sfx * d);
    plane->b = n.y() / (canvas_.sfy * d);
    plane->c = (n.z() - n.x() * canvas_.scx / canvas_.sfx - n.y() * canvas_.scy / canvas_.sfy) / d;
    return true;
  }

  RayHit Hit(int32_t id, const Eigen::Vector3d& ray) const {
    const Eigen::Vector3i& tri = mesh_.triangles[id];
    return IntersectRay(ray, vertex_camera_[tri[0]], vertex_camera_[tri[1]],
                        vertex_camera_[tri[2]]);
  }

  // Interpolated world normal, turned towards the camera: leaves are seen from both sides, and
  // trusting the normal rather than the winding keeps shading right whatever the winding.
  Eigen::Vector3d FacingNormal(int32_t id, const RayHit& h,
                               const Eigen::Vector3d& view_world) const {
    const Eigen::Vector3i& tri = mesh_.triangles[id];
    Eigen::Vector3d n;
    if (has_normals_) {
      n = h.b0 * mesh_.normals[tri[0]].cast<double>() +
          h.b1 * mesh_.normals[tri[1]].cast<double>() + h.b2 * mesh_.normals[tri[2]].cast<double>();
    }
    if (!has_normals_ || n.squaredNorm() < 1e-20) {
      const Eigen::Vector3d a = mesh_.positions[tri[0]].cast<double>();
      n = (mesh_.positions[tri[1]].cast<double>() - a)
              .cross(mesh_.positions[tri[2]].cast<double>() - a);
      if (n.squaredNorm() == 0) n = -view_world;
    }
    n.normalize();
    if (n.dot(view_world) > 0) n = -n;
    return n;
  }

  Eigen::Vector3f Background(double Y_sample) const {
    // Vertical gradient over the image rows; for a distorted camera the row is the pinhole
    // one, which is close enough for a backdrop.
    const double y_image = camera_.fy() * (Y_sample - canvas_.scy) / canvas_.sfy + camera_.cy();
    const float t = static_cast<float>(std::clamp(y_image / std::max(camera_.height, 1), 0.0, 1.0));
    return settings_.background_top * (1.0f - t) + settings_.background_bottom * t;
  }

  // Where a sample's ray meets its triangle, in float: shading runs for millions of samples per
  // image, and float barycentrics are good to micrometres even on the 60 m triangles of a
  // ground plane.
  struct SurfacePoint {
    float b0, b1, b2;
    Eigen::Vector3f world;
    Eigen::Vector2f uv;
  };

  SurfacePoint Interpolate(int32_t id, const Eigen::Vector3f& ray) const {
    const Eigen::Vector3i& tri = mesh_.triangles[id];
    const Eigen::Vector3f& c0 = vertex_camera_f_[tri[0]];
    const Eigen::Vector3f e1 = vertex_camera_f_[tri[1]] - c0, e2 = vertex_camera_f_[tri[2]] - c0;
    const Eigen::Vector3f p = ray.cross(e2);
    const float det = e1.dot(p);
    float b1 = 1.0f / 3, b2 = 1.0f / 3;
    if (det != 0) {
      const float inv = 1.0f / det;
      const Eigen::Vector3f q = c0.cross(e1);  // (-c0) x e1, negated with the sign below
      b1 = -c0.dot(p) * inv;
      b2 = -ray.dot(q) * inv;
    }
    // Clamp into the triangle: samples on an edge must not extrapolate normals or texture.
    b1 = std::clamp(b1, 0.0f, 1.0f);
    b2 = std::clamp(b2, 0.0f, 1.0f - b1);
    SurfacePoint sp;
    sp.b0 = 1.0f - b1 - b2;
    sp.b1 = b1;
    sp.b2 = b2;
    sp.world = sp.b0 * mesh_.positions[tri[0]] + b1 * mesh_.positions[tri[1]] +
               b2 * mesh_.positions[tri[2]];
    sp.uv = has_uvs_ ? Eigen::Vector2f(sp.b0 * mesh_.uvs[tri[0]] + b1 * mesh_.uvs[tri[1]] +
                                       b2 * mesh_.uvs[tri[2]])
                     : Eigen::Vector2f::Zero();
    return sp;
  }

  // Light reaching the eye per unit albedo (diffuse) and independent of it (specular).
  struct Lighting {
    float diffuse, specular;
  };

  Lighting Shade(int32_t id, const SurfacePoint& sp) const {
    const Eigen::Vector3i& tri = mesh_.triangles[id];
    Eigen::Vector3f view = sp.world - camera_centre_f_;  // camera -> surface
    const float distance = view.norm();
    if (distance > 0) view /= distance;
    Eigen::Vector3f n = Eigen::Vector3f::Zero();
    if (has_normals_)
      n = sp.b0 * mesh_.normals[tri[0]] + sp.b1 * mesh_.normals[tri[1]] +
          sp.b2 * mesh_.normals[tri[2]];
    float n_norm = n.norm();
    if (!(n_norm > 1e-12f)) {
      n = (mesh_.positions[tri[1]] - mesh_.positions[tri[0]])
              .cross(mesh_.positions[tri[2]] - mesh_.positions[tri[0]]);
      n_norm = n.norm();
      if (!(n_norm > 0)) {
        n = -view;
        n_norm = 1;
      }
    }
    n /= n_norm;
    if (n.dot(view) > 0) n = -n;  // two-sided, as FacingNormal

    const Light& light = settings_.light;
    Eigen::Vector3f to_light = light_direction_f_;
    float irradiance = light.intensity;
    if (light.point_light) {
      to_light = light.position - sp.world;
      const float d2 = to_light.squaredNorm();
      if (d2 > 0) {
        to_light /= std::sqrt(d2);
        irradiance = light.intensity * light.reference_distance * light.reference_distance / d2;
      }
    }
    const float n_dot_l = n.dot(to_light);
    Lighting out{light.ambient, 0.0f};
    if (n_dot_l > 0) {
      out.diffuse += irradiance * n_dot_l;
      const Eigen::Vector3f half = to_light - view;
      const float half_norm = half.norm();
      if (half_norm > 0) {
        float h = std::max(0.0f, n.dot(half) / half_norm);
        for (int k = 0; k < kShininessSquarings; ++k) h *= h;
        out.specular = Specularity(mesh_.triangle_material[id]) * irradiance * h;
      }
    }
    return out;
  }

  // Shades every sample and box-filters each ss x ss block into one canvas pixel. Rows are
  // independent and each pixel's sum runs in a fixed order, so the thread count cannot change
  // a bit of the result.
  void ShadeCanvas() {
    const int w = canvas_.width, h = canvas_.height, ss = canvas_.ss;
    color_.assign(static_cast<size_t>(w) * h, Eigen::Vector3f::Zero());
    std::vector<uint8_t>& needed = needed_;
    needed.clear();
    if (!map_.ray.empty()) {
      // Only canvas pixels a bilinear lookup will read: barrel distortion leaves much of the
      // canvas' bounding box unused.
      needed.assign(static_cast<size_t>(w) * h, 0);
      for (const Eigen::Vector2d& r : map_.ray) {
        const double qx = camera_.fx() * r.x() + canvas_.cx - 0.5,
                     qy = camera_.fy() * r.y() + canvas_.cy - 0.5;
        const int x0 = std::clamp(static_cast<int>(std::floor(qx)), 0, w - 1);
        const int y0 = std::clamp(static_cast<int>(std::floor(qy)), 0, h - 1);
        const int x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
        needed[static_cast<size_t>(y0) * w + x0] = needed[static_cast<size_t>(y0) * w + x1] = 1;
        needed[static_cast<size_t>(y1) * w + x0] = needed[static_cast<size_t>(y1) * w + x1] = 1;
      }
    }
    const float inv_count = 1.0f / static_cast<float>(ss * ss);
    const float inv_sfx = static_cast<float>(1.0 / canvas_.sfx);
#pragma omp parallel for schedule(dynamic, 4)
    for (int y = 0; y < h; ++y) {
      std::array<Eigen::Vector3f, 8> background;
      std::array<float, 8> ray_y;
      for (int sy = 0; sy < ss; ++sy) {
        const double Y = y * ss + sy + 0.5;
        background[sy] = Background(Y);
        ray_y[sy] = static_cast<float>((Y - canvas_.scy) / canvas_.sfy);
      }
      for (int x = 0; x < w; ++x) {
        const size_t pixel = static_cast<size_t>(y) * w + x;
        if (!needed.empty() && !needed[pixel]) continue;
        Eigen::Vector3f sum = Eigen::Vector3f::Zero();
        // Lighting varies little within a pixel: it is computed at the first sample of each
        // triangle in the pixel and reused for its other samples; texture is per sample.
        int32_t lit_id = -1;
        Lighting lit{0, 0};
        for (int sy = 0; sy < ss; ++sy) {
          const int32_t* ids = &depth_.id[static_cast<size_t>(y * ss + sy) * canvas_.sw];
          for (int sx = 0; sx < ss; ++sx) {
            const int i = x * ss + sx;
            const int32_t id = ids[i];
            if (id < 0) {
              sum += background[sy];
              continue;
            }
            const float ray_x = static_cast<float>(i + 0.5 - canvas_.scx) * inv_sfx;
            const SurfacePoint sp = Interpolate(id, Eigen::Vector3f(ray_x, ray_y[sy], 1.0f));
            if (id != lit_id) {
              lit = Shade(id, sp);
              lit_id = id;
            }
            const Eigen::Vector3f albedo =
                Albedo(mesh_.triangle_material[id], sp.uv, sp.world, settings_.appearance);
            sum += albedo * lit.diffuse + Eigen::Vector3f::Constant(lit.specular);
          }
        }
        color_[pixel] = sum * inv_count;
      }
    }
  }

  // Depth, label, phytomer, normal and incidence are the ground truth at the pixel centre: the
  // triangle the pixel-centre raster found there (PixelCentres), intersected with the pixel's
  // exact ray. So depth and label always come from the same triangle, and a plane renders at
  // its analytic depth at every pixel.
  void Geometry(const Eigen::Vector2d& ray_xy, int x, int y, RenderResult* out) const {
    const size_t p = static_cast<size_t>(y) * camera_.width + x;
    const int32_t id = centres_.id[p];
    if (id < 0) {
      out->depth.at<float>(y, x) = 0;
      out->label.at<uint8_t>(y, x) = 0;
      out->phytomer.at<int32_t>(y, x) = 0;
      out->normal.at<cv::Vec3f>(y, x) = cv::Vec3f(0, 0, 0);
      out->incidence.at<float>(y, x) = 0;
      return;
    }
    const Eigen::Vector3d ray(ray_xy.x(), ray_xy.y(), 1.0);
    RayHit hit = Hit(id, ray);
    if (!hit.ok) hit.z = 1.0 / centres_.inv_z[p];  // seen exactly edge-on
    const double z = hit.z;
    ClampBarycentrics(&hit);
    Eigen::Vector3d view = world_from_camera_r_ * ray;
    view.normalize();
    const Eigen::Vector3d n = FacingNormal(id, hit, view);
    out->depth.at<float>(y, x) = static_cast<float>(z);
    out->label.at<uint8_t>(y, x) = LabelValue(mesh_.triangle_label[id]);
    out->phytomer.at<int32_t>(y, x) = mesh_.triangle_phytomer[id];
    out->normal.at<cv::Vec3f>(y, x) =
        cv::Vec3f(static_cast<float>(n.x()), static_cast<float>(n.y()), static_cast<float>(n.z()));
    out->incidence.at<float>(y, x) = static_cast<float>(-n.dot(view));
  }

  Eigen::Vector3f BilinearColor(double qx, double qy) const {
    const int w = canvas_.width, h = canvas_.height;
    const double fx = qx - 0.5, fy = qy - 0.5;  // canvas pixel centres at i + 0.5
    const double x0f = std::floor(fx), y0f = std::floor(fy);
    const float tx = static_cast<float>(fx - x0f), ty = static_cast<float>(fy - y0f);
    const int x0 = std::clamp(static_cast<int>(x0f), 0, w - 1),
              y0 = std::clamp(static_cast<int>(y0f), 0, h - 1);
    const int x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
    const auto at = [&](int xx, int yy) { return color_[static_cast<size_t>(yy) * w + xx]; };
    return (at(x0, y0) * (1 - tx) + at(x1, y0) * tx) * (1 - ty) +
           (at(x0, y1) * (1 - tx) + at(x1, y1) * tx) * ty;
  }

  RenderResult Resample() const {
    const int w = camera_.width, h = camera_.height;
    RenderResult out;
    // Not zero-filled: every pixel of every output is written below, and a second pass over
    // 45 MB of fresh pages costs time.
    out.color = cv::Mat(h, w, CV_32FC3);
    out.depth = cv::Mat(h, w, CV_32F);
    out.label = cv::Mat(h, w, CV_8U);
    out.phytomer = cv::Mat(h, w, CV_32S);
    out.normal = cv::Mat(h, w, CV_32FC3);
    out.incidence = cv::Mat(h, w, CV_32F);
    const double fx = camera_.fx(), fy = camera_.fy(), cx = camera_.cx(), cy = camera_.cy();
    const bool distorted = !map_.ray.empty();
#pragma omp parallel for schedule(dynamic, 8)
    for (int y = 0; y < h; ++y) {
      cv::Vec3f* color_row = out.color.ptr<cv::Vec3f>(y);
      for (int x = 0; x < w; ++x) {
        Eigen::Vector2d ray;
        Eigen::Vector3f color;
        if (distorted) {
          ray = map_.ray[static_cast<size_t>(y) * w + x];
          color = BilinearColor(fx * ray.x() + canvas_.cx, fy * ray.y() + canvas_.cy);
        } else {
          ray = Eigen::Vector2d((x + 0.5 - cx) / fx, (y + 0.5 - cy) / fy);
          color = color_[static_cast<size_t>(y) * canvas_.width + x];  // the canvas is the image
        }
        color_row[x] = cv::Vec3f(color.x(), color.y(), color.z());
        Geometry(ray, x, y, &out);
      }
    }
    return out;
  }

  const Mesh& mesh_;
  const CameraIntrinsics& camera_;
  const RenderSettings& settings_;
  Eigen::Matrix3d camera_from_world_r_, world_from_camera_r_;
  Eigen::Vector3d camera_from_world_t_, camera_centre_;
  Eigen::Vector3d light_direction_;
  Eigen::Vector3f light_direction_f_, camera_centre_f_;
  bool has_normals_ = false, has_uvs_ = false;

  Canvas canvas_;
  ClipPlanes planes_{};
  PixelMap& map_;  // empty for pinhole models
  std::vector<Eigen::Vector3d>& vertex_camera_;
  std::vector<Eigen::Vector3f>& vertex_camera_f_;  // for shading
  std::vector<FixedPoint>& vertex_fixed_;
  std::vector<uint8_t>& vertex_outcode_;
  DepthBuffer& depth_;
  PixelCentres& centres_;
  CellSize cell_{};
  std::vector<Eigen::Vector3f>& color_;  // canvas pixels, box-filtered
  std::vector<uint8_t>& needed_;         // canvas pixels the output reads (distorted models)
};

}  // namespace

RenderResult Render(const Mesh& mesh, const CameraIntrinsics& camera,
                    const Eigen::Matrix4d& world_from_camera, const RenderSettings& settings) {
  if (camera.width <= 0 || camera.height <= 0) return RenderResult{};
  // Bad intrinsics or an inconsistent mesh would otherwise fail inside a parallel region
  // (std::terminate) or read out of bounds; both are the caller's bug.
  if (static_cast<int>(camera.params.size()) != CameraModelParamCount(camera.model))
    throw InternalError(std::string("Render: camera model ") + CameraModelName(camera.model) +
                        " needs " + std::to_string(CameraModelParamCount(camera.model)) +
                        " params, got " + std::to_string(camera.params.size()));
  if (!(camera.fx() > 0) || !(camera.fy() > 0) || !std::isfinite(camera.fx()) ||
      !std::isfinite(camera.fy()))
    throw InternalError("Render: camera focal lengths must be positive and finite");
  const size_t triangles = mesh.triangles.size();
  if (mesh.triangle_label.size() != triangles || mesh.triangle_phytomer.size() != triangles ||
      mesh.triangle_material.size() != triangles)
    throw InternalError("Render: mesh has " + std::to_string(triangles) +
                        " triangles but a different number of labels, phytomers or materials");
  const int vertices = static_cast<int>(mesh.positions.size());
  for (const Eigen::Vector3i& t : mesh.triangles)
    if (t.minCoeff() < 0 || t.maxCoeff() >= vertices)
      throw InternalError("Render: triangle index out of range (" + std::to_string(vertices) +
                          " vertices)");
  thread_local Scratch scratch;
  return Renderer(mesh, camera, world_from_camera, settings, &scratch).Run();
}

}  // namespace phenopod::sim
