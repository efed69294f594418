#include "phenopod/simulate/appearance.h"

#include <algorithm>
#include <cmath>

namespace phenopod::sim {
namespace {

// Only uint32 arithmetic and IEEE float operations without library transcendentals, so a seed
// gives the same texture on every platform and compiler (std:: distributions are not portable).
//
// The lattice hash is the seed plus a linear combination of the cell coordinates, through a
// strong 32-bit finaliser (Wellons' "lowbias32"). Noise is evaluated several times per pixel
// sample for millions of samples per image, so one finaliser per lattice corner, with the
// linear parts shared between corners, is what keeps texturing affordable.
inline uint32_t Finalize(uint32_t h) {
  h ^= h >> 16;
  h *= 0x7feb352du;
  h ^= h >> 15;
  h *= 0x846ca68bu;
  h ^= h >> 16;
  return h;
}

// Odd constants (golden-ratio and Murmur primes) so that neighbouring cells differ in many bits
// before the finaliser. The seed is finalised first, so seeds that differ by one of these
// constants do not give shifted copies of one field.
constexpr uint32_t kPrimeX = 0x9e3779b1u;
constexpr uint32_t kPrimeY = 0x85ebca77u;
constexpr uint32_t kPrimeZ = 0xc2b2ae3du;

// Top 24 bits as a float in [0, 1), exactly representable.
inline float Unit(uint32_t h) {
  return static_cast<float>(h >> 8) * (1.0f / 16777216.0f);
}

// Lattice cell of a coordinate. The clamp keeps the int conversion defined for absurd inputs;
// truncation plus a correction is floor without a libm call (x86-64 has no SSE4.1 by default).
inline int32_t Cell(float x, float* frac) {
  x = x > -1e9f ? x : -1e9f;  // written so that NaN becomes -1e9 too
  x = x < 1e9f ? x : 1e9f;
  int32_t i = static_cast<int32_t>(x);
  if (static_cast<float>(i) > x) --i;
  *frac = x - static_cast<float>(i);
  return i;
}

// Quintic fade: C2-continuous, so neither shading nor MVS sees creases along lattice lines.
inline float Fade(float t) {
  return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f);
}

inline float Lerp(float a, float b, float t) {
  return a + (b - a) * t;
}

inline float SmoothStep(float e0, float e1, float x) {
  const float t =
      std::clamp((x - e0) * (1.0f / (e1 - e0)), 0.0f, 1.0f);  // folds for constant edges
  return t * t * (3.0f - 2.0f * t);
}

// Noise centred on zero, in [-1, 1].
inline float Signed(float n) {
  return 2.0f * n - 1.0f;
}

// ValueNoise2 with the seed already finalised, inlinable into the octave loop.
inline float ValueNoise2Hashed(float x, float y, uint32_t hashed_seed) {
  float fx = 0, fy = 0;
  const int32_t ix = Cell(x, &fx), iy = Cell(y, &fy);
  const uint32_t base = hashed_seed + static_cast<uint32_t>(ix) * kPrimeX;
  const uint32_t row0 = static_cast<uint32_t>(iy) * kPrimeY, row1 = row0 + kPrimeY;
  const float v00 = Unit(Finalize(base + row0));
  const float v10 = Unit(Finalize(base + kPrimeX + row0));
  const float v01 = Unit(Finalize(base + row1));
  const float v11 = Unit(Finalize(base + kPrimeX + row1));
  const float tx = Fade(fx), ty = Fade(fy);
  return Lerp(Lerp(v00, v10, tx), Lerp(v01, v11, tx), ty);
}

// Texture scales below are divided as x * (1 / scale): the reciprocal folds at compile time,
// and a division per coordinate per sample is measurable across millions of samples.

// Distinct seeds per texture feature, so e.g. leaf mottling and vein strength are independent.
constexpr uint32_t kSaltLeafMottle = 0x1a2b3c4du;
constexpr uint32_t kSaltLeafVein = 0x5e6f7081u;
constexpr uint32_t kSaltStemStriation = 0x92a3b4c5u;
constexpr uint32_t kSaltStemMottle = 0xd6e7f809u;
constexpr uint32_t kSaltSoilClods = 0x13579bdfu;
constexpr uint32_t kSaltSoilGrain = 0x2468ace0u;
constexpr uint32_t kSaltSoilStones = 0x0f1e2d3cu;
constexpr uint32_t kSaltPot = 0x4b5a6978u;
constexpr uint32_t kSaltBench = 0x8796a5b4u;
constexpr uint32_t kSaltBackdrop = 0xc3d2e1f0u;
constexpr uint32_t kSaltTurntable = 0x31415926u;

inline Eigen::Vector3f Clamp01(const Eigen::Vector3f& c) {
  return c.cwiseMax(Eigen::Vector3f::Zero()).cwiseMin(Eigen::Vector3f::Ones());
}

Eigen::Vector3f LeafAlbedo(const Eigen::Vector2f& uv, const AppearanceSettings& s) {
  const Eigen::Vector3f base(0.12f, 0.28f, 0.07f);
  // Mottling at ~2 cm (octaves at 2, 1 and 0.5 cm), attached to the blade through uv so it
  // moves with the leaf between views, as a real texture does.
  constexpr float kMottleScale = 0.02f;
  const float mottle = Signed(FractalNoise2(
      uv.x() * (1.0f / kMottleScale), uv.y() * (1.0f / kMottleScale), 3, s.seed ^ kSaltLeafMottle));
  float factor = 1.0f + s.leaf_mottle_contrast * mottle;

  // Parallel veins along the blade, one every ~1.7 mm across it. Each vein is jittered across
  // and its strength varies along its length, so the pattern is not a periodic grating (which
  // would give MVS false matches one vein away).
  constexpr float kVeinSpacing = 0.0017f;
  constexpr float kVeinJitter = 0.2f;      // of the spacing; keeps each vein inside its cell
  constexpr float kVeinHalfWidth = 0.18f;  // of the spacing; soft profile to limit aliasing
  float frac = 0;
  const int32_t vein = Cell(uv.y() * (1.0f / kVeinSpacing), &frac);
  const uint32_t vein_seed = s.seed ^ kSaltLeafVein;
  const float centre =
      0.5f +
      kVeinJitter *
          Signed(Unit(Finalize(Finalize(vein_seed) + static_cast<uint32_t>(vein) * kPrimeX)));
  const float d = std::abs(frac - centre) * (1.0f / kVeinHalfWidth);
  if (d < 1.0f) {
    const float profile = (1.0f - d) * (1.0f - d);
    const float strength = 0.6f + 0.4f * ValueNoise2(uv.x() * (1.0f / 0.03f),
                                                     static_cast<float>(vein) * 0.37f, vein_seed);
    factor -= s.leaf_vein_contrast * profile * strength;
  }

  // The midrib: a lighter band ~4 mm wide along the centre line.
  const float midrib = 1.0f - SmoothStep(0.0015f, 0.0025f, std::abs(uv.y()));
  factor *= 1.0f + s.midrib_brightening * midrib;
  return Clamp01(base * factor);
}

Eigen::Vector3f StemAlbedo(const Eigen::Vector2f& uv, const AppearanceSettings& s) {
  const Eigen::Vector3f base(0.24f, 0.33f, 0.13f);
  // Striations: noise stretched 50x along the stem, ~0.8 mm across.
  constexpr float kStriationAcross = 0.0008f;
  constexpr float kStriationAlong = 0.04f;
  constexpr float kStriationContrast = 0.06f;
  const float striation =
      Signed(ValueNoise2(uv.x() * (1.0f / kStriationAlong), uv.y() * (1.0f / kStriationAcross),
                         s.seed ^ kSaltStemStriation));
  constexpr float kMottleScale = 0.015f;
  constexpr float kMottleContrast = 0.06f;
  const float mottle = Signed(FractalNoise2(
      uv.x() * (1.0f / kMottleScale), uv.y() * (1.0f / kMottleScale), 3, s.seed ^ kSaltStemMottle));
  return Clamp01(base * (1.0f + kStriationContrast * striation + kMottleContrast * mottle));
}

Eigen::Vector3f SoilAlbedo(const Eigen::Vector3f& p, const AppearanceSettings& s) {
  const Eigen::Vector3f base(0.21f, 0.15f, 0.10f);
  // Clods: four octaves from 3 cm down to 4 mm. A sum of octaves concentrates around 0.5, so it
  // is stretched to use the whole contrast range; MVS needs texture at the pixel scale.
  constexpr float kClodScale = 0.03f;
  constexpr float kClodStretch = 2.5f;
  const float clods = std::clamp(
      kClodStretch * Signed(FractalNoise2(p.x() * (1.0f / kClodScale), p.y() * (1.0f / kClodScale),
                                          4, s.seed ^ kSaltSoilClods)),
      -1.0f, 1.0f);
  // Grain at about a millimetre (a pixel at 1 m for the pod's cameras), at half the contrast.
  constexpr float kGrainScale = 0.0012f;
  const float grain = Signed(ValueNoise2(p.x() * (1.0f / kGrainScale), p.y() * (1.0f / kGrainScale),
                                         s.seed ^ kSaltSoilGrain));
  float factor = 1.0f + s.soil_contrast * (clods + 0.5f * grain);
  Eigen::Vector3f albedo = base * std::max(factor, 0.1f);
  // Scattered light stones of a few millimetres.
  constexpr float kStoneScale = 0.006f;
  const float stone = ValueNoise2(p.x() * (1.0f / kStoneScale), p.y() * (1.0f / kStoneScale),
                                  s.seed ^ kSaltSoilStones);
  const float stone_weight = SmoothStep(0.78f, 0.86f, stone);
  albedo = albedo * (1.0f - stone_weight) + Eigen::Vector3f(0.36f, 0.32f, 0.27f) * stone_weight;
  return Clamp01(albedo);
}

// Isotropic 3-D noise for surfaces without a meaningful uv: deviation in [-1, 1].
float Noise3(const Eigen::Vector3f& p, float scale, uint32_t seed) {
  const float inv = 1.0f / scale;
  return Signed(ValueNoise3(p.x() * inv, p.y() * inv, p.z() * inv, seed));
}

}  // namespace

float ValueNoise2(float x, float y, uint32_t seed) {
  return ValueNoise2Hashed(x, y, Finalize(seed));
}

float ValueNoise3(float x, float y, float z, uint32_t seed) {
  float fx = 0, fy = 0, fz = 0;
  const int32_t ix = Cell(x, &fx), iy = Cell(y, &fy), iz = Cell(z, &fz);
  const float tx = Fade(fx), ty = Fade(fy), tz = Fade(fz);
  const uint32_t base = Finalize(seed) + static_cast<uint32_t>(ix) * kPrimeX;
  const uint32_t row0 = static_cast<uint32_t>(iy) * kPrimeY, row1 = row0 + kPrimeY;
  float layer[2];
  for (uint32_t k = 0; k < 2; ++k) {
    const uint32_t b = base + (static_cast<uint32_t>(iz) + k) * kPrimeZ;
    const float v00 = Unit(Finalize(b + row0));
    const float v10 = Unit(Finalize(b + kPrimeX + row0));
    const float v01 = Unit(Finalize(b + row1));
    const float v11 = Unit(Finalize(b + kPrimeX + row1));
    layer[k] = Lerp(Lerp(v00, v10, tx), Lerp(v01, v11, tx), ty);
  }
  return Lerp(layer[0], layer[1], tz);
}

float FractalNoise2(float x, float y, int octaves, uint32_t seed) {
  octaves = std::max(octaves, 1);
  float sum = 0, amplitude_sum = 0, amplitude = 1, frequency = 1;
  for (int o = 0; o < octaves; ++o) {
    // Each octave gets its own seed and a shift, so the lattices of the octaves do not line up
    // (aligned lattice lines show as a faint grid).
    const float shift = 0.37f * static_cast<float>(o);
    sum += amplitude * ValueNoise2Hashed(x * frequency + shift, y * frequency - shift,
                                         Finalize(seed + 0x9e3779b9u * static_cast<uint32_t>(o)));
    amplitude_sum += amplitude;
    amplitude *= 0.5f;
    frequency *= 2.0f;
  }
  return sum / amplitude_sum;
}

Eigen::Vector3f Albedo(Material material, const Eigen::Vector2f& uv, const Eigen::Vector3f& p,
                       const AppearanceSettings& settings) {
  const uint32_t seed = settings.seed;
  switch (material) {
    case Material::kLeaf:
      return LeafAlbedo(uv, settings);
    case Material::kStem:
      return StemAlbedo(uv, settings);
    case Material::kSoil:
      return SoilAlbedo(p, settings);
    case Material::kPot: {
      const Eigen::Vector3f base(0.50f, 0.24f, 0.13f);
      const float n = 0.06f * Noise3(p, 0.01f, seed ^ kSaltPot) +
                      0.03f * Noise3(p, 0.002f, (seed ^ kSaltPot) + 1u);
      return Clamp01(base * (1.0f + n));
    }
    case Material::kBench: {
      const Eigen::Vector3f base(0.38f, 0.39f, 0.41f);
      const float n = 0.08f * Noise3(p, 0.004f, seed ^ kSaltBench) +
                      0.06f * Noise3(p, 0.05f, (seed ^ kSaltBench) + 1u);
      return Clamp01(base * (1.0f + n));
    }
    case Material::kBackdrop: {
      const Eigen::Vector3f base(0.62f, 0.66f, 0.72f);
      const float n = 0.02f * Noise3(p, 0.05f, seed ^ kSaltBackdrop) +
                      0.01f * Noise3(p, 0.005f, (seed ^ kSaltBackdrop) + 1u);
      return Clamp01(base * (1.0f + n));
    }
    case Material::kTurntable: {
      const Eigen::Vector3f base(0.07f, 0.07f, 0.075f);
      const float n = 0.15f * Noise3(p, 0.003f, seed ^ kSaltTurntable);
      return Clamp01(base * (1.0f + n));
    }
  }
  return Eigen::Vector3f(0.5f, 0.5f, 0.5f);
}

float Specularity(Material material) {
  switch (material) {
    case Material::kLeaf:
      return 0.08f;  // waxy cuticle
    case Material::kStem:
      return 0.05f;
    default:
      return 0.02f;
  }
}

}  // namespace phenopod::sim
