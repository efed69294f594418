#pragma once
// Surface appearance: procedural textures and reflectance per material. Textures are functions
// of (uv, world position), evaluated per pixel after perspective-correct interpolation; so they
// never alias into repeating tiles and cost no memory.
//
// Written here: no Debian package offers procedural textures for a CPU rasteriser (checked
// OpenCV, which has none, and libnoise, which is not packaged for Debian 12).

#include <cstdint>

#include <Eigen/Core>

#include "phenopod/simulate/mesh.h"

namespace phenopod::sim {

// Deterministic value noise in [0, 1], from integer-lattice hashes with smooth interpolation.
float ValueNoise2(float x, float y, uint32_t seed);
float ValueNoise3(float x, float y, float z, uint32_t seed);
// Sum of `octaves` octaves of ValueNoise2, each at twice the frequency and half the amplitude,
// normalised to [0, 1].
float FractalNoise2(float x, float y, int octaves, uint32_t seed);

struct AppearanceSettings {
  uint32_t seed = 1;
  // Leaf texture contrast. Field sorghum leaves are nearly uniform, which is what makes MVS hard;
  // keep these low (a few per cent of albedo).
  float leaf_mottle_contrast = 0.04f;
  float leaf_vein_contrast = 0.03f;
  float midrib_brightening = 0.12f;
  float soil_contrast = 0.35f;
};

// Linear RGB albedo in [0, 1] of `material` at texture coordinate uv and world point p.
Eigen::Vector3f Albedo(Material material, const Eigen::Vector2f& uv, const Eigen::Vector3f& p,
                       const AppearanceSettings& settings);

// Specular fraction for a simple Blinn-Phong highlight (waxy leaves shine a little).
float Specularity(Material material);

}  // namespace phenopod::sim
