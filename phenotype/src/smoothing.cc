// Leaf-surface smoothing of reconstructed clouds before Algorithm 1.
//
// Why: a fused reconstruction carries about a millimetre of noise across each blade, at a
// point spacing of 1-2 mm. PCA curvature over k = 15 neighbours then measures the noise, not the
// blade (median surface variation 0.18 on the sample turntable, against the 0.1 growth limit), so
// region growing stalls at the seeds, and a triangulation of the noisy sheet overstates the
// area. Moving least squares (PCL) projects each leaf point onto a local quadric fitted over a
// radius that spans many noise lengths; blades are smooth at that scale, so the clean clouds of
// the ground truth are left almost unchanged. Stem points are not smoothed (their cylinder fit
// has its own robust loss), and the two organs are never mixed in one fit.
//
// MLS is not free on clean clouds: on ground-truth labels it costs leaf length (3.7 % -> 7.1 %
// relative error) and area (5.5 % -> 9.9 %), since a quadric over 1 cm rounds tips and merges
// blades that touch. So it runs only when the blades are measurably noisy: the median RMS
// distance of a leaf point's neighbours from their PCA plane is 0.01 mm on ground-truth clouds
// and 1.15 mm on the fused turntable reconstructions.
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/surface/mls.h>

#include <omp.h>

#include <Eigen/Eigenvalues>
#include <algorithm>

#include "phenopod/core/labels.h"
#include "pcl_cloud.h"
#include "phenopod/phenotype/method.h"

namespace phenopod {

namespace {

// Median over a subsample of the points of the RMS distance of the k nearest neighbours from
// their PCA plane.
double MedianPlaneResidual(const pcl::PointCloud<pcl::PointXYZ>::Ptr& cloud, int k) {
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  k = std::min<int>(k, static_cast<int>(cloud->size()));
  std::vector<int> ids(static_cast<size_t>(k));
  std::vector<float> d2(static_cast<size_t>(k));
  std::vector<double> residual;
  const size_t step = std::max<size_t>(1, cloud->size() / 2000);
  for (size_t i = 0; i < cloud->size(); i += step) {
    const int found = tree.nearestKSearch((*cloud)[i], k, ids, d2);
    if (found < 3) continue;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (int j = 0; j < found; ++j) mean += (*cloud)[static_cast<size_t>(ids[static_cast<size_t>(j)])].getVector3fMap().cast<double>();
    mean /= found;
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (int j = 0; j < found; ++j) {
      const Eigen::Vector3d d = (*cloud)[static_cast<size_t>(ids[static_cast<size_t>(j)])].getVector3fMap().cast<double>() - mean;
      cov += d * d.transpose();
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov / found, Eigen::EigenvaluesOnly);
    residual.push_back(std::sqrt(std::max(0.0, eig.eigenvalues()(0))));
  }
  if (residual.empty()) return 0;
  std::nth_element(residual.begin(), residual.begin() + static_cast<long>(residual.size() / 2), residual.end());
  return residual[residual.size() / 2];
}

}  // namespace

LeafSmoothing SmoothLeafSurface(PlantPoints& points, const PhenotypeOptions& o) {
  LeafSmoothing result;
  std::vector<size_t> leaf;
  for (size_t i = 0; i < points.position.size(); ++i)
    if (points.label[i] == LabelValue(Label::kLeaf)) leaf.push_back(i);
  if (leaf.size() < 10) return result;
  const pcl::PointCloud<pcl::PointXYZ>::Ptr cloud = ToPclCloud(points.position, leaf);
  result.noise_m = MedianPlaneResidual(cloud, o.normal_k);
  const double radius_m = o.leaf_smoothing_radius_m;
  if (radius_m <= 0 || result.noise_m < o.leaf_smoothing_min_noise_m) return result;
  pcl::MovingLeastSquares<pcl::PointXYZ, pcl::PointNormal> mls;
  mls.setInputCloud(cloud);
  mls.setSearchMethod(pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
  mls.setSearchRadius(radius_m);
  mls.setPolynomialOrder(2);
  mls.setComputeNormals(true);
  mls.setNumberOfThreads(static_cast<unsigned>(omp_get_max_threads()));
  pcl::PointCloud<pcl::PointNormal> smoothed;
  mls.process(smoothed);
  // Points with too few neighbours for a fit are not in the output; they keep their position.
  const auto corresponding = mls.getCorrespondingIndices();
  const bool have_normals = points.normal.size() == points.position.size();
  size_t& moved = result.moved;
  for (size_t k = 0; k < smoothed.size() && corresponding && k < corresponding->indices.size(); ++k) {
    const auto& q = smoothed[k];
    const Eigen::Vector3d n(q.normal_x, q.normal_y, q.normal_z);
    if (!std::isfinite(q.x) || !std::isfinite(q.y) || !std::isfinite(q.z) || !std::isfinite(n.norm()) || n.norm() < 1e-9) continue;
    const size_t i = leaf[static_cast<size_t>(corresponding->indices[k])];
    points.position[i] = Eigen::Vector3d(q.x, q.y, q.z);
    if (have_normals) points.normal[i] = n.normalized();
    ++moved;
  }
  return result;
}

}  // namespace phenopod
