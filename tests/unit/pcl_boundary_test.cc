// The PCL boundary under AddressSanitizer (tests/CMakeLists.txt: pcl_boundary_asan_test).
//
// This file is built with our flags (C++17, EIGEN_HAS_CXX17_OVERALIGN=0) and -fsanitize=address,
// against Debian's PCL 1.13 built as C++14 without the sanitizer. Memory crosses the boundary in
// both directions:
//   (a) clouds and search trees filled or built inside PCL's compiled code and freed in our
//       scope;
//   (b) clouds with Eigen-aligned point types made by us (std::make_shared, pcl::make_shared) and
//       handed to PCL objects that keep the last shared_ptr, so PCL's side frees them; Eigen
//       fixed-size members in our heap structs; ModelCoefficients and PointIndices passed across.
// An alignment or allocator mismatch shows up as an ASan report (alloc-dealloc mismatch, bad
// free, heap overflow). Each test also checks that PCL computed the known answer.

// Eigen decides at compile time whether malloc is already 16-byte aligned. For glibc x86-64 it
// says yes, and then frees Eigen's heap blocks with plain free(). Under AddressSanitizer
// (__SANITIZE_ADDRESS__) it says no, and uses handmade_aligned_malloc instead, which offsets the
// block. PCL's .so then binds to our out-of-line Eigen::internal::aligned_malloc (the
// executable's copy interposes) but frees inline with plain free(). The result is an ASan
// "bad-free" in pcl::RandomSampleConsensus::computeModel on memory PCL itself allocated. Our
// normal (unsanitized) build and Debian's PCL both use the glibc answer, so this file pins it to
// match them. ASan's malloc is 16-byte aligned too (checked by AsanMallocIsSixteenByteAligned).
// The same mismatch would hit any TU whose Eigen alignment settings differ from PCL's
// (-march=native/AVX: EIGEN_DEFAULT_ALIGN_BYTES 32), which is why DESIGN.md forbids it.
// tests/CMakeLists.txt defines EIGEN_MALLOC_ALREADY_ALIGNED=1 for this target.

#include <gtest/gtest.h>
#include <pcl/ModelCoefficients.h>
#include <pcl/PointIndices.h>
#include <pcl/common/centroid.h>
#include <pcl/common/transforms.h>
#include <pcl/conversions.h>
#include <pcl/features/fpfh.h>
#include <pcl/features/normal_3d.h>
#include <pcl/filters/extract_indices.h>
#include <pcl/filters/filter.h>
#include <pcl/filters/project_inliers.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/io/pcd_io.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/make_shared.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>
#include <pcl/segmentation/region_growing.h>
#include <pcl/segmentation/sac_segmentation.h>
#include <unistd.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <Eigen/StdVector>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <memory>
#include <random>
#include <set>
#include <string>
#include <tuple>
#include <vector>

namespace {

namespace fs = std::filesystem;

// Sums of a handful of float coordinates (centroids, transforms): a few float ulps at unit scale.
constexpr double kFloatTolerance = 1e-5;
// Squared distances from FLANN against our brute force, both in float at unit scale.
constexpr double kSquaredDistanceTolerance = 1e-6;
// Normals of exactly planar, noise-free points: the eigen solve leaves float-level error.
constexpr double kNormalTolerance = 1e-4;
// Curvature (smallest eigenvalue share) of exactly planar points.
constexpr double kPlanarCurvature = 1e-5;
// FPFH sub-histograms are normalized to sum to 100 each, in float.
constexpr double kHistogramSumTolerance = 1e-2;
// Fitted plane coefficients for noise-free inliers, after PCL's least-squares refinement.
constexpr double kPlaneTolerance = 1e-4;

constexpr double kPi = 3.14159265358979323846;

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

// Points on a regular lattice: n^3 points at (offset + i * spacing) per axis.
Cloud::Ptr Lattice(int n, double spacing, double offset) {
  auto cloud = std::make_shared<Cloud>();
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k)
        cloud->push_back(pcl::PointXYZ(static_cast<float>(offset + i * spacing),
                                       static_cast<float>(offset + j * spacing),
                                       static_cast<float>(offset + k * spacing)));
  return cloud;
}

// An n x n grid on the plane z = a x + b y + c, spacing `spacing`, starting at (x0, y0).
Cloud::Ptr PlaneGrid(int n, double spacing, double a, double b, double c, double x0 = 0, double y0 = 0) {
  auto cloud = pcl::make_shared<Cloud>();
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      const double x = x0 + i * spacing;
      const double y = y0 + j * spacing;
      cloud->push_back(pcl::PointXYZ(static_cast<float>(x), static_cast<float>(y), static_cast<float>(a * x + b * y + c)));
    }
  return cloud;
}

TEST(PclBoundaryPremise, AsanMallocIsSixteenByteAligned) {
  // What EIGEN_MALLOC_ALREADY_ALIGNED=1 above relies on, under this process's allocator.
  std::vector<void*> blocks;
  for (size_t size = 1; size <= 4096; size = size * 3 / 2 + 1) {
    void* p = std::malloc(size);
    ASSERT_NE(p, nullptr);
    EXPECT_EQ(reinterpret_cast<std::uintptr_t>(p) % 16, 0u) << size;
    blocks.push_back(p);
  }
  for (void* p : blocks) std::free(p);
  static_assert(EIGEN_MALLOC_ALREADY_ALIGNED == 1, "must match Debian's PCL build");
}

class PclBoundaryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = std::string("phenopod_pcl_boundary_") + info->test_suite_name() + "_" + info->name() +
                       "_" + std::to_string(::getpid());
    std::replace_if(name.begin(), name.end(), [](char c) { return !std::isalnum(static_cast<unsigned char>(c)) && c != '_'; }, '_');
    dir_ = fs::temp_directory_path() / name;
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ignored;
    fs::remove_all(dir_, ignored);
  }
  fs::path dir_;
};

// ---------------------------------------------------------------------------------------------
// (a) Made by PCL, freed by us

TEST_F(PclBoundaryTest, VoxelGridFillsOurClouds) {
  // 20^3 points at (i + 0.5) * 0.05 in [0, 1): each 0.1 voxel holds a 2 x 2 x 2 block, and its
  // centroid is the voxel centre (j + 0.5) * 0.1. No coordinate lies near a voxel boundary.
  Cloud::Ptr input = Lattice(20, 0.05, 0.025);
  ASSERT_EQ(input->size(), 8000u);
  Cloud on_stack;
  auto on_heap = pcl::make_shared<Cloud>();
  {
    pcl::VoxelGrid<pcl::PointXYZ> grid;
    grid.setInputCloud(input);
    grid.setLeafSize(0.1f, 0.1f, 0.1f);
    grid.filter(on_stack);
    grid.filter(*on_heap);
  }
  for (const Cloud* out : {&on_stack, on_heap.get()}) {
    ASSERT_EQ(out->size(), 1000u);
    std::set<std::tuple<int, int, int>> voxels;
    for (const auto& p : *out) {
      const int jx = static_cast<int>(std::floor(p.x / 0.1));
      const int jy = static_cast<int>(std::floor(p.y / 0.1));
      const int jz = static_cast<int>(std::floor(p.z / 0.1));
      EXPECT_NEAR(p.x, (jx + 0.5) * 0.1, kFloatTolerance);
      EXPECT_NEAR(p.y, (jy + 0.5) * 0.1, kFloatTolerance);
      EXPECT_NEAR(p.z, (jz + 0.5) * 0.1, kFloatTolerance);
      voxels.insert({jx, jy, jz});
    }
    EXPECT_EQ(voxels.size(), 1000u);  // every voxel once
  }
  on_heap.reset();  // PCL's filled vector freed by our shared_ptr
  input.reset();
}

TEST_F(PclBoundaryTest, LoadPcdFillsOurClouds) {
  pcl::PointCloud<pcl::PointNormal> written;
  std::mt19937 rng(1234);
  std::uniform_real_distribution<float> uniform(-1.0f, 1.0f);
  for (int i = 0; i < 300; ++i) {
    pcl::PointNormal p;
    p.x = uniform(rng);
    p.y = uniform(rng);
    p.z = uniform(rng);
    Eigen::Vector3f n(uniform(rng), uniform(rng), uniform(rng));
    n.normalize();
    p.normal_x = n.x();
    p.normal_y = n.y();
    p.normal_z = n.z();
    p.curvature = std::abs(uniform(rng));
    written.push_back(p);
  }
  const std::string path = (dir_ / "cloud.pcd").string();
  ASSERT_EQ(pcl::io::savePCDFileBinaryCompressed(path, written), 0);

  auto heap = std::make_shared<pcl::PointCloud<pcl::PointNormal>>();
  pcl::PointCloud<pcl::PointNormal> stack;
  auto xyz = pcl::make_shared<Cloud>();
  ASSERT_EQ(pcl::io::loadPCDFile(path, *heap), 0);
  ASSERT_EQ(pcl::io::loadPCDFile(path, stack), 0);
  ASSERT_EQ(pcl::io::loadPCDFile(path, *xyz), 0);  // converted by PCL to another point type
  auto blob = std::make_shared<pcl::PCLPointCloud2>();
  ASSERT_EQ(pcl::io::loadPCDFile(path, *blob), 0);
  pcl::PointCloud<pcl::PointNormal> from_blob;
  pcl::fromPCLPointCloud2(*blob, from_blob);
  blob.reset();

  for (const auto* cloud : {heap.get(), &stack, &from_blob}) {
    ASSERT_EQ(cloud->size(), written.size());
    for (size_t i = 0; i < written.size(); ++i) {
      EXPECT_EQ((*cloud)[i].x, written[i].x);
      EXPECT_EQ((*cloud)[i].normal_z, written[i].normal_z);
      EXPECT_EQ((*cloud)[i].curvature, written[i].curvature);
    }
  }
  ASSERT_EQ(xyz->size(), written.size());
  for (size_t i = 0; i < written.size(); ++i) EXPECT_EQ((*xyz)[i].y, written[i].y);
  heap.reset();
  xyz.reset();
}

// Brute-force squared distances from q to every point, sorted.
std::vector<float> SortedSquaredDistances(const Cloud& cloud, const pcl::PointXYZ& q) {
  std::vector<float> d;
  for (const auto& p : cloud) d.push_back((p.getVector3fMap() - q.getVector3fMap()).squaredNorm());
  std::sort(d.begin(), d.end());
  return d;
}

template <typename Tree>
void CheckSearches(Tree& tree, const Cloud& cloud) {
  // Interior lattice point (5, 5, 5) * 0.1: itself, then its 6 face neighbours at 0.1.
  const pcl::PointXYZ centre(0.5f, 0.5f, 0.5f);
  pcl::Indices indices;
  std::vector<float> squared;
  ASSERT_EQ(tree.nearestKSearch(centre, 7, indices, squared), 7);
  EXPECT_NEAR(squared[0], 0.0, kSquaredDistanceTolerance);
  EXPECT_EQ(cloud[indices[0]].x, centre.x);
  for (int i = 1; i < 7; ++i) EXPECT_NEAR(squared[i], 0.01, kSquaredDistanceTolerance) << i;
  ASSERT_EQ(tree.radiusSearch(centre, 0.105, indices, squared), 7);
  ASSERT_EQ(tree.radiusSearch(centre, 0.145, indices, squared), 19);  // + 12 edge neighbours
  // Random queries against brute force (fixed seed).
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> uniform(-0.2f, 1.1f);
  for (int q = 0; q < 50; ++q) {
    const pcl::PointXYZ query(uniform(rng), uniform(rng), uniform(rng));
    const std::vector<float> expected = SortedSquaredDistances(cloud, query);
    ASSERT_EQ(tree.nearestKSearch(query, 5, indices, squared), 5);
    for (int i = 0; i < 5; ++i) EXPECT_NEAR(squared[i], expected[i], kSquaredDistanceTolerance) << q << " " << i;
    const double radius = 0.15;
    const auto within = std::count_if(expected.begin(), expected.end(),
                                      [&](float d) { return d <= radius * radius; });
    EXPECT_EQ(tree.radiusSearch(query, radius, indices, squared), static_cast<int>(within)) << q;
  }
}

TEST_F(PclBoundaryTest, SearchTreesBuiltByPclFreedByUs) {
  Cloud::Ptr cloud = Lattice(11, 0.1, 0.0);  // [0, 1] in steps of 0.1
  const Cloud copy = *cloud;
  {
    auto tree = std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
    tree->setInputCloud(cloud);
    CheckSearches(*tree, copy);
  }
  {
    auto flann = pcl::make_shared<pcl::KdTreeFLANN<pcl::PointXYZ>>();
    flann->setInputCloud(cloud);
    CheckSearches(*flann, copy);
    pcl::KdTreeFLANN<pcl::PointXYZ> on_stack;
    on_stack.setInputCloud(cloud);
    CheckSearches(on_stack, copy);
  }
  {
    // The tree keeps the last reference to the cloud and frees it when it goes.
    pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
    tree->setInputCloud(cloud);
    cloud.reset();
    CheckSearches(*tree, copy);
  }
}

// ---------------------------------------------------------------------------------------------
// (b) Made by us, kept and freed by PCL

// Unit normals of the plane z = a x + b y + c, oriented towards a viewpoint at the origin.
void ExpectPlaneNormals(const pcl::PointCloud<pcl::Normal>& normals, const Cloud& cloud, double a, double b) {
  const Eigen::Vector3d expected = Eigen::Vector3d(-a, -b, 1).normalized();
  ASSERT_EQ(normals.size(), cloud.size());
  for (size_t i = 0; i < normals.size(); ++i) {
    const Eigen::Vector3d n(normals[i].normal_x, normals[i].normal_y, normals[i].normal_z);
    ASSERT_TRUE(n.allFinite()) << i;
    EXPECT_NEAR(n.norm(), 1.0, kNormalTolerance) << i;
    EXPECT_NEAR(std::abs(n.dot(expected)), 1.0, kNormalTolerance) << i;
    const Eigen::Vector3d to_viewpoint = -cloud[i].getVector3fMap().cast<double>();
    EXPECT_GT(n.dot(to_viewpoint), 0.0) << i;
    EXPECT_LT(normals[i].curvature, kPlanarCurvature) << i;
  }
}

TEST_F(PclBoundaryTest, NormalEstimationKeepsTheLastReference) {
  constexpr double kA = 0.3, kB = -0.2, kC = 1.0;
  Cloud::Ptr cloud = PlaneGrid(30, 0.02, kA, kB, kC);
  const Cloud copy = *cloud;
  auto normals = pcl::make_shared<pcl::PointCloud<pcl::Normal>>();
  {
    auto estimation = std::make_shared<pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal>>();
    auto tree = pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
    estimation->setInputCloud(cloud);
    estimation->setSearchMethod(tree);
    estimation->setKSearch(10);
    cloud.reset();  // the estimator and the tree now hold the only references
    tree.reset();
    estimation->compute(*normals);
  }  // the estimator goes, freeing our cloud and tree
  ExpectPlaneNormals(*normals, copy, kA, kB);

  // The same from a raw new, handed to PCL's Ptr, and with a heap Eigen result.
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal>::Ptr raw(new pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal>);
  raw->setInputCloud(pcl::make_shared<Cloud>(copy));
  raw->setRadiusSearch(0.05);
  auto normals_2 = std::make_shared<pcl::PointCloud<pcl::Normal>>();
  raw->compute(*normals_2);
  ExpectPlaneNormals(*normals_2, copy, kA, kB);
  auto plane = std::make_unique<Eigen::Vector4f>();
  float curvature = -1;
  pcl::Indices all(copy.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<pcl::index_t>(i);
  ASSERT_TRUE(raw->computePointNormal(copy, all, *plane, curvature));
  const Eigen::Vector3f n = plane->head<3>();
  EXPECT_NEAR(std::abs(n.cast<double>().dot(Eigen::Vector3d(-kA, -kB, 1).normalized())), 1.0, kNormalTolerance);
  // The plane passes through (0, 0, c): n . (0, 0, c) + d = 0.
  EXPECT_NEAR(n.z() * kC + (*plane)[3], 0.0, kNormalTolerance);
  EXPECT_LT(curvature, kPlanarCurvature);
  raw.reset();
}

TEST_F(PclBoundaryTest, FpfhOnOurCloudAndNormals) {
  Cloud::Ptr cloud = PlaneGrid(15, 0.02, 0.0, 0.0, 1.0);
  auto normals = std::make_shared<pcl::PointCloud<pcl::Normal>>();
  {
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> estimation;
    estimation.setInputCloud(cloud);
    estimation.setKSearch(8);
    estimation.compute(*normals);
  }
  auto features = pcl::make_shared<pcl::PointCloud<pcl::FPFHSignature33>>();
  {
    auto fpfh = std::make_shared<pcl::FPFHEstimation<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33>>();
    fpfh->setInputCloud(cloud);
    fpfh->setInputNormals(normals);
    fpfh->setSearchMethod(pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
    fpfh->setRadiusSearch(0.05);
    cloud.reset();
    normals.reset();
    fpfh->compute(*features);
  }
  ASSERT_EQ(features->size(), 225u);
  for (size_t i = 0; i < features->size(); ++i) {
    const float* h = (*features)[i].histogram;
    for (int sub = 0; sub < 3; ++sub) {
      double sum = 0;
      for (int b = 0; b < 11; ++b) {
        ASSERT_TRUE(std::isfinite(h[sub * 11 + b])) << i;
        sum += h[sub * 11 + b];
      }
      EXPECT_NEAR(sum, 100.0, kHistogramSumTolerance) << "point " << i << " sub-histogram " << sub;
    }
  }
}

TEST_F(PclBoundaryTest, RegionGrowingSeparatesTwoPlanes) {
  // Two parallel 20 x 20 planes, 1 apart: 8 nearest neighbours never cross between them.
  auto cloud = std::make_shared<Cloud>();
  *cloud += *PlaneGrid(20, 0.05, 0, 0, 0.0);
  *cloud += *PlaneGrid(20, 0.05, 0, 0, 1.0);
  ASSERT_EQ(cloud->size(), 800u);
  auto tree = pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
  auto normals = pcl::make_shared<pcl::PointCloud<pcl::Normal>>();
  {
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> estimation;
    estimation.setInputCloud(cloud);
    estimation.setSearchMethod(tree);
    estimation.setKSearch(10);
    estimation.compute(*normals);
  }
  std::vector<pcl::PointIndices> clusters;
  {
    auto growing = std::make_shared<pcl::RegionGrowing<pcl::PointXYZ, pcl::Normal>>();
    growing->setMinClusterSize(50);
    growing->setMaxClusterSize(100000);
    growing->setSearchMethod(tree);
    growing->setNumberOfNeighbours(8);
    growing->setInputCloud(cloud);
    growing->setInputNormals(normals);
    growing->setSmoothnessThreshold(static_cast<float>(5.0 / 180.0 * kPi));
    growing->setCurvatureThreshold(1.0f);
    cloud.reset();
    tree.reset();
    normals.reset();
    growing->extract(clusters);
  }
  ASSERT_EQ(clusters.size(), 2u);
  std::sort(clusters.begin(), clusters.end(),
            [](const pcl::PointIndices& a, const pcl::PointIndices& b) {
              return *std::min_element(a.indices.begin(), a.indices.end()) <
                     *std::min_element(b.indices.begin(), b.indices.end());
            });
  for (size_t c = 0; c < 2; ++c) {
    ASSERT_EQ(clusters[c].indices.size(), 400u);
    for (auto index : clusters[c].indices) {
      EXPECT_GE(index, static_cast<pcl::index_t>(400 * c));
      EXPECT_LT(index, static_cast<pcl::index_t>(400 * (c + 1)));
    }
  }
}

TEST_F(PclBoundaryTest, SacSegmentationCoefficientsAndIndicesCrossBothWays) {
  // A 20 x 20 plane z = 0.5 and 50 outliers at z in [1, 2] (fixed seed); PCL's RANSAC seeds
  // itself with 12345 unless asked otherwise.
  auto cloud = pcl::make_shared<Cloud>();
  *cloud += *PlaneGrid(20, 0.05, 0, 0, 0.5);
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> xy(0.0f, 1.0f), z(1.0f, 2.0f);
  for (int i = 0; i < 50; ++i) cloud->push_back(pcl::PointXYZ(xy(rng), xy(rng), z(rng)));

  auto coefficients = std::make_shared<pcl::ModelCoefficients>();
  auto inliers = pcl::make_shared<pcl::PointIndices>();
  {
    pcl::SACSegmentation<pcl::PointXYZ> segmentation;
    segmentation.setOptimizeCoefficients(true);
    segmentation.setModelType(pcl::SACMODEL_PLANE);
    segmentation.setMethodType(pcl::SAC_RANSAC);
    segmentation.setDistanceThreshold(0.01);
    segmentation.setMaxIterations(500);
    segmentation.setInputCloud(cloud);
    segmentation.segment(*inliers, *coefficients);
  }
  ASSERT_EQ(coefficients->values.size(), 4u);
  const float sign = coefficients->values[2] > 0 ? 1.0f : -1.0f;
  EXPECT_NEAR(sign * coefficients->values[0], 0.0, kPlaneTolerance);
  EXPECT_NEAR(sign * coefficients->values[1], 0.0, kPlaneTolerance);
  EXPECT_NEAR(sign * coefficients->values[2], 1.0, kPlaneTolerance);
  EXPECT_NEAR(sign * coefficients->values[3], -0.5, kPlaneTolerance);
  ASSERT_EQ(inliers->indices.size(), 400u);
  for (size_t i = 0; i < 400; ++i) EXPECT_EQ(inliers->indices[i], static_cast<pcl::index_t>(i));

  // The outliers, through ExtractIndices holding our PointIndices, then projected onto the plane
  // by ProjectInliers holding our ModelCoefficients; both keep the last references.
  auto outliers = std::make_shared<Cloud>();
  auto projected = std::make_shared<Cloud>();
  {
    auto extract = std::make_shared<pcl::ExtractIndices<pcl::PointXYZ>>();
    extract->setInputCloud(cloud);
    extract->setIndices(inliers);
    extract->setNegative(true);
    auto project = std::make_shared<pcl::ProjectInliers<pcl::PointXYZ>>();
    project->setModelType(pcl::SACMODEL_PLANE);
    project->setModelCoefficients(coefficients);
    project->setInputCloud(outliers);
    const pcl::ModelCoefficients by_value = *coefficients;  // a copy crosses too
    cloud.reset();
    inliers.reset();
    coefficients.reset();
    extract->filter(*outliers);
    project->filter(*projected);
    EXPECT_EQ(by_value.values.size(), 4u);
  }
  ASSERT_EQ(outliers->size(), 50u);
  ASSERT_EQ(projected->size(), 50u);
  for (size_t i = 0; i < projected->size(); ++i) {
    EXPECT_GE((*outliers)[i].z, 1.0f);
    EXPECT_NEAR((*projected)[i].z, 0.5, kPlaneTolerance);
    EXPECT_NEAR((*projected)[i].x, (*outliers)[i].x, kPlaneTolerance);
  }
}

TEST_F(PclBoundaryTest, EuclideanClustersAfterRemovingNaN) {
  // Two 5^3 blobs at spacing 0.02, 1 apart, with NaN points among them. NaNs are removed first:
  // PCL 1.13's EuclideanClusterExtraction calls exit(0) when a radius search fails on one.
  auto raw = std::make_shared<Cloud>();
  *raw += *Lattice(5, 0.02, 0.0);
  *raw += *Lattice(5, 0.02, 1.0);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int i = 0; i < 10; ++i) raw->insert(raw->begin() + 25 * i, pcl::PointXYZ(nan, nan, nan));
  raw->is_dense = false;
  ASSERT_EQ(raw->size(), 260u);
  auto clean = pcl::make_shared<Cloud>();
  pcl::Indices kept;
  pcl::removeNaNFromPointCloud(*raw, *clean, kept);
  ASSERT_EQ(clean->size(), 250u);
  ASSERT_EQ(kept.size(), 250u);

  std::vector<pcl::PointIndices> clusters;
  {
    pcl::EuclideanClusterExtraction<pcl::PointXYZ> extraction;
    extraction.setClusterTolerance(0.03);
    extraction.setMinClusterSize(10);
    extraction.setMaxClusterSize(10000);
    extraction.setSearchMethod(std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
    extraction.setInputCloud(clean);
    clean.reset();
    extraction.extract(clusters);
  }
  ASSERT_EQ(clusters.size(), 2u);
  EXPECT_EQ(clusters[0].indices.size(), 125u);
  EXPECT_EQ(clusters[1].indices.size(), 125u);
}

// ---------------------------------------------------------------------------------------------
// Eigen fixed-size members in our heap structs

struct FrameState {
  Eigen::Matrix4f pose = Eigen::Matrix4f::Identity();
  Eigen::Vector4f centroid = Eigen::Vector4f::Zero();
  Cloud::Ptr cloud;
  pcl::ModelCoefficients::Ptr plane;
  pcl::PointIndices indices;
  PCL_MAKE_ALIGNED_OPERATOR_NEW
};

bool Aligned16(const void* p) { return reinterpret_cast<std::uintptr_t>(p) % 16 == 0; }

void UseFrameState(FrameState& state) {
  EXPECT_TRUE(Aligned16(&state.pose));
  EXPECT_TRUE(Aligned16(&state.centroid));
  state.cloud = Lattice(4, 0.25, 0.0);  // centroid (0.375, 0.375, 0.375)
  ASSERT_EQ(pcl::compute3DCentroid(*state.cloud, state.centroid), 64u);
  EXPECT_NEAR(state.centroid[0], 0.375, kFloatTolerance);
  EXPECT_NEAR(state.centroid[1], 0.375, kFloatTolerance);
  EXPECT_NEAR(state.centroid[2], 0.375, kFloatTolerance);
  EXPECT_NEAR(state.centroid[3], 1.0, kFloatTolerance);

  // A rotation of 90 degrees about z and a translation (1, 2, 3).
  Eigen::Affine3f transform = Eigen::Translation3f(1, 2, 3) * Eigen::AngleAxisf(static_cast<float>(kPi / 2), Eigen::Vector3f::UnitZ());
  state.pose = transform.matrix();
  auto moved = std::make_shared<Cloud>();
  pcl::transformPointCloud(*state.cloud, *moved, state.pose);
  ASSERT_EQ(moved->size(), state.cloud->size());
  for (size_t i = 0; i < moved->size(); ++i) {
    const auto& p = (*state.cloud)[i];
    EXPECT_NEAR((*moved)[i].x, 1 - p.y, kFloatTolerance);
    EXPECT_NEAR((*moved)[i].y, 2 + p.x, kFloatTolerance);
    EXPECT_NEAR((*moved)[i].z, 3 + p.z, kFloatTolerance);
  }
  state.plane = pcl::make_shared<pcl::ModelCoefficients>();
  state.plane->values = {0, 0, 1, -0.375f};
  state.indices.indices = {0, 1, 2};
  // PCL copies our indices into its filter, then our struct goes.
  pcl::ExtractIndices<pcl::PointXYZ> extract;
  extract.setInputCloud(state.cloud);
  extract.setIndices(pcl::make_shared<pcl::PointIndices>(state.indices));
  Cloud three;
  extract.filter(three);
  EXPECT_EQ(three.size(), 3u);
}

TEST_F(PclBoundaryTest, EigenMembersInHeapStructs) {
  {
    auto unique = std::make_unique<FrameState>();  // class operator new (Eigen aligned)
    UseFrameState(*unique);
  }
  {
    auto shared = std::make_shared<FrameState>();  // std::allocator
    UseFrameState(*shared);
  }
  {
    FrameState* raw = new FrameState;
    UseFrameState(*raw);
    delete raw;
  }
  {
    std::vector<FrameState, Eigen::aligned_allocator<FrameState>> frames(5);
    for (auto& frame : frames) UseFrameState(frame);
    frames.resize(11);  // reallocation moves the Eigen members
    for (const auto& frame : frames) {
      EXPECT_TRUE(Aligned16(&frame.pose));
      EXPECT_TRUE(Aligned16(&frame.centroid));
    }
  }
  {
    // A cloud's own Eigen members (sensor origin, orientation) on the heap both ways.
    auto cloud = std::make_shared<Cloud>();
    cloud->sensor_origin_ = Eigen::Vector4f(1, 2, 3, 0);
    Cloud::Ptr copy(new Cloud(*cloud));
    EXPECT_TRUE(Aligned16(&copy->sensor_origin_));
    EXPECT_EQ(copy->sensor_origin_[2], 3.0f);
  }
}

}  // namespace
