// Tests of the CPU renderer (render.h), meshes (mesh.h) and procedural appearance
// (appearance.h): known answers from ray-plane and ray-box intersections, projection
// consistency with core/camera_model.h, near-plane clipping, and determinism.

#include "phenopod/simulate/render.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "phenopod/core/camera_model.h"
#include "phenopod/core/error.h"
#include "phenopod/simulate/appearance.h"
#include "phenopod/simulate/mesh.h"

namespace phenopod::sim {
namespace {

// Depth at a pixel is the plane of the visible triangle along the pixel's exact ray; what is
// left is float storage of vertices (~1e-7 relative) and the camera transform.
constexpr double kDepthRelativeTolerance = 1e-5;
// A sampled surface point counts as visible when the rendered depth at its pixel is this close
// (metres) plus what the surface's slope adds over the up to ~0.71 px between the point and
// the pixel centre, where the rendered depth is taken.
constexpr double kVisibleDepthTolerance = 0.001;
constexpr double kPointToCentrePixels = 0.75;
// Slopes beyond this (cosine of the incidence) are too steep to tell visible from hidden.
constexpr double kMinVisibleIncidence = 0.2;
// Pixels whose ray passes this close to a silhouette or face edge may show either side (the
// label comes from the triangles at the supersamples around the pixel centre, and a ray
// between samples that misses them all is background).
constexpr double kEdgeMarginPixels = 1.5;

CameraIntrinsics Pinhole(int width, int height, double f) {
  return CameraIntrinsics{
      CameraModel::kPinhole, width, height, {f, f * 1.01, width / 2.0 + 0.3, height / 2.0 - 0.2}};
}

// Moderate barrel distortion, like the pod's lenses, plus a little decentering.
CameraIntrinsics OpenCv(int width, int height, double f) {
  return CameraIntrinsics{
      CameraModel::kOpenCV,
      width,
      height,
      {f, f * 1.01, width / 2.0 + 0.3, height / 2.0 - 0.2, -0.12, 0.03, 0.001, -0.0005}};
}

// world_from_camera of a camera at `eye` looking at `target`, image up towards `up`.
Eigen::Matrix4d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                       const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ()) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(up).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 1>(0, 0) = x;
  m.block<3, 1>(0, 1) = y;
  m.block<3, 1>(0, 2) = z;
  m.block<3, 1>(0, 3) = eye;
  return m;
}

// A rectangle centred at `centre` spanned by unit vectors u, v (half sizes hu, hv), as a grid of
// n x n vertices.
void AddRectangle(Mesh* mesh, const Eigen::Vector3d& centre, const Eigen::Vector3d& u,
                  const Eigen::Vector3d& v, double hu, double hv, int n, Label label,
                  Material material) {
  const int first = static_cast<int>(mesh->vertex_count());
  const Eigen::Vector3f normal = u.cross(v).normalized().cast<float>();
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < n; ++c) {
      const double a = -hu + 2 * hu * c / (n - 1), b = -hv + 2 * hv * r / (n - 1);
      mesh->AddVertex((centre + a * u + b * v).cast<float>(), normal,
                      Eigen::Vector2f(static_cast<float>(a), static_cast<float>(b)));
    }
  }
  mesh->AddGrid(first, n, n, label, 0, material);
}

void AddBox(Mesh* mesh, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, Label label,
            int32_t phytomer, Material material) {
  const Eigen::Vector3d c = (lo + hi) / 2, h = (hi - lo) / 2;
  for (int axis = 0; axis < 3; ++axis) {
    for (int sign = -1; sign <= 1; sign += 2) {
      Eigen::Vector3d n = Eigen::Vector3d::Zero();
      n[axis] = sign;
      const Eigen::Vector3d u = Eigen::Vector3d::Unit((axis + 1) % 3) * sign;
      const Eigen::Vector3d v = n.cross(u);
      const int first = static_cast<int>(mesh->vertex_count());
      for (int r = 0; r < 2; ++r)
        for (int k = 0; k < 2; ++k) {
          const Eigen::Vector3d p = c + n.cwiseProduct(h) +
                                    (2 * k - 1) * u.cwiseAbs().cwiseProduct(h).norm() * u +
                                    (2 * r - 1) * v.cwiseAbs().cwiseProduct(h).norm() * v;
          mesh->AddVertex(p.cast<float>(), n.cast<float>(),
                          Eigen::Vector2f(static_cast<float>(k), static_cast<float>(r)));
        }
      mesh->AddGrid(first, 2, 2, label, phytomer, material);
    }
  }
}

// UV sphere: rows from pole to pole, columns around, wrapped.
void AddSphere(Mesh* mesh, const Eigen::Vector3d& centre, double radius, Label label,
               int32_t phytomer, Material material) {
  constexpr int kRows = 40, kCols = 60;
  const int first = static_cast<int>(mesh->vertex_count());
  for (int r = 0; r < kRows; ++r) {
    const double theta = M_PI * (r + 0.5) / kRows;  // avoids degenerate pole rows
    for (int c = 0; c < kCols; ++c) {
      const double phi = 2 * M_PI * c / kCols;
      const Eigen::Vector3d n(std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi),
                              -std::cos(theta));
      mesh->AddVertex(
          (centre + radius * n).cast<float>(), n.cast<float>(),
          Eigen::Vector2f(static_cast<float>(radius * theta), static_cast<float>(radius * phi)));
    }
  }
  mesh->AddGrid(first, kRows, kCols, label, phytomer, material, /*wrap_cols=*/true);
}

Eigen::Vector3d CameraRay(const CameraIntrinsics& camera, int x, int y) {
  return PixelToRay(camera, Eigen::Vector2d(x + 0.5, y + 0.5));
}

// Checks a planar rectangle's render against ray-plane intersection at every pixel.
void ExpectPlaneDepth(const CameraIntrinsics& camera, const Eigen::Matrix4d& world_from_camera,
                      const Eigen::Vector3d& centre, const Eigen::Vector3d& u,
                      const Eigen::Vector3d& v, double half) {
  Mesh mesh;
  AddRectangle(&mesh, centre, u, v, half, half, 21, Label::kLeaf, Material::kLeaf);
  const RenderResult result = Render(mesh, camera, world_from_camera, RenderSettings{});
  ASSERT_EQ(result.depth.rows, camera.height);
  ASSERT_EQ(result.depth.cols, camera.width);
  const Eigen::Matrix3d R = world_from_camera.topLeftCorner<3, 3>();
  const Eigen::Vector3d eye = world_from_camera.topRightCorner<3, 1>();
  const Eigen::Vector3d n = u.cross(v);
  const double f = camera.fx();
  int covered = 0, checked = 0;
  for (int y = 0; y < camera.height; ++y) {
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector3d ray_c = CameraRay(camera, x, y);
      const Eigen::Vector3d ray_w = R * ray_c;
      const double t = n.dot(centre - eye) / n.dot(ray_w);  // ray_c.z == 1: t is camera z
      const Eigen::Vector3d hit = eye + t * ray_w;
      const double a = u.dot(hit - centre), b = v.dot(hit - centre);
      // Edge margin in metres at this range, from the margin in pixels.
      const double margin = kEdgeMarginPixels * t / f * 2;
      const bool inside = t > 0 && std::abs(a) < half - margin && std::abs(b) < half - margin;
      const bool outside = t <= 0 || std::abs(a) > half + margin || std::abs(b) > half + margin;
      const float depth = result.depth.at<float>(y, x);
      const uint8_t label = result.label.at<uint8_t>(y, x);
      if (inside) {
        ++checked;
        ASSERT_EQ(label, LabelValue(Label::kLeaf)) << "pixel " << x << "," << y;
        ASSERT_NEAR(depth, t, kDepthRelativeTolerance * t) << "pixel " << x << "," << y;
      } else if (outside) {
        ASSERT_EQ(label, 0) << "pixel " << x << "," << y;
        ASSERT_EQ(depth, 0.0f) << "pixel " << x << "," << y;
      }
      if (label != 0) {
        ++covered;
        // Every covered pixel, edges included, lies on the plane.
        ASSERT_NEAR(depth, t, kDepthRelativeTolerance * t) << "pixel " << x << "," << y;
      }
    }
  }
  EXPECT_GT(checked, camera.width * camera.height / 10);
  EXPECT_GE(covered, checked);
}

TEST(RenderPlane, FrontoParallelPinhole) {
  const CameraIntrinsics camera = Pinhole(160, 120, 150);
  const Eigen::Matrix4d pose = LookAt({0, 0, 0.5}, {0, 1, 0.5});
  ExpectPlaneDepth(camera, pose, {0.05, 1.0, 0.5}, Eigen::Vector3d::UnitX(),
                   Eigen::Vector3d::UnitZ(), 0.3);
}

TEST(RenderPlane, TiltedPinhole) {
  const CameraIntrinsics camera = Pinhole(160, 120, 150);
  const Eigen::Matrix4d pose = LookAt({0, 0, 0.5}, {0.1, 1, 0.4});
  const Eigen::Vector3d u = Eigen::Vector3d(1, 0.5, 0).normalized();
  const Eigen::Vector3d v = Eigen::Vector3d(0, 0.8, 1).normalized();
  ExpectPlaneDepth(camera, pose, {0.0, 1.0, 0.5}, u, (v - v.dot(u) * u).normalized(), 0.35);
}

TEST(RenderPlane, FrontoParallelOpenCv) {
  const CameraIntrinsics camera = OpenCv(200, 150, 170);
  const Eigen::Matrix4d pose = LookAt({0, 0, 0.5}, {0, 1, 0.5});
  ExpectPlaneDepth(camera, pose, {0.0, 1.0, 0.5}, Eigen::Vector3d::UnitX(),
                   Eigen::Vector3d::UnitZ(), 0.4);
}

TEST(RenderPlane, TiltedOpenCv) {
  const CameraIntrinsics camera = OpenCv(200, 150, 170);
  const Eigen::Matrix4d pose = LookAt({0, 0, 0.5}, {-0.1, 1, 0.55});
  const Eigen::Vector3d u = Eigen::Vector3d(1, -0.6, 0).normalized();
  const Eigen::Vector3d v = Eigen::Vector3d(0, 1, 1.2).normalized();
  ExpectPlaneDepth(camera, pose, {0.0, 1.1, 0.5}, u, (v - v.dot(u) * u).normalized(), 0.45);
}

TEST(RenderPlane, SupersampleOneAndThree) {
  for (int ss : {1, 3}) {
    SCOPED_TRACE(ss);
    const CameraIntrinsics camera = OpenCv(120, 90, 100);
    Mesh mesh;
    AddRectangle(&mesh, {0, 1, 0.5}, Eigen::Vector3d::UnitX(),
                 Eigen::Vector3d(0, 0.5, 1).normalized(), 1.5, 1.5, 5, Label::kStem,
                 Material::kStem);
    RenderSettings settings;
    settings.supersample = ss;
    const Eigen::Matrix4d pose = LookAt({0, 0, 0.5}, {0, 1, 0.5});
    const RenderResult result = Render(mesh, camera, pose, settings);
    const Eigen::Vector3d n =
        Eigen::Vector3d::UnitX().cross(Eigen::Vector3d(0, 0.5, 1).normalized());
    for (int y = 0; y < camera.height; ++y)
      for (int x = 0; x < camera.width; ++x) {
        const Eigen::Vector3d ray_w = pose.topLeftCorner<3, 3>() * CameraRay(camera, x, y);
        const double t = n.dot(Eigen::Vector3d(0, 1, 0)) / n.dot(ray_w);
        ASSERT_EQ(result.label.at<uint8_t>(y, x), LabelValue(Label::kStem));
        ASSERT_NEAR(result.depth.at<float>(y, x), t, kDepthRelativeTolerance * t);
      }
  }
}

// A grid whose vertices project exactly onto pixel centres, so that horizontal, vertical and
// diagonal edges run through sample centres: only the top-left rule decides those samples, and
// every one of them must be drawn by exactly one triangle (a hole shows as background).
TEST(RenderRaster, SharedEdgesThroughSampleCentresLeaveNoHoles) {
  const CameraIntrinsics camera{CameraModel::kPinhole, 64, 64, {100, 100, 32, 32}};
  constexpr int kFirst = 8, kLast = 56;  // pixel columns/rows of the grid's corners
  Mesh mesh;
  const int n = kLast - kFirst + 1;
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < n; ++c) {
      // Pixel centre (x + 0.5) at depth 1 in the camera frame (camera at the origin looking +z).
      const float x = static_cast<float>((kFirst + c + 0.5 - 32) / 100.0);
      const float y = static_cast<float>((kFirst + r + 0.5 - 32) / 100.0);
      mesh.AddVertex(Eigen::Vector3f(x, y, 1.0f), Eigen::Vector3f(0, 0, -1), Eigen::Vector2f(x, y));
    }
  mesh.AddGrid(0, n, n, Label::kLeaf, 0, Material::kLeaf);
  RenderSettings settings;
  settings.supersample = 1;
  const RenderResult result = Render(mesh, camera, Eigen::Matrix4d::Identity(), settings);
  for (int y = kFirst + 1; y < kLast; ++y)
    for (int x = kFirst + 1; x < kLast; ++x) {
      ASSERT_EQ(result.label.at<uint8_t>(y, x), LabelValue(Label::kLeaf)) << x << "," << y;
      ASSERT_NEAR(result.depth.at<float>(y, x), 1.0, kDepthRelativeTolerance);
      // With one sample per pixel the colour is that sample's: a sample no triangle drew would
      // show the grey-blue background (blue above green) instead of the leaf.
      const cv::Vec3f c = result.color.at<cv::Vec3f>(y, x);
      ASSERT_GT(c[1], c[2]) << x << "," << y;
    }
}

// Nearest hit along a camera-frame ray (x, y, 1) by brute force over all triangles; 0 if none.
double BruteForceDepth(const Mesh& mesh, const Eigen::Matrix4d& camera_from_world,
                       const Eigen::Vector3d& ray, Label* label) {
  double best = 0;
  for (size_t t = 0; t < mesh.triangle_count(); ++t) {
    Eigen::Vector3d v[3];
    for (int k = 0; k < 3; ++k)
      v[k] = (camera_from_world * mesh.positions[mesh.triangles[t][k]].cast<double>().homogeneous())
                 .head<3>();
    const Eigen::Vector3d e1 = v[1] - v[0], e2 = v[2] - v[0], p = ray.cross(e2);
    const double det = e1.dot(p);
    if (det == 0) continue;
    const double b1 = (-v[0]).dot(p) / det;
    if (b1 < 0 || b1 > 1) continue;
    const Eigen::Vector3d q = (-v[0]).cross(e1);
    const double b2 = ray.dot(q) / det, z = e2.dot(q) / det;
    if (b2 >= 0 && b1 + b2 <= 1 && z > 0 && (best == 0 || z < best)) {
      best = z;
      *label = mesh.triangle_label[t];
    }
  }
  return best;
}

// Depth and label are ground truth at pixel centres even where triangles are about a pixel
// wide, under distortion, at any supersampling: compared with brute-force ray casting.
TEST(RenderProjection, PixelCentresMatchBruteForceRayCast) {
  Mesh mesh;
  AddSphere(&mesh, {0.0, 0.5, 0.5}, 0.05, Label::kLeaf, 1, Material::kLeaf);
  AddSphere(&mesh, {0.04, 0.6, 0.52}, 0.05, Label::kStem, 2, Material::kStem);
  const CameraIntrinsics camera = OpenCv(160, 120, 220);  // triangles of 1-2 pixels
  const Eigen::Matrix4d pose = LookAt({0.02, 0.0, 0.5}, {0.02, 0.55, 0.5});
  const Eigen::Matrix4d camera_from_world = pose.inverse();
  // Fixed-point vertices (1/256 sample) may move an edge across a pixel centre that lies
  // within ~1/500 of a sample of it: a handful of pixels along the edges.
  constexpr double kMaxMismatchFraction = 0.005;
  for (int ss : {1, 2}) {
    SCOPED_TRACE(ss);
    RenderSettings settings;
    settings.supersample = ss;
    const RenderResult result = Render(mesh, camera, pose, settings);
    int checked = 0, mismatches = 0, hits = 0;
    for (int y = 40; y < 80; ++y)
      for (int x = 55; x < 105; ++x) {
        Label label = Label::kUnlabeled;
        const double z = BruteForceDepth(mesh, camera_from_world, CameraRay(camera, x, y), &label);
        ++checked;
        hits += z > 0;
        const bool same = result.label.at<uint8_t>(y, x) == LabelValue(label) &&
                          std::abs(result.depth.at<float>(y, x) - z) <= kDepthRelativeTolerance * z;
        mismatches += !same;
      }
    EXPECT_GT(hits, checked / 2);
    EXPECT_LE(mismatches, kMaxMismatchFraction * checked) << mismatches << " of " << checked;
  }
}

// Random points on the triangles, projected with the camera model: where the render shows the
// point's own depth, it must show its triangle's label too.
TEST(RenderProjection, VisiblePointsCarryTheirLabel) {
  Mesh mesh;
  AddSphere(&mesh, {0.0, 1.0, 0.5}, 0.12, Label::kLeaf, 1, Material::kLeaf);
  AddSphere(&mesh, {0.25, 1.3, 0.45}, 0.15, Label::kStem, 2, Material::kStem);
  AddBox(&mesh, {-0.35, 1.2, 0.3}, {-0.1, 1.5, 0.7}, Label::kStructure, 0, Material::kPot);
  AddBox(&mesh, {-0.05, 1.6, 0.2}, {0.2, 1.8, 0.9}, Label::kWeed, 3, Material::kBench);
  const CameraIntrinsics camera = OpenCv(480, 360, 420);
  const Eigen::Matrix4d world_from_camera = LookAt({0.1, 0.0, 0.8}, {0.0, 1.3, 0.5});
  const RenderResult result = Render(mesh, camera, world_from_camera, RenderSettings{});
  const Eigen::Matrix4d camera_from_world = world_from_camera.inverse();

  std::mt19937 rng(12345);
  const auto uniform = [&rng]() { return (rng() >> 8) * (1.0 / 16777216.0); };
  int projected = 0, visible = 0;
  for (size_t t = 0; t < mesh.triangle_count(); ++t) {
    for (int k = 0; k < 3; ++k) {
      double a = uniform(), b = uniform();
      if (a + b > 1) {
        a = 1 - a;
        b = 1 - b;
      }
      const Eigen::Vector3i& tri = mesh.triangles[t];
      const Eigen::Vector3d p = (1 - a - b) * mesh.positions[tri[0]].cast<double>() +
                                a * mesh.positions[tri[1]].cast<double>() +
                                b * mesh.positions[tri[2]].cast<double>();
      const Eigen::Vector3d q = (camera_from_world * p.homogeneous()).head<3>();
      Eigen::Vector2d pixel;
      if (!ProjectToPixel(camera, q, &pixel)) continue;
      const int x = static_cast<int>(std::floor(pixel.x())),
                y = static_cast<int>(std::floor(pixel.y()));
      if (x < 0 || y < 0 || x >= camera.width || y >= camera.height) continue;
      ++projected;
      const double cos_incidence =
          std::max<double>(result.incidence.at<float>(y, x), kMinVisibleIncidence);
      const double slope = std::sqrt(1 - cos_incidence * cos_incidence) / cos_incidence;
      const double tolerance =
          kVisibleDepthTolerance + kPointToCentrePixels * q.z() / camera.fx() * slope;
      if (std::abs(result.depth.at<float>(y, x) - q.z()) > tolerance) continue;
      ++visible;
      ASSERT_EQ(result.label.at<uint8_t>(y, x), LabelValue(mesh.triangle_label[t]))
          << "triangle " << t << " pixel " << x << "," << y;
      ASSERT_EQ(result.phytomer.at<int32_t>(y, x), mesh.triangle_phytomer[t]);
    }
  }
  ASSERT_GT(projected, 1000);
  // Closed convex solids show about half their surface; occlusion between them hides more.
  EXPECT_GT(visible, projected * 3 / 10) << visible << " of " << projected;
}

// A ground plane of two huge triangles with vertices behind the camera: clipping must leave
// every downward pixel seeing the ground at its analytic depth.
TEST(RenderClipping, GroundPlaneBehindCamera) {
  for (const CameraIntrinsics& camera : {Pinhole(200, 150, 120), OpenCv(200, 150, 120)}) {
    SCOPED_TRACE(static_cast<int>(camera.model));
    Mesh mesh;
    constexpr double kHalf = 50.0;
    AddRectangle(&mesh, {0, 0, 0}, Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY(), kHalf, kHalf,
                 2, Label::kGround, Material::kSoil);
    // Low and pitched down: the near-plane clip cuts the triangles just below the camera.
    const Eigen::Matrix4d pose = LookAt({0.3, -0.2, 0.08}, {0.3, 1.0, -0.3});
    const RenderResult result = Render(mesh, camera, pose, RenderSettings{});
    const Eigen::Matrix3d R = pose.topLeftCorner<3, 3>();
    const Eigen::Vector3d eye = pose.topRightCorner<3, 1>();
    int lower_half = 0;
    for (int y = 0; y < camera.height; ++y)
      for (int x = 0; x < camera.width; ++x) {
        const Eigen::Vector3d ray_w = R * CameraRay(camera, x, y);
        const float depth = result.depth.at<float>(y, x);
        if (ray_w.z() >= 0) {
          ASSERT_EQ(result.label.at<uint8_t>(y, x), 0) << x << "," << y;
          continue;
        }
        const double t = -eye.z() / ray_w.z();
        const Eigen::Vector3d hit = eye + t * ray_w;
        if (std::max(std::abs(hit.x()), std::abs(hit.y())) > 0.8 * kHalf) continue;  // far edge
        if (y >= camera.height / 2) ++lower_half;
        ASSERT_EQ(result.label.at<uint8_t>(y, x), LabelValue(Label::kGround)) << x << "," << y;
        ASSERT_NEAR(depth, t, kDepthRelativeTolerance * t) << x << "," << y;
      }
    EXPECT_EQ(lower_half, camera.width * (camera.height - camera.height / 2));
  }
}

// The near plane cutting the ground inside the view: pixels whose ground point is nearer than
// near_m show nothing, the others the ground at its depth.
TEST(RenderClipping, NearPlaneCutsCloseGround) {
  Mesh mesh;
  AddRectangle(&mesh, {0, 0, 0}, Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY(), 20, 20, 2,
               Label::kGround, Material::kSoil);
  RenderSettings settings;
  settings.near_m = 0.05f;
  const CameraIntrinsics camera = OpenCv(160, 120, 100);
  const Eigen::Matrix4d pose = LookAt({0, 0, 0.03}, {0, 0.5, -0.3});  // 3 cm up, looking down
  const RenderResult result = Render(mesh, camera, pose, settings);
  const Eigen::Matrix3d R = pose.topLeftCorner<3, 3>();
  const Eigen::Vector3d eye = pose.topRightCorner<3, 1>();
  constexpr double kNearMargin = 0.02;  // relative, for pixels next to the cut
  int cut = 0, seen = 0;
  for (int y = 0; y < camera.height; ++y)
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector3d ray_w = R * CameraRay(camera, x, y);
      if (ray_w.z() >= 0) continue;
      const double t = -eye.z() / ray_w.z();
      if (std::abs((eye + t * ray_w).y()) > 15) continue;
      const uint8_t label = result.label.at<uint8_t>(y, x);
      if (t < settings.near_m * (1 - kNearMargin)) {
        ++cut;
        ASSERT_EQ(label, 0) << x << "," << y;
      } else if (t > settings.near_m * (1 + kNearMargin)) {
        ++seen;
        ASSERT_EQ(label, LabelValue(Label::kGround)) << x << "," << y;
        ASSERT_NEAR(result.depth.at<float>(y, x), t, kDepthRelativeTolerance * t) << x << "," << y;
      }
    }
  EXPECT_GT(cut, 100);
  EXPECT_GT(seen, 1000);
}

TEST(RenderClipping, TriangleStraddlingNearPlane) {
  // One big triangle from behind the camera to in front of it, facing the camera.
  Mesh mesh;
  const Eigen::Vector3f n(0, 0, 1);
  const int a = mesh.AddVertex({-2, -1, -0.5f}, n, {0, 0});
  const int b = mesh.AddVertex({2, -1, -0.5f}, n, {0, 0});
  const int c = mesh.AddVertex({0, 3, -0.5f}, n, {0, 0});
  mesh.AddTriangle(a, b, c, Label::kGround, 0, Material::kSoil);
  const CameraIntrinsics camera = Pinhole(64, 48, 40);
  const Eigen::Matrix4d pose = LookAt({0, 0, 0}, {0, 1, -0.5});
  const RenderResult result = Render(mesh, camera, pose, RenderSettings{});
  for (int y = camera.height / 2 + 2; y < camera.height; ++y)
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector3d ray_w = pose.topLeftCorner<3, 3>() * CameraRay(camera, x, y);
      const double t = -0.5 / ray_w.z();
      const Eigen::Vector3d hit = t * ray_w;
      // Inside the triangle (with margin), the ground must show.
      if (hit.y() < -0.9 || hit.y() > 2.5 || std::abs(hit.x()) > 2 - (hit.y() + 1) * 0.5 - 0.1)
        continue;
      ASSERT_EQ(result.label.at<uint8_t>(y, x), LabelValue(Label::kGround)) << x << "," << y;
      ASSERT_NEAR(result.depth.at<float>(y, x), t, kDepthRelativeTolerance * t);
    }
}

// Entry distance of a ray into an axis-aligned box, and the entry face's distance to its
// border, by the slab method; false if missed.
bool RayBox(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, const Eigen::Vector3d& lo,
            const Eigen::Vector3d& hi, double* t_entry, double* edge_distance) {
  double t0 = -1e30, t1 = 1e30;
  int axis = -1;
  for (int k = 0; k < 3; ++k) {
    const double a = (lo[k] - origin[k]) / dir[k], b = (hi[k] - origin[k]) / dir[k];
    const double near = std::min(a, b), far = std::max(a, b);
    if (near > t0) {
      t0 = near;
      axis = k;
    }
    t1 = std::min(t1, far);
  }
  if (t0 > t1 || t0 <= 0) return false;
  *t_entry = t0;
  const Eigen::Vector3d p = origin + t0 * dir;
  double d = 1e30;
  for (int k = 0; k < 3; ++k)
    if (k != axis) d = std::min({d, p[k] - lo[k], hi[k] - p[k]});
  *edge_distance = d;
  return true;
}

TEST(RenderBox, LabelsAndDepthFromRayBox) {
  const Eigen::Vector3d lo(-0.2, 0.8, 0.1), hi(0.15, 1.1, 0.45);
  Mesh mesh;
  AddBox(&mesh, lo, hi, Label::kStructure, 4, Material::kPot);
  for (const CameraIntrinsics& camera : {Pinhole(160, 120, 140), OpenCv(160, 120, 140)}) {
    SCOPED_TRACE(static_cast<int>(camera.model));
    const Eigen::Matrix4d pose = LookAt({0.45, 0.1, 0.7}, {0, 0.95, 0.25});
    const RenderResult result = Render(mesh, camera, pose, RenderSettings{});
    const Eigen::Matrix3d R = pose.topLeftCorner<3, 3>();
    const Eigen::Vector3d eye = pose.topRightCorner<3, 1>();
    const Eigen::Vector3d grow = Eigen::Vector3d::Constant(0.02);
    int hits = 0, misses = 0;
    for (int y = 0; y < camera.height; ++y)
      for (int x = 0; x < camera.width; ++x) {
        const Eigen::Vector3d ray_c = CameraRay(camera, x, y);
        const Eigen::Vector3d ray_w = R * ray_c;  // ray_c.z == 1, so t is camera z
        double t = 0, edge = 0;
        const uint8_t label = result.label.at<uint8_t>(y, x);
        const float depth = result.depth.at<float>(y, x);
        if (RayBox(eye, ray_w, lo, hi, &t, &edge)) {
          if (edge < kEdgeMarginPixels * t / camera.fx() * 2) continue;
          ++hits;
          ASSERT_EQ(label, LabelValue(Label::kStructure)) << x << "," << y;
          ASSERT_EQ(result.phytomer.at<int32_t>(y, x), 4);
          ASSERT_NEAR(depth, t, kDepthRelativeTolerance * t) << x << "," << y;
          const cv::Vec3f n = result.normal.at<cv::Vec3f>(y, x);
          EXPECT_NEAR(cv::norm(n), 1.0, 1e-5);
          EXPECT_GT(result.incidence.at<float>(y, x), 0.0f);
        } else if (!RayBox(eye, ray_w, lo - grow, hi + grow, &t, &edge)) {
          ++misses;
          ASSERT_EQ(label, 0) << x << "," << y;
          ASSERT_EQ(depth, 0.0f);
          ASSERT_EQ(result.incidence.at<float>(y, x), 0.0f);
        }
      }
    EXPECT_GT(hits, 1000);
    EXPECT_GT(misses, 1000);
  }
}

TEST(RenderShading, ColourIsLitAlbedoAndBackgroundGradient) {
  // A fronto-parallel leaf facing the sun: colour ~ albedo * (ambient + intensity * cos).
  Mesh mesh;
  AddRectangle(&mesh, {0, 1, 0.5}, Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitZ(), 0.1, 0.1, 3,
               Label::kLeaf, Material::kLeaf);
  RenderSettings settings;
  settings.light.direction_to_light = Eigen::Vector3f(0, -1, 0);
  const CameraIntrinsics camera = Pinhole(80, 60, 100);
  const RenderResult result = Render(mesh, camera, LookAt({0, 0, 0.5}, {0, 1, 0.5}), settings);
  const cv::Vec3f centre = result.color.at<cv::Vec3f>(30, 40);
  const float scale = settings.light.ambient + settings.light.intensity;
  // Leaf albedo is (0.12, 0.28, 0.07) give or take its few per cent of texture, plus a small
  // specular term; the midrib (uv.y = 0) may brighten the centre by midrib_brightening.
  EXPECT_NEAR(centre[1] / scale, 0.28, 0.28 * 0.25);
  EXPECT_GT(centre[1], centre[0]);
  EXPECT_GT(centre[0], centre[2]);
  // Background: top row near background_top, bottom row near background_bottom.
  const cv::Vec3f top = result.color.at<cv::Vec3f>(0, 0),
                  bottom = result.color.at<cv::Vec3f>(59, 0);
  EXPECT_NEAR(top[2], settings.background_top.z(), 0.02);
  EXPECT_NEAR(bottom[2], settings.background_bottom.z(), 0.02);
  EXPECT_EQ(result.label.at<uint8_t>(0, 0), 0);
  // The back of the leaf is lit only by ambient light.
  const RenderResult back = Render(mesh, camera, LookAt({0, 2, 0.5}, {0, 1, 0.5}), settings);
  const cv::Vec3f back_centre = back.color.at<cv::Vec3f>(30, 40);
  EXPECT_LT(back_centre[1], centre[1] * 0.5f);
  EXPECT_GT(back_centre[1], 0.0f);
}

Mesh DeterminismScene() {
  Mesh mesh;
  AddRectangle(&mesh, {0, 0, 0}, Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY(), 20, 20, 2,
               Label::kGround, Material::kSoil);
  AddSphere(&mesh, {0.0, 1.0, 0.3}, 0.12, Label::kLeaf, 1, Material::kLeaf);
  AddSphere(&mesh, {0.2, 1.2, 0.25}, 0.1, Label::kStem, 2, Material::kStem);
  AddBox(&mesh, {-0.4, 1.1, 0.0}, {-0.1, 1.4, 0.3}, Label::kStructure, 0, Material::kBench);
  return mesh;
}

bool SameBytes(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type() || !a.isContinuous() || !b.isContinuous())
    return false;
  return std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

void ExpectIdentical(const RenderResult& a, const RenderResult& b) {
  EXPECT_TRUE(SameBytes(a.color, b.color));
  EXPECT_TRUE(SameBytes(a.depth, b.depth));
  EXPECT_TRUE(SameBytes(a.label, b.label));
  EXPECT_TRUE(SameBytes(a.phytomer, b.phytomer));
  EXPECT_TRUE(SameBytes(a.normal, b.normal));
  EXPECT_TRUE(SameBytes(a.incidence, b.incidence));
}

TEST(RenderDeterminism, RepeatedAndAcrossThreadCounts) {
  const Mesh mesh = DeterminismScene();
  const CameraIntrinsics camera = OpenCv(240, 180, 200);
  const Eigen::Matrix4d pose = LookAt({0.1, 0.0, 0.6}, {0.0, 1.2, 0.2});
  RenderSettings settings;
  settings.light.point_light = true;
  settings.light.position = Eigen::Vector3f(0.5f, 0.2f, 1.5f);
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  const RenderResult one = Render(mesh, camera, pose, settings);
  omp_set_num_threads(2);
  const RenderResult two = Render(mesh, camera, pose, settings);
  const RenderResult again = Render(mesh, camera, pose, settings);
  omp_set_num_threads(threads);
  ExpectIdentical(one, two);
  ExpectIdentical(two, again);
  // The scene is actually in view.
  EXPECT_GT(cv::countNonZero(one.label == LabelValue(Label::kLeaf)), 100);
  EXPECT_GT(cv::countNonZero(one.label == LabelValue(Label::kGround)), 100);
}

TEST(RenderOutputs, TypesAndSizes) {
  const Mesh mesh = DeterminismScene();
  const CameraIntrinsics camera = Pinhole(64, 48, 50);
  const RenderResult r = Render(mesh, camera, LookAt({0, 0, 0.6}, {0, 1.2, 0.2}), RenderSettings{});
  EXPECT_EQ(r.color.type(), CV_32FC3);
  EXPECT_EQ(r.depth.type(), CV_32F);
  EXPECT_EQ(r.label.type(), CV_8U);
  EXPECT_EQ(r.phytomer.type(), CV_32S);
  EXPECT_EQ(r.normal.type(), CV_32FC3);
  EXPECT_EQ(r.incidence.type(), CV_32F);
  for (const cv::Mat* m : {&r.color, &r.depth, &r.label, &r.phytomer, &r.normal, &r.incidence}) {
    EXPECT_EQ(m->rows, 48);
    EXPECT_EQ(m->cols, 64);
  }
  // The caller's bugs are reported, not rendered: wrong parameter count, dangling indices.
  CameraIntrinsics short_params = camera;
  short_params.model = CameraModel::kOpenCV;
  EXPECT_THROW(Render(mesh, short_params, Eigen::Matrix4d::Identity(), RenderSettings{}),
               InternalError);
  Mesh dangling = mesh;
  dangling.triangles.back()[2] = static_cast<int>(dangling.vertex_count());
  EXPECT_THROW(Render(dangling, camera, Eigen::Matrix4d::Identity(), RenderSettings{}),
               InternalError);
  // Empty scene: all background, no depth.
  const RenderResult empty = Render(Mesh{}, camera, Eigen::Matrix4d::Identity(), RenderSettings{});
  EXPECT_EQ(cv::countNonZero(empty.depth), 0);
  EXPECT_EQ(cv::countNonZero(empty.label), 0);
}

TEST(MeshGrid, UnitSquareAreaAndWinding) {
  constexpr int kN = 11;
  Mesh mesh;
  for (int r = 0; r < kN; ++r)
    for (int c = 0; c < kN; ++c)
      mesh.AddVertex(Eigen::Vector3f(c / float(kN - 1), r / float(kN - 1), 0),
                     Eigen::Vector3f::UnitZ(), Eigen::Vector2f::Zero());
  mesh.AddGrid(0, kN, kN, Label::kLeaf, 3, Material::kLeaf);
  ASSERT_EQ(mesh.triangle_count(), size_t{2 * (kN - 1) * (kN - 1)});
  ASSERT_EQ(mesh.triangle_label.size(), mesh.triangle_count());
  ASSERT_EQ(mesh.triangle_phytomer.size(), mesh.triangle_count());
  ASSERT_EQ(mesh.triangle_material.size(), mesh.triangle_count());
  constexpr double kAreaTolerance = 1e-6;  // float vertex coordinates
  EXPECT_NEAR(mesh.Area(), 1.0, kAreaTolerance);
  // Columns along +x, rows along +y: counter-clockwise seen from +z.
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3f n = (mesh.positions[t[1]] - mesh.positions[t[0]])
                                  .cross(mesh.positions[t[2]] - mesh.positions[t[0]]);
    ASSERT_GT(n.z(), 0);
  }
}

TEST(MeshGrid, WrappedTubeHasOutwardWinding) {
  constexpr int kRows = 4, kCols = 12;
  constexpr double kRadius = 0.01, kLength = 0.3;
  Mesh mesh;
  for (int r = 0; r < kRows; ++r)
    for (int c = 0; c < kCols; ++c) {
      const double phi = 2 * M_PI * c / kCols;  // counter-clockwise seen from above
      const Eigen::Vector3f n(static_cast<float>(std::cos(phi)), static_cast<float>(std::sin(phi)),
                              0);
      mesh.AddVertex(Eigen::Vector3f(static_cast<float>(kRadius * std::cos(phi)),
                                     static_cast<float>(kRadius * std::sin(phi)),
                                     static_cast<float>(kLength * r / (kRows - 1))),
                     n, Eigen::Vector2f::Zero());
    }
  mesh.AddGrid(0, kRows, kCols, Label::kStem, 1, Material::kStem, /*wrap_cols=*/true);
  ASSERT_EQ(mesh.triangle_count(), size_t{2 * (kRows - 1) * kCols});
  // Lateral area of the 12-gon prism: perimeter x length.
  const double perimeter = kCols * 2 * kRadius * std::sin(M_PI / kCols);
  EXPECT_NEAR(mesh.Area(), perimeter * kLength, 1e-7);
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3f a = mesh.positions[t[0]], b = mesh.positions[t[1]],
                          c = mesh.positions[t[2]];
    const Eigen::Vector3f n = (b - a).cross(c - a);
    const Eigen::Vector3f centroid = (a + b + c) / 3;
    ASSERT_GT(n.dot(Eigen::Vector3f(centroid.x(), centroid.y(), 0)), 0);
  }
}

TEST(MeshAppend, ShiftsIndicesAndKeepsAttributes) {
  Mesh a, b;
  AddRectangle(&a, {0, 0, 0}, Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY(), 0.5, 0.5, 3,
               Label::kLeaf, Material::kLeaf);
  AddBox(&b, {0, 0, 0}, {1, 2, 3}, Label::kStructure, 7, Material::kPot);
  const size_t va = a.vertex_count(), ta = a.triangle_count();
  Mesh merged = a;
  merged.Append(b);
  ASSERT_EQ(merged.vertex_count(), va + b.vertex_count());
  ASSERT_EQ(merged.triangle_count(), ta + b.triangle_count());
  EXPECT_EQ(merged.triangles[ta], b.triangles[0] + Eigen::Vector3i::Constant(static_cast<int>(va)));
  EXPECT_EQ(merged.triangle_phytomer[ta], 7);
  EXPECT_EQ(merged.triangle_label[ta], Label::kStructure);
  // Box 1 x 2 x 3: area 2 (2 + 3 + 6) = 22; rectangle 1.
  EXPECT_NEAR(merged.Area(), 23.0, 1e-5);
}

TEST(AppearanceNoise, InUnitRangeDeterministicAndSmooth) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> coord(-1000.0f, 1000.0f);
  double sum = 0;
  constexpr int kSamples = 20000;
  for (int i = 0; i < kSamples; ++i) {
    const float x = coord(rng), y = coord(rng), z = coord(rng);
    const float n2 = ValueNoise2(x, y, 5), n3 = ValueNoise3(x, y, z, 5),
                f = FractalNoise2(x, y, 4, 5);
    ASSERT_GE(n2, 0.0f);
    ASSERT_LE(n2, 1.0f);
    ASSERT_GE(n3, 0.0f);
    ASSERT_LE(n3, 1.0f);
    ASSERT_GE(f, 0.0f);
    ASSERT_LE(f, 1.0f);
    ASSERT_EQ(n2, ValueNoise2(x, y, 5));
    ASSERT_EQ(n3, ValueNoise3(x, y, z, 5));
    ASSERT_EQ(f, FractalNoise2(x, y, 4, 5));
    // Continuous: a small step changes the value a little.
    ASSERT_NEAR(ValueNoise2(x + 1e-3f, y, 5), n2, 0.01f);
    sum += n2;
  }
  EXPECT_NEAR(sum / kSamples, 0.5, 0.02);
  // Seeds give different fields.
  int differ = 0;
  for (int i = 0; i < 100; ++i)
    differ += ValueNoise2(i * 0.37f, i * 0.11f, 1) != ValueNoise2(i * 0.37f, i * 0.11f, 2);
  EXPECT_GT(differ, 95);
}

// The lattice hash of appearance.cc (lowbias32 of the finalised seed plus the cell coordinates
// times odd constants), top 24 bits over 2^24; computed independently (in Python) from that
// definition.
constexpr float kNoise00 = 5829961.0f / 16777216.0f;   // ValueNoise2(0, 0, seed 1)
constexpr float kNoise3m7 = 5713201.0f / 16777216.0f;  // ValueNoise2(3, -7, seed 1)
constexpr float kNoise123 = 2506123.0f / 16777216.0f;  // ValueNoise3(1, 2, 3, seed 42)

TEST(AppearanceNoise, KnownValuesAtLatticePoints) {
  // At lattice points the noise is the hash itself (24 bits, exact in float): pins the texture
  // so that data sets made with a seed stay reproducible across platforms and versions.
  EXPECT_EQ(ValueNoise2(0, 0, 1), kNoise00);
  EXPECT_EQ(ValueNoise2(3, -7, 1), kNoise3m7);
  EXPECT_EQ(ValueNoise3(1, 2, 3, 42), kNoise123);
}

// Mean and relative standard deviation of a material's albedo (green channel) over a patch.
void AlbedoStats(Material material, double extent, double* mean, double* relative_sd) {
  AppearanceSettings settings;
  double s = 0, s2 = 0;
  int n = 0;
  for (int i = 0; i < 200; ++i)
    for (int j = 0; j < 200; ++j) {
      const float u = static_cast<float>(extent * i / 200),
                  v = static_cast<float>(extent * (j - 100) / 200);
      const Eigen::Vector3f a =
          Albedo(material, Eigen::Vector2f(u, v), Eigen::Vector3f(u, v, 0), settings);
      for (int k = 0; k < 3; ++k) {
        EXPECT_GE(a[k], 0.0f);
        EXPECT_LE(a[k], 1.0f);
      }
      s += a.y();
      s2 += a.y() * a.y();
      ++n;
    }
  *mean = s / n;
  *relative_sd = std::sqrt(std::max(0.0, s2 / n - *mean * *mean)) / *mean;
}

TEST(AppearanceAlbedo, LeafIsLowContrastGreenSoilIsTextured) {
  double mean = 0, sd = 0;
  AlbedoStats(Material::kLeaf, 0.1, &mean, &sd);
  EXPECT_NEAR(mean, 0.28, 0.03);
  EXPECT_LT(sd, 0.08);  // field sorghum leaves are nearly uniform
  EXPECT_GT(sd, 0.005);
  AlbedoStats(Material::kSoil, 0.1, &mean, &sd);
  EXPECT_GT(sd, 0.15);  // MVS needs texture on the ground
  AlbedoStats(Material::kBackdrop, 0.5, &mean, &sd);
  EXPECT_LT(sd, 0.03);
  // Midrib lighter than the blade beside it.
  const AppearanceSettings settings;
  double mid = 0, side = 0;
  for (int i = 0; i < 100; ++i) {
    const float x = 0.003f * i;
    mid += Albedo(Material::kLeaf, {x, 0.0f}, {x, 0, 0}, settings).y();
    side += Albedo(Material::kLeaf, {x, 0.01f}, {x, 0, 0}, settings).y();
  }
  EXPECT_GT(mid, side * (1 + settings.midrib_brightening / 2));
  EXPECT_LT(Specularity(Material::kSoil), Specularity(Material::kStem));
  EXPECT_LT(Specularity(Material::kStem), Specularity(Material::kLeaf));
}

}  // namespace
}  // namespace phenopod::sim
