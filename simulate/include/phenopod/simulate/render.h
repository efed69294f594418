#pragma once
// The CPU renderer: z-buffer rasterisation with perspective-correct attribute interpolation,
// Lambert + Blinn-Phong shading with one light and ambient, supersampled anti-aliasing, and
// the COLMAP camera models including OPENCV lens distortion. Deterministic: the same inputs
// give the same bytes whatever the thread count.
//
// Written here: no Debian package offers an offscreen CPU rasteriser that also returns per-pixel
// labels and exact depth under COLMAP's distortion model (checked OpenCV, which has none, and
// Open3D's offscreen renderer, which needs an EGL/GPU context).
//
// How distortion is rendered: the scene is rasterised into an undistorted pinhole canvas with
// the same focal lengths, large enough to cover the distorted image, then every output pixel
// looks up its undistorted canvas position (Undistort of core/camera_model.h) and samples the
// canvas bilinearly (colour). Depth, label, phytomer, normal and incidence are the ground truth
// at each output pixel's centre: the triangles are also rasterised at those (undistorted)
// centres, and depth is the visible triangle along the pixel's exact ray.

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "phenopod/core/camera_model.h"
#include "phenopod/simulate/appearance.h"
#include "phenopod/simulate/mesh.h"

namespace phenopod::sim {

struct Light {
  Eigen::Vector3f direction_to_light{0.3f, -0.4f, 0.87f};  // world frame, unit
  float intensity = 0.85f;                                 // direct light scale
  float ambient = 0.25f;                                   // ambient scale
  // A lamp (greenhouse, LED) instead of the sun: light from this world point, falling off with
  // the square of the distance, normalised to `intensity` at `reference_distance`.
  bool point_light = false;
  Eigen::Vector3f position{0, 0, 0};
  float reference_distance = 1.0f;
};

struct RenderSettings {
  int supersample = 2;     // samples per pixel along each axis (2 = 4 samples per pixel)
  float near_m = 0.02f;    // near clipping plane
  Light light;
  // Background where no surface is hit (sky or canopy), linear RGB, top and bottom of the image.
  Eigen::Vector3f background_top{0.75f, 0.82f, 0.92f};
  Eigen::Vector3f background_bottom{0.55f, 0.6f, 0.62f};
  AppearanceSettings appearance;
};

struct RenderResult {
  cv::Mat color;     // CV_32FC3, linear RGB in [0, 1+] (exposure and noise are the sensor's job);
                     // channel 0 is red (not OpenCV's BGR)
  cv::Mat depth;     // CV_32F, camera-frame z in metres; 0 where nothing was hit
  cv::Mat label;     // CV_8U, Label values; 0 where nothing was hit
  cv::Mat phytomer;  // CV_32S
  cv::Mat normal;    // CV_32FC3, world-frame unit normal of the visible surface, turned to
                     // face the camera (0 if none)
  cv::Mat incidence; // CV_32F, cosine between the view ray and the surface normal, in [0, 1]
                     // since the normal faces the camera (0 if none)
};

// Renders `mesh` seen by `camera` placed at `world_from_camera` (a rigid 4x4).
RenderResult Render(const Mesh& mesh, const CameraIntrinsics& camera,
                    const Eigen::Matrix4d& world_from_camera, const RenderSettings& settings);

}  // namespace phenopod::sim
