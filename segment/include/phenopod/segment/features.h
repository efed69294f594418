#pragma once
// Local point features of the segment stage (paper 003, section III-C1): neighbourhoods, PCA
// normals and curvature over k_N neighbours, and FPFH (33 bins) over k_H neighbours or a radius.
//
// FPFH is ours rather than PCL's FPFHEstimationOMP because PCL searches the k_H neighbourhood of
// every point twice (once for the SPFH pass, once for the weighting pass) through FLANN and keeps
// its three sub-histograms in separate matrices; we search once (an exact grid kNN with a
// nanoflann fallback, FindNeighbours), on points stored in a spatial order (SpatialOrder), keep
// the neighbour lists, and reuse the first k_N of them for the normals. scripts/bench-segment
// measures both on the same cloud. The output matches PCL's to float rounding
// (tests/unit/segment_features_test.cc), including PCL's quirks: the query's own SPFH is not
// added to its FPFH, neighbours are weighted by 1 / squared distance, and each of the three
// sub-histograms is scaled to sum to 100.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace phenopod {

using Points3f = std::vector<Eigen::Vector3f>;

// Neighbour lists in compressed rows: the neighbours of point i are index[offset[i] ..
// offset[i+1]), nearest first, the point itself included (at squared distance 0).
struct Neighbourhoods {
  std::vector<uint32_t> offset;  // size() + 1 entries
  std::vector<uint32_t> index;
  std::vector<float> dist2;      // squared distances, same layout as index
  size_t size() const { return offset.empty() ? 0 : offset.size() - 1; }
  uint32_t Count(size_t i) const { return offset[i + 1] - offset[i]; }
};

// k nearest neighbours of every point (k includes the point itself), or, with radius > 0, every
// neighbour within the radius. Parallel over points.
Neighbourhoods FindNeighbours(const Points3f& points, int k, double radius = 0.0);

// A spatially coherent order of the points (Morton order on a 1024^3 grid over their bounding
// box). Features computed on points stored in this order touch nearby memory for nearby points.
std::vector<uint32_t> SpatialOrder(const Points3f& points);

// Keeps the first k of each (sorted) list: the k_N lists from the k_H ones, without a search.
Neighbourhoods FirstNeighbours(const Neighbourhoods& n, int k);

struct SurfaceFeatures {
  Points3f normals;              // unit, oriented
  std::vector<float> curvature;  // λ0 / (λ0 + λ1 + λ2), PCL's "surface variation"
};

// PCA over each neighbourhood. Each normal is flipped to agree with `orient` (the input cloud's
// normals) when given, else to point away from `axis_xy` in the xy plane (outwards from the
// plant's stem), which is right for stems and consistent enough for FPFH on leaves.
SurfaceFeatures PcaNormals(const Points3f& points, const Neighbourhoods& neighbours,
                           const Points3f* orient, const Eigen::Vector2f& axis_xy);

constexpr int kFpfhBinsPerAngle = 11;
constexpr int kFpfhBins = 3 * kFpfhBinsPerAngle;

// FPFH signatures, row-major n x 33, as PCL's FPFHEstimationOMP computes them from the same
// neighbourhoods. A point with no neighbour other than itself gets an all-zero row.
std::vector<float> ComputeFpfh(const Points3f& points, const Points3f& normals,
                               const Neighbourhoods& neighbours);

// PCL's pcl::computePairFeatures (f1 = theta, f2 = alpha, f3 = phi); false for coincident points
// or a degenerate Darboux frame. Exposed for the tests.
bool PairFeatures(const Eigen::Vector3f& p1, const Eigen::Vector3f& n1, const Eigen::Vector3f& p2,
                  const Eigen::Vector3f& n2, float& f1, float& f2, float& f3);

}  // namespace phenopod
