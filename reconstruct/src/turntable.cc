#include "phenopod/reconstruct/turntable.h"

#include <pcl/common/io.h>
#include <pcl/filters/radius_outlier_removal.h>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/icp.h>
#include <pcl/registration/transformation_estimation_point_to_plane.h>
#include <pcl/registration/warp_point_rigid_3d.h>

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <numeric>
#include <bit>
#include <tuple>
#include <cmath>
#include <unordered_map>

#include "phenopod/core/camera_model.h"
#include "phenopod/core/error.h"
#include "phenopod/core/voxel_key.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/parallel.h"
#include "phenopod/core/ply_vectors.h"
#include "phenopod/reconstruct/ingest.h"

namespace phenopod {

void TurntableOptions::Declare(OptionSet& s) {
  s.Add("turntable.min_depth_m", &min_depth_m, "depth readings nearer than this are ignored, m", GreaterThan(0.0));
  s.Add("turntable.max_depth_m", &max_depth_m, "depth readings farther than this are ignored, m", GreaterThan(0.0));
  s.AddOrdered("turntable.min_depth_m", &min_depth_m, "turntable.max_depth_m", &max_depth_m, /*strict=*/true);
  s.Add("turntable.icp_voxel_m", &icp_voxel_m, "frames are thinned to this voxel size for ICP, m", InRange(0.0005, 0.05));
  s.Add("turntable.icp_max_distance_m", &icp_max_distance_m, "ICP ignores correspondences farther apart, m", InRange(0.001, 0.2));
  s.Add("turntable.icp_iterations", &icp_iterations, "ICP iterations per frame", InRange(1, 1000));
  s.AddChoice("turntable.icp_motion", &icp_motion,
              {{"turntable", TurntableMotion::kTurntable}, {"rigid", TurntableMotion::kRigid}},
              "what ICP may correct: turntable = yaw about the axis and an x/y shift; rigid = 6 DOF");
  s.Add("turntable.fusion_voxel_m", &fusion_voxel_m, "voxel size of the fused cloud, m", InRange(0.0002, 0.05));
  s.Add("turntable.outlier_neighbours", &outlier_neighbours, "statistical outlier removal (fused cloud and each frame): neighbours", InRange(2, 200));
  s.Add("turntable.outlier_sigma", &outlier_sigma, "fused cloud, statistical outlier removal: threshold in sd (0 = off)", InRange(0.0, 10.0));
  s.Add("turntable.frame_outlier_sigma", &frame_outlier_sigma,
        "each frame before ICP and fusion, statistical outlier removal: threshold in sd (0 = off)", InRange(0.0, 10.0));
  s.Add("turntable.radius_outlier_m", &radius_outlier_m, "fused cloud, radius outlier removal: radius, m (0 = off)", InRange(0.0, 0.05));
  s.Add("turntable.radius_min_neighbours", &radius_min_neighbours, "fused cloud, radius outlier removal: neighbours needed within the radius", InRange(1, 1000));
}

void TurntableOptions::Check() const {
  CheckDeclared(*this);
  // The fused cloud holds one point per voxel: a radius under two voxels holds at most the 8
  // face and edge neighbours of a flat surface, and a higher count would empty the cloud.
  if (radius_outlier_m > 0 && radius_outlier_m < 2 * fusion_voxel_m)
    throw UsageError(fmt::format("reconstruct.turntable.radius_outlier_m = {} must be 0 (off) or at least two "
                                 "fusion voxels ({} m): the fused cloud has one point per voxel",
                                 radius_outlier_m, 2 * fusion_voxel_m));
}

Json TurntableResult::Figures() const {
  Json frames_json = Json::array();
  size_t registered = 0;
  for (const auto& f : frames) {
    frames_json.push_back({{"capture", f.capture}, {"points", f.points}, {"registered", f.registered},
                           {"icp_fitness_m2", f.icp_fitness_m2}, {"correction_deg", f.correction_deg},
                           {"correction_m", f.correction_m}, {"note", f.note}});
    registered += f.registered;
  }
  return {{"method", "turntable_icp"}, {"points", cloud.size()}, {"frames", frames.size()},
          {"frames_registered", registered}, {"frame_reports", frames_json}};
}

namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZRGBNormal>;
using IcpCloud = pcl::PointCloud<pcl::PointNormal>;

// PCL's statistical outlier removal as indices; every point when it is off (sigma 0) or the
// cloud has too few points for k neighbours.
template <typename Point>
pcl::Indices StatisticalInliers(const typename pcl::PointCloud<Point>::ConstPtr& cloud, int k, double sigma) {
  pcl::Indices kept;
  if (sigma > 0 && cloud->size() > static_cast<size_t>(k) + 1) {
    pcl::StatisticalOutlierRemoval<Point> sor;
    sor.setInputCloud(cloud);
    sor.setMeanK(k);
    sor.setStddevMulThresh(sigma);
    sor.filter(kept);
  } else {
    kept.resize(cloud->size());
    std::iota(kept.begin(), kept.end(), 0);
  }
  return kept;
}

constexpr double kPi = 3.14159265358979323846;

Eigen::Matrix4d RotationZ(double degrees) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(degrees * kPi / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return m;
}

// A frame's points in the world frame, with normals from its pixel neighbours (organized
// cross product, oriented towards the camera), cropped to the workspace.
Cloud::Ptr FrameCloud(const RgbdFrame& f, const Eigen::Matrix4d& world_from_camera, const Scan& scan,
                      const TurntableOptions& o) {
  auto cloud = std::make_shared<Cloud>();
  const Eigen::Matrix3d r = world_from_camera.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = world_from_camera.topRightCorner<3, 1>();
  auto at = [&](int row, int col) { return Eigen::Vector3d(f.x[row * f.width + col], f.y[row * f.width + col], f.z[row * f.width + col]); };
  for (int row = 1; row + 1 < f.height; ++row) {
    for (int col = 1; col + 1 < f.width; ++col) {
      const size_t i = static_cast<size_t>(row) * f.width + col;
      if (!f.Valid(i) || f.z[i] < o.min_depth_m || f.z[i] > o.max_depth_m) continue;
      const Eigen::Vector3d p = at(row, col);
      // A thin stem is only a few pixels wide at turntable distance, and the sensor drops its
      // edge pixels, so a central difference (both neighbours valid) would lose most of it.
      // Fall back to a one-sided difference where one neighbour is missing or across a depth
      // jump (such a neighbour gives a meaningless normal).
      const double jump = 0.05 * p.z();
      auto tangent = [&](int dr, int dc, Eigen::Vector3d& out) {
        const size_t before = i - static_cast<size_t>(dr * f.width + dc), after = i + static_cast<size_t>(dr * f.width + dc);
        const bool has_before = f.Valid(before) && (at(row - dr, col - dc) - p).norm() <= jump;
        const bool has_after = f.Valid(after) && (at(row + dr, col + dc) - p).norm() <= jump;
        if (has_before && has_after) out = at(row + dr, col + dc) - at(row - dr, col - dc);
        else if (has_after) out = at(row + dr, col + dc) - p;
        else if (has_before) out = p - at(row - dr, col - dc);
        else return false;
        return true;
      };
      Eigen::Vector3d across, down;
      if (!tangent(0, 1, across) || !tangent(1, 0, down)) continue;
      Eigen::Vector3d n = across.cross(down);
      if (n.norm() < 1e-12) continue;
      n.normalize();
      if (n.dot(p) > 0) n = -n;  // towards the camera at the origin
      const Eigen::Vector3d w = r * p + t;
      if (scan.workspace && ((w.array() < scan.workspace->min.array()).any() || (w.array() > scan.workspace->max.array()).any())) continue;
      const Eigen::Vector3d wn = r * n;
      pcl::PointXYZRGBNormal q;
      q.x = static_cast<float>(w.x()); q.y = static_cast<float>(w.y()); q.z = static_cast<float>(w.z());
      q.normal_x = static_cast<float>(wn.x()); q.normal_y = static_cast<float>(wn.y()); q.normal_z = static_cast<float>(wn.z());
      q.r = f.red[i]; q.g = f.green[i]; q.b = f.blue[i];
      cloud->push_back(q);
    }
  }
  return cloud;
}

IcpCloud::Ptr ThinPoints(const IcpCloud::Ptr& in, double voxel) {
  pcl::VoxelGrid<pcl::PointNormal> grid;
  grid.setInputCloud(in);
  grid.setLeafSize(static_cast<float>(voxel), static_cast<float>(voxel), static_cast<float>(voxel));
  auto out = std::make_shared<IcpCloud>();
  grid.filter(*out);
  // VoxelGrid averages normals without renormalising them.
  for (auto& p : *out) {
    const float norm = Eigen::Vector3f(p.normal_x, p.normal_y, p.normal_z).norm();
    if (norm > 0) {
      p.normal_x /= norm;
      p.normal_y /= norm;
      p.normal_z /= norm;
    }
  }
  return out;
}

IcpCloud::Ptr Thin(const Cloud& cloud, double voxel) {
  auto xyzn = std::make_shared<IcpCloud>();
  pcl::copyPointCloud(cloud, *xyzn);
  return ThinPoints(xyzn, voxel);
}

struct VoxelSum {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();
  Eigen::Vector3d colour = Eigen::Vector3d::Zero();
  uint64_t frames = 0;  // bit per frame (turntables take far fewer than 64)
  int count = 0;
};

}  // namespace

Eigen::Matrix4d NominalWorldFromCamera(const Capture& capture, const RigCamera& camera) {
  return RotationZ(-*capture.turntable_deg) * *camera.pod_from_camera;
}

TurntableResult FuseTurntable(const Scan& scan, const TurntableOptions& o) {
  const RigCamera& camera = scan.rig->cameras.front();
  if (!camera.params)
    throw InputError(scan.rig->file, "camera '" + camera.name + "' has no params: the intrinsics are needed to turn depth into points");
  if (!camera.pod_from_camera)
    throw InputError(scan.rig->file, "camera '" + camera.name + "' has no pod_from_camera: a turntable rig needs the camera's pose "
                                     "in the turntable frame (z along the axis), from its calibration; without it the axis is unknown");
  if (scan.captures.size() > 64) throw InputError(scan.file, "more than 64 turntable frames are not supported");
  const CameraIntrinsics intrinsics = IntrinsicsOf(camera);
  TurntableResult result;
  std::vector<Cloud::Ptr> clouds(scan.captures.size());
  result.world_from_camera.resize(scan.captures.size());
  result.frames.resize(scan.captures.size());
  ParallelFor(static_cast<int>(scan.captures.size()), [&](int k) {
    const Capture& c = scan.captures[k];
    result.world_from_camera[k] = NominalWorldFromCamera(c, camera);
    clouds[k] = FrameCloud(ReadRgbdFrame(c, intrinsics), result.world_from_camera[k], scan, o);
    // Within one frame the depth noise lies along the view ray, across a surface the camera sees
    // face-on, so the filter takes as many points from in front of the surface as from behind it;
    // on the fused cloud it takes more of the points pushed off a convex stem than into it.
    if (o.frame_outlier_sigma > 0) {
      auto kept = std::make_shared<Cloud>();
      pcl::copyPointCloud(*clouds[k], StatisticalInliers<pcl::PointXYZRGBNormal>(clouds[k], o.outlier_neighbours, o.frame_outlier_sigma), *kept);
      clouds[k] = kept;
    }
    result.frames[k].capture = c.id;
    result.frames[k].points = clouds[k]->size();
  });

  // Frame 0 anchors the world frame; each later frame is aligned to the model built so far.
  IcpCloud::Ptr model;
  for (size_t k = 0; k < clouds.size(); ++k) {
    TurntableFrameReport& report = result.frames[k];
    if (clouds[k]->size() < 100) {
      report.note = "fewer than 100 depth points inside the workspace";
      spdlog::warn("turntable frame {}: {}; skipped", report.capture, report.note);
      continue;
    }
    const IcpCloud::Ptr thin = Thin(*clouds[k], o.icp_voxel_m);
    if (!model) {
      model = thin;
      report.registered = true;
      report.note = "reference frame";
      continue;
    }
    // A pot and soil are symmetric about the axis, so unconstrained ICP slides frames around it;
    // measured on simulated scans, 6-DOF ICP made the poses worse than the nominal ones, while
    // the turntable model (x, y, yaw; PCL's WarpPointRigid3D with point-to-plane LM) improves them.
    pcl::IterativeClosestPoint<pcl::PointNormal, pcl::PointNormal> icp;
    using PointToPlane = pcl::registration::TransformationEstimationPointToPlane<pcl::PointNormal, pcl::PointNormal>;
    if (o.icp_motion == TurntableMotion::kTurntable) {
      auto estimation = std::make_shared<PointToPlane>();
      estimation->setWarpFunction(std::make_shared<pcl::registration::WarpPointRigid3D<pcl::PointNormal, pcl::PointNormal>>());
      icp.setTransformationEstimation(estimation);
    } else {
      icp.setTransformationEstimation(std::make_shared<PointToPlane>());
    }
    icp.setInputSource(thin);
    icp.setInputTarget(model);
    icp.setMaxCorrespondenceDistance(o.icp_max_distance_m);
    icp.setMaximumIterations(o.icp_iterations);
    icp.setTransformationEpsilon(1e-10);
    IcpCloud aligned;
    icp.align(aligned);
    if (!icp.hasConverged()) {
      report.note = "ICP did not converge";
      spdlog::warn("turntable frame {}: {}; skipped", report.capture, report.note);
      continue;
    }
    // PCL accumulates the transform in float: its rotation is orthonormal only to ~1e-6, and
    // the frame poses must be rigid (SparseImage refuses a scale or shear), so project it back
    // onto a rotation.
    Eigen::Matrix4d correction = icp.getFinalTransformation().cast<double>();
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(correction.topLeftCorner<3, 3>(), Eigen::ComputeFullU | Eigen::ComputeFullV);
    correction.topLeftCorner<3, 3>() = svd.matrixU() * svd.matrixV().transpose();
    report.registered = true;
    report.icp_fitness_m2 = icp.getFitnessScore(o.icp_max_distance_m);
    report.correction_deg = Eigen::AngleAxisd(Eigen::Matrix3d(correction.topLeftCorner<3, 3>())).angle() * 180.0 / kPi;
    report.correction_m = correction.topRightCorner<3, 1>().norm();
    result.world_from_camera[k] = correction * result.world_from_camera[k];
    pcl::transformPointCloudWithNormals(*clouds[k], *clouds[k], correction.cast<float>());
    *model += aligned;
    model = ThinPoints(model, o.icp_voxel_m);
  }

  // Fusion: a voxel average of every registered frame; `views` counts the frames that saw a voxel.
  std::unordered_map<VoxelKey, VoxelSum, VoxelHash> voxels;
  const double inv = 1.0 / o.fusion_voxel_m;
  for (size_t k = 0; k < clouds.size(); ++k) {
    if (!result.frames[k].registered) continue;
    for (const auto& p : *clouds[k]) {
      const VoxelKey key = VoxelKey::Of(p.x, p.y, p.z, inv);
      VoxelSum& v = voxels[key];
      v.position += Eigen::Vector3d(p.x, p.y, p.z);
      v.normal += Eigen::Vector3d(p.normal_x, p.normal_y, p.normal_z);
      v.colour += Eigen::Vector3d(p.r, p.g, p.b);
      v.frames |= uint64_t{1} << k;
      ++v.count;
    }
  }
  size_t registered = 0;
  for (const auto& f : result.frames) registered += f.registered;
  if (voxels.empty() || registered == 0)
    throw InputError(scan.file, "no turntable frame gave depth points inside the workspace; nothing to fuse");

  // Deterministic output order: sort voxels by key.
  std::vector<std::pair<VoxelKey, VoxelSum>> sorted(voxels.begin(), voxels.end());
  std::sort(sorted.begin(), sorted.end(), [](const auto& a, const auto& b) {
    return std::tie(a.first.z, a.first.y, a.first.x) < std::tie(b.first.z, b.first.y, b.first.x);
  });
  auto fused = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  fused->reserve(sorted.size());
  for (const auto& [key, v] : sorted) {
    const Eigen::Vector3d p = v.position / v.count;
    fused->push_back(pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())));
  }
  pcl::Indices kept = StatisticalInliers<pcl::PointXYZ>(fused, o.outlier_neighbours, o.outlier_sigma);
  // A radius well above the noise counts neighbours over the whole local surface, about as many
  // for a point pushed off the stem as for one pushed into it, and only isolated ones fail.
  if (o.radius_outlier_m > 0) {
    auto indices = std::make_shared<pcl::Indices>(kept);
    pcl::RadiusOutlierRemoval<pcl::PointXYZ> ror;
    ror.setInputCloud(fused);
    ror.setIndices(indices);
    ror.setRadiusSearch(o.radius_outlier_m);
    ror.setMinNeighborsInRadius(o.radius_min_neighbours);
    ror.filter(kept);
  }

  if (kept.empty())
    throw InputError(scan.file, fmt::format("the outlier filters removed all {} fused points (reconstruct.turntable."
                                            "outlier_sigma {}, radius_outlier_m {}, radius_min_neighbours {})",
                                            fused->size(), o.outlier_sigma, o.radius_outlier_m, o.radius_min_neighbours));
  std::vector<Eigen::Vector3d> positions, normals;
  std::vector<double> red, green, blue, views, confidence;
  for (const auto index : kept) {
    const VoxelSum& v = sorted[static_cast<size_t>(index)].second;
    const Eigen::Vector3d p = v.position / v.count;
    Eigen::Vector3d n = v.normal;
    n = n.norm() > 0 ? Eigen::Vector3d(n.normalized()) : Eigen::Vector3d::UnitZ();
    const int seen = __builtin_popcountll(v.frames);
    positions.push_back(p);
    normals.push_back(n);
    red.push_back(std::round(v.colour.x() / v.count));
    green.push_back(std::round(v.colour.y() / v.count));
    blue.push_back(std::round(v.colour.z() / v.count));
    views.push_back(seen);
    confidence.push_back(static_cast<double>(seen) / static_cast<double>(registered));
  }
  SetPointColumns(result.cloud, positions, normals);
  result.cloud.SetColumn("red", PlyType::kUInt8, std::move(red));
  result.cloud.SetColumn("green", PlyType::kUInt8, std::move(green));
  result.cloud.SetColumn("blue", PlyType::kUInt8, std::move(blue));
  result.cloud.SetColumn("views", PlyType::kUInt8, std::move(views));
  result.cloud.SetColumn("confidence", PlyType::kFloat32, std::move(confidence));
  return result;
}

}  // namespace phenopod
