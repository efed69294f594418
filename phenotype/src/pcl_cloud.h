#pragma once
// The plant's Eigen positions as the PCL clouds its kd-trees, normal estimation and RANSAC take.

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <Eigen/Core>
#include <vector>

namespace phenopod {

inline pcl::PointXYZ ToPcl(const Eigen::Vector3d& p) {
  return pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
}

inline pcl::PointCloud<pcl::PointXYZ>::Ptr ToPclCloud(const std::vector<Eigen::Vector3d>& positions) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  cloud->reserve(positions.size());
  for (const auto& p : positions) cloud->push_back(ToPcl(p));
  return cloud;
}

// Only the rows `ids` of `positions`, in that order.
inline pcl::PointCloud<pcl::PointXYZ>::Ptr ToPclCloud(const std::vector<Eigen::Vector3d>& positions, const std::vector<size_t>& ids) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  cloud->reserve(ids.size());
  for (size_t i : ids) cloud->push_back(ToPcl(positions[i]));
  return cloud;
}

}  // namespace phenopod
