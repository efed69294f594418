#include "phenopod/reconstruct/fusion.h"

#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <cmath>
#include <tuple>
#include <unordered_map>

#include "phenopod/core/parallel.h"
#include "phenopod/core/ply_vectors.h"
#include "phenopod/core/voxel_key.h"

namespace phenopod {

void FusionOptions::Declare(OptionSet& s) {
  s.Add("pod.fusion.min_views", &min_views, "depth maps that must agree on a point (its own included)", InRange(1, 64));
  s.Add("pod.fusion.max_reproj_px", &max_reproj_px, "forward-backward reprojection error allowed between maps, px", GreaterThan(0.0));
  s.Add("pod.fusion.max_depth_diff", &max_depth_diff, "relative depth disagreement allowed between maps", InRange(1e-5, 0.5));
  s.Add("pod.fusion.max_normal_deg", &max_normal_deg, "normal disagreement allowed between maps, deg", InRange(0.1, 180.0));
  s.Add("pod.fusion.voxel_m", &voxel_m, "fused points closer than this are merged, m (0 = keep all)", InRange(0.0, 0.05));
  s.Add("pod.fusion.outlier_neighbours", &outlier_neighbours, "statistical outlier removal: neighbours", InRange(2, 200));
  s.Add("pod.fusion.outlier_sigma", &outlier_sigma, "statistical outlier removal: threshold in sd (0 = off)", InRange(0.0, 10.0));
}

void FusionOptions::Check() const { CheckDeclared(*this); }

namespace {


}  // namespace

PlyCloud FuseDepthMaps(const std::vector<MvsView>& views, const std::vector<DepthNormalMap>& maps,
                       const std::optional<Workspace>& workspace, const FusionOptions& o, FusionReport* report) {
  FusionReport local;
  FusionReport& rep = report ? *report : local;
  std::vector<int> with_map;
  for (size_t k = 0; k < maps.size(); ++k)
    if (maps[k].depth.width > 0) with_map.push_back(static_cast<int>(k));
  const float cos_normal = static_cast<float>(std::cos(o.max_normal_deg * 3.14159265358979323846 / 180.0));

  struct ViewMath {
    Eigen::Matrix3f r;  // camera_from_world
    Eigen::Vector3f t;
    float fx, fy, cx, cy;
  };
  std::vector<ViewMath> vm(views.size());
  for (size_t k = 0; k < views.size(); ++k)
    vm[k] = {views[k].camera_from_world_r.cast<float>(), views[k].camera_from_world_t.cast<float>(), static_cast<float>(views[k].fx),
             static_cast<float>(views[k].fy), static_cast<float>(views[k].cx), static_cast<float>(views[k].cy)};

  // Per map and row, the points it contributes; rows are independent, so this runs in parallel
  // and the output order does not depend on scheduling.
  std::vector<std::vector<std::vector<FusedPointCloudRow>>> rows(with_map.size());
  std::vector<size_t> candidates(with_map.size(), 0);
  for (size_t m = 0; m < with_map.size(); ++m) {
    const int i = with_map[m];
    const DenseMap& di = maps[static_cast<size_t>(i)].depth;
    const DenseMap& ni = maps[static_cast<size_t>(i)].normal;
    const ViewMath& a = vm[static_cast<size_t>(i)];
    rows[m].resize(static_cast<size_t>(di.height));
    std::vector<size_t> row_candidates(static_cast<size_t>(di.height), 0);
    ParallelFor(di.height, [&](int y) {
      auto& out = rows[m][static_cast<size_t>(y)];
      for (int x = 0; x < di.width; ++x) {
        const float d = di.At(y, x);
        if (d <= 0) continue;
        ++row_candidates[static_cast<size_t>(y)];
        const Eigen::Vector3f xc(d * (x + 0.5f - a.cx) / a.fx, d * (y + 0.5f - a.cy) / a.fy, d);
        const Eigen::Vector3f xw = a.r.transpose() * (xc - a.t);
        const Eigen::Vector3f nc(ni.At(y, x, 0), ni.At(y, x, 1), ni.At(y, x, 2));
        const Eigen::Vector3f nw = a.r.transpose() * nc;
        Eigen::Vector3f sum_p = xw, sum_n = nw;
        float sum_i = views[static_cast<size_t>(i)].grey.at<float>(y, x);
        int agree = 1, visible = 1;
        for (int j : with_map) {
          if (j == i) continue;
          const ViewMath& b = vm[static_cast<size_t>(j)];
          const DenseMap& dj = maps[static_cast<size_t>(j)].depth;
          const Eigen::Vector3f xj = b.r * xw + b.t;
          if (xj.z() <= 0) continue;
          const int u = static_cast<int>(std::floor(b.fx * xj.x() / xj.z() + b.cx));
          const int v = static_cast<int>(std::floor(b.fy * xj.y() / xj.z() + b.cy));
          if (u < 0 || v < 0 || u >= dj.width || v >= dj.height) continue;
          ++visible;
          const float dd = dj.At(v, u);
          if (dd <= 0) continue;
          if (std::abs(xj.z() - dd) > o.max_depth_diff * dd) continue;
          const DenseMap& nj = maps[static_cast<size_t>(j)].normal;
          const Eigen::Vector3f nwj = b.r.transpose() * Eigen::Vector3f(nj.At(v, u, 0), nj.At(v, u, 1), nj.At(v, u, 2));
          if (nwj.dot(nw) < cos_normal) continue;
          const Eigen::Vector3f back_c(dd * (u + 0.5f - b.cx) / b.fx, dd * (v + 0.5f - b.cy) / b.fy, dd);
          const Eigen::Vector3f back_w = b.r.transpose() * (back_c - b.t);
          const Eigen::Vector3f back_i = a.r * back_w + a.t;
          if (back_i.z() <= 0) continue;
          const float px = a.fx * back_i.x() / back_i.z() + a.cx, py = a.fy * back_i.y() / back_i.z() + a.cy;
          if (std::hypot(px - (x + 0.5f), py - (y + 0.5f)) > o.max_reproj_px) continue;
          ++agree;
          sum_p += back_w;
          sum_n += nwj;
          sum_i += views[static_cast<size_t>(j)].grey.at<float>(v, u);
        }
        if (agree < o.min_views) continue;
        FusedPointCloudRow p;
        p.position = sum_p / static_cast<float>(agree);
        p.normal = sum_n.normalized();
        p.intensity = sum_i / static_cast<float>(agree);
        p.views = agree;
        p.confidence = static_cast<float>(agree) / static_cast<float>(visible);
        out.push_back(p);
      }
    });
    for (size_t c : row_candidates) candidates[m] += c;
  }
  std::vector<FusedPointCloudRow> points;
  for (size_t m = 0; m < rows.size(); ++m) {
    rep.candidates += candidates[m];
    for (auto& r : rows[m]) points.insert(points.end(), r.begin(), r.end());
  }
  rep.consistent = points.size();
  return CleanFusedPoints(std::move(points), workspace, o, &rep);
}

PlyCloud CleanFusedPoints(std::vector<FusedPointCloudRow> points, const std::optional<Workspace>& workspace,
                          const FusionOptions& o, FusionReport* report) {
  FusionReport local;
  FusionReport& rep = report ? *report : local;
  if (rep.candidates == 0) rep.candidates = rep.consistent = points.size();

  // Every view that agrees on a surface point emits it once: merge on a fine voxel grid.
  if (o.voxel_m > 0) {
    struct Sum {
      Eigen::Vector3d p = Eigen::Vector3d::Zero(), n = Eigen::Vector3d::Zero();
      double intensity = 0, confidence = 0;
      int views = 0, count = 0;
    };
    std::unordered_map<VoxelKey, Sum, VoxelHash> voxels;
    const double inv = 1.0 / o.voxel_m;
    for (const auto& p : points) {
      const VoxelKey key = VoxelKey::Of(p.position.x(), p.position.y(), p.position.z(), inv);
      Sum& s = voxels[key];
      s.p += p.position.cast<double>();
      s.n += p.normal.cast<double>();
      s.intensity += p.intensity;
      s.confidence += p.confidence;
      s.views = std::max(s.views, p.views);
      ++s.count;
    }
    std::vector<std::pair<VoxelKey, Sum>> sorted(voxels.begin(), voxels.end());
    std::sort(sorted.begin(), sorted.end(), [](const auto& a, const auto& b) {
      return std::tie(a.first.z, a.first.y, a.first.x) < std::tie(b.first.z, b.first.y, b.first.x);
    });
    points.clear();
    for (const auto& [key, s] : sorted) {
      FusedPointCloudRow p;
      p.position = (s.p / s.count).cast<float>();
      p.normal = s.n.normalized().cast<float>();
      p.intensity = static_cast<float>(s.intensity / s.count);
      p.confidence = static_cast<float>(s.confidence / s.count);
      p.views = s.views;
      points.push_back(p);
    }
  }
  rep.after_voxel = points.size();
  if (workspace) {
    const Eigen::Vector3f lo = workspace->min.cast<float>(), hi = workspace->max.cast<float>();
    points.erase(std::remove_if(points.begin(), points.end(),
                                [&](const FusedPointCloudRow& p) { return (p.position.array() < lo.array()).any() || (p.position.array() > hi.array()).any(); }),
                 points.end());
  }
  rep.after_workspace = points.size();
  if (o.outlier_sigma > 0 && points.size() > static_cast<size_t>(o.outlier_neighbours) + 1) {
    auto cloud = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    cloud->reserve(points.size());
    for (const auto& p : points) cloud->push_back(pcl::PointXYZ(p.position.x(), p.position.y(), p.position.z()));
    pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor;
    sor.setInputCloud(cloud);
    sor.setMeanK(o.outlier_neighbours);
    sor.setStddevMulThresh(o.outlier_sigma);
    pcl::Indices kept;
    sor.filter(kept);
    std::vector<FusedPointCloudRow> filtered;
    filtered.reserve(kept.size());
    for (const auto k : kept) filtered.push_back(points[static_cast<size_t>(k)]);
    points.swap(filtered);
  }
  rep.points = points.size();

  std::vector<Eigen::Vector3d> positions, normals;
  std::vector<double> grey, views_col, confidence;
  for (const auto& p : points) {
    positions.push_back(p.position.cast<double>());
    normals.push_back(p.normal.cast<double>());
    grey.push_back(std::clamp(std::round(p.intensity), 0.0f, 255.0f));
    views_col.push_back(std::min(p.views, 255));
    confidence.push_back(p.confidence);
  }
  PlyCloud cloud;
  SetPointColumns(cloud, positions, normals);
  // The pod's images are grey: red = green = blue = intensity, so colour readers work too.
  cloud.SetColumn("red", PlyType::kUInt8, grey);
  cloud.SetColumn("green", PlyType::kUInt8, grey);
  cloud.SetColumn("blue", PlyType::kUInt8, grey);
  cloud.SetColumn("intensity", PlyType::kUInt8, std::move(grey));
  cloud.SetColumn("views", PlyType::kUInt8, std::move(views_col));
  cloud.SetColumn("confidence", PlyType::kFloat32, std::move(confidence));
  return cloud;
}

}  // namespace phenopod
