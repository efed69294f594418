#pragma once
// Dense (fully connected) CRF over the plant's points, Kraehenbuehl & Koltun (NIPS 2011), as in
// paper 003 section III-D: unaries from the SVM's probabilities, a Potts compatibility, a
// smoothness kernel on position (theta_p) and a surface kernel on position and normal (theta_pn,
// theta_n), mean-field inference with Gaussian filtering on a permutohedral lattice
// (Adams, Baek & Davis 2010).
//
// Written here: no Debian package ships a dense CRF or a permutohedral lattice.
//
// Messages are normalised (densecrf's NORMALIZE_AFTER): the message of kernel m to point i is
// sum_j k_m(f_i, f_j) Q_j / sum_j k_m(f_i, f_j), the sums over all points, i included. This
// keeps the weights w_m comparable across clouds of different density. BruteForceMeanField
// computes exactly that with O(N^2) exact Gaussians, for the tests.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace phenopod {

// Gaussian filtering sum_j exp(-|f_i - f_j|^2 / 2) v_j, approximated on the permutohedral lattice.
// Features are d-dimensional, already divided by their kernel widths.
class PermutohedralLattice {
 public:
  // features: n x d, row-major (point i's feature vector is features[i*d .. i*d+d)).
  PermutohedralLattice(const std::vector<float>& features, int d);
  // values: n x v row-major in, same out. Includes each point's own contribution.
  std::vector<float> Filter(const std::vector<float>& values, int v) const;
  size_t lattice_points() const { return lattice_points_; }

 private:
  int d_ = 0;
  size_t n_ = 0;
  size_t lattice_points_ = 0;
  std::vector<int32_t> offset_;      // n x (d+1): lattice vertex of each simplex corner (+1)
  std::vector<float> barycentric_;   // n x (d+1)
  std::vector<int32_t> blur_neighbours_;  // (d+1) x lattice x 2: the two neighbours (+1; 0 = none)
};

struct CrfOptions {
  int iterations = 5;
  double w_smooth = 3.0;     // w(1), smoothness kernel
  double theta_p = 0.01;     // metres
  double w_surface = 5.0;    // w(2), surface kernel
  double theta_pn = 0.02;    // metres
  double theta_n = 0.3;      // unit-normal difference
};

struct CrfResult {
  std::vector<float> q_stem;  // marginal P(stem) after mean field
  double seconds_per_iteration = 0;
  size_t lattice_points_smooth = 0, lattice_points_surface = 0;
};

// Two labels (stem, leaf). prob_stem are the SVM's probabilities (the unaries are -log of them,
// clamped away from 0 and 1).
CrfResult DenseCrf(const std::vector<Eigen::Vector3f>& points, const std::vector<Eigen::Vector3f>& normals,
                   const std::vector<float>& prob_stem, const CrfOptions& options);

// The same mean field with exact O(N^2) Gaussian messages. For tests on small clouds only.
std::vector<float> BruteForceMeanField(const std::vector<Eigen::Vector3f>& points,
                                       const std::vector<Eigen::Vector3f>& normals,
                                       const std::vector<float>& prob_stem, const CrfOptions& options);

}  // namespace phenopod
