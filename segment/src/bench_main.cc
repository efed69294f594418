// `segment_bench`: times our FPFH, SVM predictor and CRF against the libraries' own on one cloud,
// in one run (scripts/bench-segment drives it and adds Open3D). Prints one JSON object.
#include <chrono>
#include <iostream>

#include <omp.h>
#include <pcl/features/fpfh_omp.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include "phenopod/core/cli.h"
#include "phenopod/core/ply.h"
#include "phenopod/segment/segment.h"

int main(int argc, char** argv) {
  using namespace phenopod;
  using Clock = std::chrono::steady_clock;
  auto since = [](Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); };
  return RunTool("segment_bench", [&](CLI::App& app) {
    std::string cloud_path, model_path;
    int k = 125, svm_points = 20000;
    app.add_option("--cloud", cloud_path, "PLY with x y z nx ny nz")->required();
    app.add_option("--model", model_path, "segment model file")->required();
    app.add_option("--k", k, "FPFH neighbours")->capture_default_str();
    app.add_option("--svm-points", svm_points, "points for the libsvm comparison")->capture_default_str();
    app.parse(argc, argv);
    SetupLogging("segment_bench", spdlog::level::warn);
    PlyCloud cloud = ReadPly(cloud_path, {.non_finite = NonFinitePolicy::kDrop});
    RequireColumns(cloud, cloud_path, {"nx", "ny", "nz"});
    const size_t n = cloud.size();
    Points3f p(n), nrm(n);
    for (size_t i = 0; i < n; ++i) {
      p[i] = Eigen::Vector3f(float(cloud.Column("x").values[i]), float(cloud.Column("y").values[i]), float(cloud.Column("z").values[i]));
      nrm[i] = Eigen::Vector3f(float(cloud.Column("nx").values[i]), float(cloud.Column("ny").values[i]), float(cloud.Column("nz").values[i])).normalized();
    }
    Json out = {{"points", n}, {"k", k}, {"threads", omp_get_max_threads()}};

    auto t = Clock::now();
    const Neighbourhoods nb = FindNeighbours(p, k);
    const std::vector<float> ours = ComputeFpfh(p, nrm, nb);
    out["fpfh_ours_s"] = since(t);

    pcl::PointCloud<pcl::PointXYZ>::Ptr pc(new pcl::PointCloud<pcl::PointXYZ>);
    pcl::PointCloud<pcl::Normal>::Ptr pn(new pcl::PointCloud<pcl::Normal>);
    for (size_t i = 0; i < n; ++i) {
      pc->push_back(pcl::PointXYZ(p[i].x(), p[i].y(), p[i].z()));
      pn->push_back(pcl::Normal(nrm[i].x(), nrm[i].y(), nrm[i].z()));
    }
    t = Clock::now();
    pcl::FPFHEstimationOMP<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> fpfh(omp_get_max_threads());
    fpfh.setInputCloud(pc);
    fpfh.setInputNormals(pn);
    fpfh.setSearchMethod(pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
    fpfh.setKSearch(k);
    pcl::PointCloud<pcl::FPFHSignature33> ref;
    fpfh.compute(ref);
    out["fpfh_pcl_omp_s"] = since(t);
    double diff = 0;
    for (size_t i = 0; i < n; ++i)
      for (int b = 0; b < kFpfhBins; ++b) diff += std::abs(ours[i * kFpfhBins + b] - ref[i].histogram[b]);
    out["fpfh_mean_abs_diff_vs_pcl"] = diff / double(n * kFpfhBins);
    out["fpfh_speedup_vs_pcl"] = out["fpfh_pcl_omp_s"].get<double>() / out["fpfh_ours_s"].get<double>();

    // SVM: the stage's features of this cloud, then both predictors on the same rows.
    SegmentOptions o;
    const SvmModel model = SvmModel::Load(model_path, "");
    PreparedCloud prep = PrepareCloud(cloud, 0, o, cloud_path);
    if (model.layout() != o.Layout())
      throw UsageError("model layout '" + model.layout() + "' is not the default '" + o.Layout() + "'");
    const Eigen::Index rows = std::min<Eigen::Index>(prep.features.rows(), svm_points);
    const FeatureMatrix x = prep.features.topRows(rows);
    t = Clock::now();
    const std::vector<double> dec = model.Decision(x);
    out["svm_ours_s"] = since(t);
    t = Clock::now();
    const std::vector<bool> lib = model.LibsvmPredict(x);
    out["svm_libsvm_s"] = since(t);
    size_t same = 0;
    for (Eigen::Index i = 0; i < rows; ++i) same += (dec[i] > 0) == lib[i];
    out["svm_points"] = rows;
    out["svm_identical_labels"] = same == static_cast<size_t>(rows);
    out["svm_label_agreement"] = double(same) / double(rows);
    out["svm_speedup"] = out["svm_libsvm_s"].get<double>() / out["svm_ours_s"].get<double>();
    out["support_vectors"] = model.support_vectors();
    t = Clock::now();
    const std::vector<double> all = model.Decision(prep.features);
    out["svm_ours_all_points_s"] = since(t);
    std::vector<float> prob(all.size());
    for (size_t i = 0; i < all.size(); ++i) prob[i] = float(model.ProbabilityStem(all[i]));
    const CrfResult crf = DenseCrf(prep.plant_points, prep.plant_normals, prob, o.crf);
    out["crf_seconds_per_iteration"] = crf.seconds_per_iteration;
    out["crf_points"] = prep.plant_points.size();
    std::cout << out.dump(2) << "\n";
    return 0;
  });
}
