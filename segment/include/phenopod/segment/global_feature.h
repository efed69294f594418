#pragma once
// The global feature of paper 003 (section III-C2): collapse the plant onto the xy plane, find the
// mode of a 2-D Gaussian kernel density estimate, and give each point its xy distance to it.
// The world frame is already gravity-aligned (FORMATS.md: z up), which is what the paper gets
// from the known camera motion, so the stem axis is taken as z without a further rotation.
//
// Written here because no packaged library has a weighted 2-D KDE mode finder; it is a grid
// estimate for the start and a few mean-shift steps.

#include <vector>

#include <Eigen/Core>

namespace phenopod {

struct KdeMode {
  Eigen::Vector2d mode = Eigen::Vector2d::Zero();
  Eigen::Vector2d bandwidth = Eigen::Vector2d::Zero();  // per axis, metres
  int mean_shift_iterations = 0;
  size_t samples = 0;
};

// Silverman's rule for a 2-D Gaussian kernel, per axis: h_j = sigma_j * n^(-1/6).
// (The paper prints h = (4 sigma / 3n)^(1/5), a garbled form of the 1-D rule
// h = (4 sigma^5 / 3n)^(1/5) = 1.06 sigma n^(-1/5); in d dimensions the rule is
// h_j = (4 / (d + 2))^(1/(d+4)) sigma_j n^(-1/(d+4)), which for d = 2 is sigma_j n^(-1/6).)
Eigen::Vector2d SilvermanBandwidth2d(const std::vector<Eigen::Vector2d>& xy);

// Mode of the Gaussian KDE of `xy`: the densest cell of a binned estimate (cells of h/4, blurred
// by the kernel) starts mean shift on the samples, which climbs to the mode. `start`, when given,
// replaces the grid peak as the starting point (used for height slices). Throws InternalError on
// an empty input.
KdeMode FindKdeMode(const std::vector<Eigen::Vector2d>& xy, const Eigen::Vector2d* start = nullptr,
                    const Eigen::Vector2d* bandwidth = nullptr);

enum class GlobalFeatureMode {
  kNone,    // local features only
  kWhole,   // one mode for the whole plant (the paper)
  kSlices,  // one mode per height slice, for leaning or curved stems
};

struct GlobalFeatureResult {
  std::vector<float> distance;  // xy distance of each point to its mode, metres
  KdeMode whole;
  std::vector<Eigen::Vector2d> slice_modes;  // slices from the lowest z up, when kSlices
  double slice_z0 = 0;
};

// Slices are `slice_height` tall; a slice with fewer than `min_slice_points` points uses the
// mode of the nearest slice below that has enough (or the whole-plant mode). Slices use the
// whole-plant bandwidth; a slice whose peak jumps more than three bandwidths from the slice below
// climbs from the slice below's mode instead, so the modes follow the stem, not a dense leaf.
GlobalFeatureResult ModeDistance(const std::vector<Eigen::Vector3f>& points, GlobalFeatureMode mode,
                                 double slice_height, int min_slice_points);

}  // namespace phenopod
