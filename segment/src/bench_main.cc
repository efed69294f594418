// `segment_bench`: times our FPFH, SVM predictor and CRF against the libraries' own on one cloud,
// in one run (scripts/bench-segment drives it and adds Open3D). Prints one JSON object.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>

#include <omp.h>
#include <time.h>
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
  auto cpu = [] {
    timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
  };
  return RunTool("segment_bench", [&](CLI::App& app) {
    std::string cloud_path, model_path;
    int k = 125, svm_points = 20000;
    bool svm_check_all = false, skip_fpfh = false;
    app.add_option("--cloud", cloud_path, "PLY with x y z nx ny nz")->required();
    app.add_option("--model", model_path, "segment model file")->required();
    app.add_option("--k", k, "FPFH neighbours")->capture_default_str();
    app.add_option("--svm-points", svm_points, "points for the libsvm comparison")->capture_default_str();
    app.add_flag("--skip-fpfh", skip_fpfh, "skip the FPFH comparison (to time the rest alone)");
    app.add_flag("--svm-check-all", svm_check_all, "also compare labels with svm_predict on every plant point (untimed, slow)");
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
    double c = cpu();
    if (!skip_fpfh) {
      // Ours as the stage computes it: the points in SpatialOrder, then search and FPFH. The
      // reordering is timed; the rows go back to the cloud's order (untimed) for the comparison.
      const std::vector<uint32_t> order = SpatialOrder(p);
      Points3f sp(n), sn(n);
      for (size_t r = 0; r < n; ++r) {
        sp[r] = p[order[r]];
        sn[r] = nrm[order[r]];
      }
      const Neighbourhoods nb = FindNeighbours(sp, k);
      const std::vector<float> sorted = ComputeFpfh(sp, sn, nb);
      out["fpfh_ours_s"] = since(t);
      out["fpfh_ours_cpu_s"] = cpu() - c;
      std::vector<float> ours(sorted.size());
      for (size_t r = 0; r < n; ++r)
        std::copy_n(&sorted[r * kFpfhBins], kFpfhBins, &ours[static_cast<size_t>(order[r]) * kFpfhBins]);

      pcl::PointCloud<pcl::PointXYZ>::Ptr pc(new pcl::PointCloud<pcl::PointXYZ>);
      pcl::PointCloud<pcl::Normal>::Ptr pn(new pcl::PointCloud<pcl::Normal>);
      for (size_t i = 0; i < n; ++i) {
        pc->push_back(pcl::PointXYZ(p[i].x(), p[i].y(), p[i].z()));
        pn->push_back(pcl::Normal(nrm[i].x(), nrm[i].y(), nrm[i].z()));
      }
      t = Clock::now();
      c = cpu();
      pcl::FPFHEstimationOMP<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> fpfh(omp_get_max_threads());
      fpfh.setInputCloud(pc);
      fpfh.setInputNormals(pn);
      fpfh.setSearchMethod(pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
      fpfh.setKSearch(k);
      pcl::PointCloud<pcl::FPFHSignature33> ref;
      fpfh.compute(ref);
      out["fpfh_pcl_omp_s"] = since(t);
      out["fpfh_pcl_omp_cpu_s"] = cpu() - c;
      double diff = 0;
      for (size_t i = 0; i < n; ++i)
        for (int b = 0; b < kFpfhBins; ++b) diff += std::abs(ours[i * kFpfhBins + b] - ref[i].histogram[b]);
      out["fpfh_mean_abs_diff_vs_pcl"] = diff / double(n * kFpfhBins);
      out["fpfh_speedup_vs_pcl"] = out["fpfh_pcl_omp_s"].get<double>() / out["fpfh_ours_s"].get<double>();
    }

    // SVM: the stage's features of this cloud, then both predictors on the same rows.
    SegmentOptions o;
    SvmModel model = SvmModel::Load(model_path, "");
    PreparedCloud prep = PrepareCloud(cloud, 0, o, cloud_path);
    if (model.layout() != o.Layout())
      throw UsageError("model layout '" + model.layout() + "' is not the default '" + o.Layout() + "'");
    const Eigen::Index rows = std::min<Eigen::Index>(prep.features.rows(), svm_points);
    const FeatureMatrix x = prep.features.topRows(rows);
    SvmModel::DecisionStats stats;
    t = Clock::now();
    c = cpu();
    const std::vector<double> dec = model.Decision(x, &stats);
    out["svm_ours_s"] = since(t);
    out["svm_ours_cpu_s"] = cpu() - c;
    t = Clock::now();
    c = cpu();
    const std::vector<bool> lib = model.LibsvmPredict(x);
    out["svm_libsvm_s"] = since(t);
    out["svm_libsvm_cpu_s"] = cpu() - c;
    size_t same = 0;
    for (Eigen::Index i = 0; i < rows; ++i) same += (dec[i] > 0) == lib[i];
    out["svm_points"] = rows;
    out["svm_identical_labels"] = same == static_cast<size_t>(rows);
    out["svm_label_agreement"] = double(same) / double(rows);
    {
      // The same float path without the fused AVX2 row kernel (Eigen array expressions).
      SvmModel::DecisionStats eigen_stats;
      model.set_use_avx2(false);
      t = Clock::now();
      c = cpu();
      const std::vector<double> eigen_dec = model.Decision(x, &eigen_stats);
      out["svm_ours_eigen_path_s"] = since(t);
      out["svm_ours_eigen_path_cpu_s"] = cpu() - c;
      model.set_use_avx2(true);
      size_t same_eigen = 0;
      for (Eigen::Index i = 0; i < rows; ++i) same_eigen += (eigen_dec[i] > 0) == lib[i];
      out["svm_eigen_path_identical_labels"] = same_eigen == static_cast<size_t>(rows);
    }
    out["svm_double_rows"] = stats.double_rows;
    out["svm_exact_rows"] = stats.exact_rows;
    out["svm_speedup"] = out["svm_libsvm_s"].get<double>() / out["svm_ours_s"].get<double>();
    out["support_vectors"] = model.support_vectors();
    // Untimed: how far the float decision values are from double ones, and our probabilities
    // from svm_predict_probability's, on the same rows.
    {
      const std::vector<double> exact = model.DecisionExact(x);
      std::vector<double> lib_prob;
      model.LibsvmPredict(x, &lib_prob);
      double max_dec = 0, max_prob = 0, max_prob_exact = 0;
      for (Eigen::Index i = 0; i < rows; ++i) {
        max_dec = std::max(max_dec, std::abs(dec[i] - exact[i]));
        max_prob = std::max(max_prob, std::abs(model.ProbabilityStem(dec[i]) - lib_prob[i]));
        max_prob_exact = std::max(max_prob_exact, std::abs(model.ProbabilityStem(dec[i]) - model.ProbabilityStem(exact[i])));
      }
      out["svm_max_abs_decision_diff_vs_double"] = max_dec;
      out["svm_max_abs_prob_diff_vs_libsvm"] = max_prob;
      out["svm_max_abs_prob_diff_vs_double"] = max_prob_exact;
    }
    t = Clock::now();
    SvmModel::DecisionStats stats_all;
    const std::vector<double> all = model.Decision(prep.features, &stats_all);
    out["svm_ours_all_points_s"] = since(t);
    out["svm_double_rows_all_points"] = stats_all.double_rows;
    out["svm_exact_rows_all_points"] = stats_all.exact_rows;
    if (svm_check_all) {
      const std::vector<bool> lib_all = model.LibsvmPredict(prep.features);
      size_t same_all = 0;
      for (size_t i = 0; i < all.size(); ++i) same_all += (all[i] > 0) == lib_all[i];
      out["svm_identical_labels_all_points"] = same_all == all.size();
      out["svm_label_agreement_all_points"] = double(same_all) / double(all.size());
    }
    std::vector<float> prob(all.size());
    for (size_t i = 0; i < all.size(); ++i) prob[i] = float(model.ProbabilityStem(all[i]));
    const CrfResult crf = DenseCrf(prep.plant_points, prep.plant_normals, prob, o.crf);
    out["crf_seconds_per_iteration"] = crf.seconds_per_iteration;
    out["crf_points"] = prep.plant_points.size();
    std::cout << out.dump(2) << "\n";
    return 0;
  });
}
