#include "phenopod/reconstruct/evaluate.h"

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <Eigen/Geometry>
#include <cmath>
#include <map>
#include <string>

#include "phenopod/core/error.h"
#include "phenopod/core/geometry.h"
#include "phenopod/core/labels.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/stage.h"
#include "phenopod/reconstruct/colmap_model.h"

namespace phenopod {
namespace fs = std::filesystem;

namespace {

pcl::PointCloud<pcl::PointXYZ>::Ptr ToPcl(const PlyCloud& c) {
  auto out = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  const auto& x = c.Column("x").values;
  const auto& y = c.Column("y").values;
  const auto& z = c.Column("z").values;
  out->resize(c.size());
  for (size_t i = 0; i < c.size(); ++i) (*out)[i] = pcl::PointXYZ(static_cast<float>(x[i]), static_cast<float>(y[i]), static_cast<float>(z[i]));
  return out;
}

bool IsPlant(double label) {
  return label == LabelValue(Label::kStem) || label == LabelValue(Label::kLeaf);
}

}  // namespace

// Below this, a figure says more about the gt's sampling than about the cloud: warn. (A 1 mm
// sampling reaches 0.95 at 1 mm and must not warn.)
constexpr double kMinPerfectAccuracy = 0.9;

double PerfectCloudAccuracy(double tolerance_m, double gt_spacing_m) {
  if (gt_spacing_m <= 0) return 1.0;
  const double r = std::max(1.0, tolerance_m / gt_spacing_m);
  return 1.0 - std::exp(-std::log(2.0) * r * r);
}

std::vector<AccuracyCompleteness> EvaluateCloud(const PlyCloud& cloud, const PlyCloud& gt,
                                                const std::vector<double>& tolerances, double spacing) {
  const auto cloud_pcl = ToPcl(cloud);
  const auto gt_pcl = ToPcl(gt);
  pcl::KdTreeFLANN<pcl::PointXYZ> gt_tree, cloud_tree;
  gt_tree.setInputCloud(gt_pcl);
  cloud_tree.setInputCloud(cloud_pcl);
  const bool has_normals = gt.Has("nx") && gt.Has("ny") && gt.Has("nz");
  const std::vector<double>* labels = gt.Has("label") ? &gt.Column("label").values : nullptr;

  // Cloud -> gt surface.
  std::vector<double> to_gt(cloud.size());
  std::vector<bool> cloud_plant(cloud.size(), false);
  pcl::Indices index(1);
  std::vector<float> squared(1);
  for (size_t i = 0; i < cloud.size(); ++i) {
    gt_tree.nearestKSearch((*cloud_pcl)[i], 1, index, squared);
    const size_t j = static_cast<size_t>(index[0]);
    const Eigen::Vector3d d = (*cloud_pcl)[i].getVector3fMap().cast<double>() - (*gt_pcl)[j].getVector3fMap().cast<double>();
    double distance = d.norm();
    if (has_normals) {
      const Eigen::Vector3d n(gt.Column("nx").values[j], gt.Column("ny").values[j], gt.Column("nz").values[j]);
      const double along = std::abs(d.dot(n));
      const double sideways = std::sqrt(std::max(0.0, d.squaredNorm() - along * along));
      if (sideways <= spacing) distance = along;
    }
    to_gt[i] = distance;
    cloud_plant[i] = labels != nullptr && IsPlant((*labels)[j]);
  }
  // gt -> cloud.
  std::vector<double> to_cloud(gt.size());
  for (size_t j = 0; j < gt.size(); ++j) {
    cloud_tree.nearestKSearch((*gt_pcl)[j], 1, index, squared);
    to_cloud[j] = std::sqrt(squared[0]);
  }
  std::vector<AccuracyCompleteness> out;
  for (double tau : tolerances) {
    AccuracyCompleteness r;
    r.tolerance_m = tau;
    size_t within = 0, plant = 0, plant_within = 0;
    for (size_t i = 0; i < cloud.size(); ++i) {
      within += to_gt[i] <= tau;
      if (cloud_plant[i]) {
        ++plant;
        plant_within += to_gt[i] <= tau;
      }
    }
    r.accuracy = cloud.empty() ? 0 : static_cast<double>(within) / cloud.size();
    r.plant_accuracy = plant == 0 ? 0 : static_cast<double>(plant_within) / plant;
    size_t covered = 0, gt_plant = 0, gt_plant_covered = 0;
    for (size_t j = 0; j < gt.size(); ++j) {
      covered += to_cloud[j] <= tau;
      if (labels != nullptr && IsPlant((*labels)[j])) {
        ++gt_plant;
        gt_plant_covered += to_cloud[j] <= tau;
      }
    }
    r.completeness = gt.empty() ? 0 : static_cast<double>(covered) / gt.size();
    r.plant_completeness = gt_plant == 0 ? 0 : static_cast<double>(gt_plant_covered) / gt_plant;
    out.push_back(r);
  }
  return out;
}

Json EvaluateReconstruction(const fs::path& work, const fs::path& gt_folder) {
  RequireCompleteStage(work, "reconstruct");
  const PlyCloud cloud = ReadPly(work / "reconstruct" / "cloud.ply");
  const PlyCloud gt = ReadPly(gt_folder / "points.ply");
  RequireColumns(gt, gt_folder / "points.ply", {"nx", "ny", "nz", "label"});
  // The gt spacing, estimated as the median nearest-neighbour distance of a subsample.
  double spacing = 0.005;
  {
    const auto gt_pcl = ToPcl(gt);
    pcl::KdTreeFLANN<pcl::PointXYZ> tree;
    tree.setInputCloud(gt_pcl);
    std::vector<double> nn;
    pcl::Indices index(2);
    std::vector<float> squared(2);
    for (size_t j = 0; j < gt.size(); j += std::max<size_t>(1, gt.size() / 2000)) {
      tree.nearestKSearch((*gt_pcl)[j], 2, index, squared);
      nn.push_back(std::sqrt(squared[1]));
    }
    std::nth_element(nn.begin(), nn.begin() + nn.size() / 2, nn.end());
    if (!nn.empty()) spacing = nn[nn.size() / 2];
  }
  Json figures = Json::array();
  std::string capped;
  for (const auto& r : EvaluateCloud(cloud, gt, {0.001, 0.002, 0.005}, spacing)) {
    const double perfect = PerfectCloudAccuracy(r.tolerance_m, spacing);
    if (perfect < kMinPerfectAccuracy) capped += fmt::format("{}{:g} mm ({:.2f})", capped.empty() ? "" : ", ", r.tolerance_m * 1000, perfect);
    figures.push_back({{"tolerance_mm", r.tolerance_m * 1000}, {"accuracy", r.accuracy},
                       {"completeness", r.completeness}, {"plant_accuracy", r.plant_accuracy},
                       {"plant_completeness", r.plant_completeness}, {"perfect_accuracy", perfect}});
  }
  if (!capped.empty())
    spdlog::warn("{}: samples {:.2f} mm apart (median neighbour distance) are sparse for the tolerances {}: "
                 "a cloud exactly on a flat surface would score only about the figure in brackets, so accuracy "
                 "there is mostly the sampling's; simulate with a smaller gt.point_spacing_m "
                 "(1 mm gives 0.95 at 1 mm) for a ground truth that measures it", (gt_folder / "points.ply").string(), spacing * 1000, capped);
  Json result = {{"format", "phenopod.reconstruct_evaluation"}, {"version", 1},
                 {"cloud_points", cloud.size()}, {"gt_points", gt.size()}, {"gt_spacing_m", spacing},
                 {"surface", figures}};

  // Pose error of every image the sparse model and the ground truth share.
  const fs::path cameras_file = gt_folder / "cameras.json";
  const fs::path sparse = work / "reconstruct" / "sparse";
  if (fs::exists(cameras_file) && fs::exists(sparse / "images.txt")) {
    const Json truth = ReadJsonArtefact(cameras_file, "phenopod.gt_cameras", 1);
    const SparseModel model = ReadSparseModelText(sparse);
    std::map<std::string, const SparseImage*> by_name;
    for (const auto& [id, image] : model.images) by_name[image.name] = &image;
    double max_position = 0, max_angle = 0, sum_position = 0, sum_angle = 0;
    int matched = 0;
    for (const auto& t : truth["images"]) {
      // gt image paths are relative to gt/; the sparse model's names are relative to the scan.
      const fs::path image_path = (fs::absolute(gt_folder) / t["image"].get<std::string>()).lexically_normal();
      const std::string name = image_path.lexically_relative(fs::absolute(gt_folder).parent_path().lexically_normal()).generic_string();
      const auto found = by_name.find(name);
      if (found == by_name.end()) continue;
      const Eigen::Matrix4d est = found->second->WorldFromCamera();
      const Eigen::Matrix4d ref = MatrixFromRowMajor(t["world_from_camera"].get<std::vector<double>>());
      const double position = (est.topRightCorner<3, 1>() - ref.topRightCorner<3, 1>()).norm();
      const Eigen::Matrix3d delta = est.topLeftCorner<3, 3>().transpose() * ref.topLeftCorner<3, 3>();
      const double angle = Eigen::AngleAxisd(delta).angle() * 180.0 / M_PI;
      max_position = std::max(max_position, position);
      max_angle = std::max(max_angle, angle);
      sum_position += position;
      sum_angle += angle;
      ++matched;
    }
    if (matched > 0)
      result["poses"] = {{"images", matched}, {"position_error_mean_m", sum_position / matched},
                         {"position_error_max_m", max_position}, {"angle_error_mean_deg", sum_angle / matched},
                         {"angle_error_max_deg", max_angle}};
  }
  return result;
}

}  // namespace phenopod
