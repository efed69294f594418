#include "phenopod/segment/train.h"

#include <algorithm>
#include <fstream>
#include <numeric>
#include <random>
#include <sstream>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/error.h"
#include "phenopod/core/labels.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/parallel.h"
#include "phenopod/core/ply.h"
#include "phenopod/segment/evaluate.h"

namespace phenopod {
namespace fs = std::filesystem;

void TrainOptions::Check() const {
  if (samples_per_class < 10) throw UsageError("--samples-per-class must be >= 10");
  if (!(test_fraction > 0 && test_fraction < 0.9)) throw UsageError("--test-fraction must be in (0, 0.9)");
  if (folds < 2) throw UsageError("--folds must be >= 2");
  if (gammas.empty() || costs.empty()) throw UsageError("--gamma and --cost need at least one value each");
  for (double g : gammas)
    if (!(g > 0)) throw UsageError("--gamma values must be > 0");
  for (double c : costs)
    if (!(c > 0)) throw UsageError("--cost values must be > 0");
  if (!(gt_tolerance_m > 0)) throw UsageError("--gt-tolerance-m must be > 0");
}

namespace {

struct Samples {
  std::vector<std::vector<float>> rows;
  std::vector<bool> stem;
};

FeatureMatrix ToMatrix(const Samples& s, const std::vector<size_t>& which, int columns) {
  FeatureMatrix m(static_cast<Eigen::Index>(which.size()), columns);
  for (size_t i = 0; i < which.size(); ++i)
    for (int c = 0; c < columns; ++c) m(static_cast<Eigen::Index>(i), c) = s.rows[which[i]][static_cast<size_t>(c)];
  return m;
}

std::vector<bool> LabelsOf(const Samples& s, const std::vector<size_t>& which) {
  std::vector<bool> out(which.size());
  for (size_t i = 0; i < which.size(); ++i) out[i] = s.stem[which[i]];
  return out;
}

Json CurveJson(const std::vector<std::pair<double, double>>& curve) {
  Json recall = Json::array(), precision = Json::array();
  for (const auto& [r, p] : curve) {
    recall.push_back(r);
    precision.push_back(p);
  }
  return {{"recall", recall}, {"precision", precision}};
}

}  // namespace

std::string PrCurveSvg(const std::vector<std::pair<std::string, std::vector<std::pair<double, double>>>>& curves,
                       const std::string& title) {
  const double w = 480, h = 400, l = 60, r = 20, t = 40, b = 50;
  const char* colours[] = {"#1f77b4", "#d62728", "#2ca02c", "#9467bd"};
  std::ostringstream s;
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << w << "\" height=\"" << h << "\" font-family=\"sans-serif\" font-size=\"12\">\n";
  s << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  s << "<text x=\"" << w / 2 << "\" y=\"20\" text-anchor=\"middle\" font-size=\"14\">" << title << "</text>\n";
  auto X = [&](double v) { return l + v * (w - l - r); };
  auto Y = [&](double v) { return h - b - v * (h - t - b); };
  s << "<rect x=\"" << l << "\" y=\"" << t << "\" width=\"" << w - l - r << "\" height=\"" << h - t - b << "\" fill=\"none\" stroke=\"black\"/>\n";
  for (int i = 0; i <= 5; ++i) {
    const double v = i / 5.0;
    s << "<text x=\"" << X(v) << "\" y=\"" << h - b + 16 << "\" text-anchor=\"middle\">" << v << "</text>\n";
    s << "<text x=\"" << l - 6 << "\" y=\"" << Y(v) + 4 << "\" text-anchor=\"end\">" << v << "</text>\n";
  }
  s << "<text x=\"" << X(0.5) << "\" y=\"" << h - 12 << "\" text-anchor=\"middle\">recall (stem)</text>\n";
  s << "<text x=\"16\" y=\"" << Y(0.5) << "\" text-anchor=\"middle\" transform=\"rotate(-90 16 " << Y(0.5) << ")\">precision</text>\n";
  for (size_t k = 0; k < curves.size(); ++k) {
    s << "<polyline fill=\"none\" stroke-width=\"2\" stroke=\"" << colours[k % 4] << "\" points=\"";
    for (const auto& [rc, pr] : curves[k].second) s << X(rc) << "," << Y(pr) << " ";
    s << "\"/>\n";
    s << "<text x=\"" << X(0.05) << "\" y=\"" << Y(0.2 - 0.07 * k) << "\" fill=\"" << colours[k % 4] << "\">" << curves[k].first << "</text>\n";
  }
  s << "</svg>\n";
  return s.str();
}

Json RunTrain(const TrainRequest& req) {
  req.train.Check();
  req.segment.Check();
  if (req.sources.empty()) throw UsageError("segment train: give at least one --in WORK --gt SCAN/gt pair or --labelled PLY");
  if (req.model_out.empty()) throw UsageError("segment train: --model is required");
  const SegmentOptions& so = req.segment;
  const std::string layout = so.Layout();
  const std::vector<std::string> names = so.FeatureNames();
  const int columns = static_cast<int>(names.size());
  const bool has_global = so.global != GlobalFeatureMode::kNone;
  std::mt19937 rng(req.train.seed);

  Samples samples;
  Json sources = Json::array();
  for (const auto& src : req.sources) {
    PlyReadReport report;
    PlyCloud cloud = ReadPly(src.cloud, {.non_finite = NonFinitePolicy::kDrop}, &report);
    std::vector<int> truth;
    if (src.gt.empty()) {
      RequireColumns(cloud, src.cloud, {"label"});
      const auto& l = cloud.Column("label").values;
      truth.assign(l.begin(), l.end());
    }
    PreparedCloud p = PrepareCloud(std::move(cloud), report.non_finite_dropped, so, src.cloud);
    if (!src.gt.empty()) {
      Points3f gt_points;
      std::vector<int> gt_labels;
      ReadGroundTruth(src.gt, gt_points, gt_labels);
      truth = TransferLabels(p.points, gt_points, gt_labels, req.train.gt_tolerance_m);
    }
    std::vector<size_t> stem_rows, leaf_rows;
    for (size_t i = 0; i < p.plant.size(); ++i) {
      const int t = truth[p.plant[i]];
      if (t == LabelValue(Label::kStem)) stem_rows.push_back(i);
      if (t == LabelValue(Label::kLeaf)) leaf_rows.push_back(i);
    }
    std::shuffle(stem_rows.begin(), stem_rows.end(), rng);
    std::shuffle(leaf_rows.begin(), leaf_rows.end(), rng);
    const size_t want = static_cast<size_t>(req.train.samples_per_class);
    if (stem_rows.size() < want || leaf_rows.size() < want)
      spdlog::warn("{}: only {} stem and {} leaf plant points, fewer than the {} per class wanted; using what there is",
                   src.cloud.string(), stem_rows.size(), leaf_rows.size(), want);
    stem_rows.resize(std::min(want, stem_rows.size()));
    leaf_rows.resize(std::min(want, leaf_rows.size()));
    for (auto* rows : {&stem_rows, &leaf_rows}) {
      for (size_t i : *rows) {
        std::vector<float> row(static_cast<size_t>(columns));
        for (int c = 0; c < columns; ++c) row[static_cast<size_t>(c)] = p.features(static_cast<Eigen::Index>(i), c);
        samples.rows.push_back(std::move(row));
        samples.stem.push_back(rows == &stem_rows);
      }
    }
    spdlog::info("{}: {} plant points, sampled {} stem + {} leaf", src.cloud.string(), p.plant.size(),
                 stem_rows.size(), leaf_rows.size());
    sources.push_back({{"cloud", src.cloud.string()}, {"gt", src.gt.string()}, {"plant_points", p.plant.size()},
                       {"stem_samples", stem_rows.size()}, {"leaf_samples", leaf_rows.size()}});
  }
  const size_t total = samples.rows.size();
  const size_t stems = static_cast<size_t>(std::count(samples.stem.begin(), samples.stem.end(), true));
  if (stems == 0 || stems == total)
    throw InputError(req.sources.front().cloud, "the training clouds give " + std::to_string(stems) + " stem and " +
                                                     std::to_string(total - stems) + " leaf samples; both classes are needed");

  std::vector<size_t> order(total);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  const size_t n_test = static_cast<size_t>(std::round(req.train.test_fraction * double(total)));
  const std::vector<size_t> test(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(n_test));
  const std::vector<size_t> train(order.begin() + static_cast<std::ptrdiff_t>(n_test), order.end());
  const FeatureMatrix x_train = ToMatrix(samples, train, columns);
  const std::vector<bool> y_train = LabelsOf(samples, train);
  const Eigen::VectorXf lo = x_train.colwise().minCoeff().transpose(), hi = x_train.colwise().maxCoeff().transpose();

  // Grid search: every (gamma, C, fold) is an independent libsvm training, run in parallel.
  const int folds = req.train.folds;
  const size_t G = req.train.gammas.size(), C = req.train.costs.size();
  std::vector<double> fold_auc(G * C * static_cast<size_t>(folds), 0.0);
  ParallelFor(static_cast<int>(fold_auc.size()), [&](int job) {
    const size_t g = static_cast<size_t>(job) / (C * folds), c = (static_cast<size_t>(job) / folds) % C;
    const int f = job % folds;
    std::vector<size_t> fit, val;
    for (size_t i = 0; i < train.size(); ++i) (static_cast<int>(i % folds) == f ? val : fit).push_back(i);
    FeatureMatrix xf(static_cast<Eigen::Index>(fit.size()), columns), xv(static_cast<Eigen::Index>(val.size()), columns);
    std::vector<bool> yf(fit.size()), yv(val.size());
    for (size_t i = 0; i < fit.size(); ++i) {
      xf.row(static_cast<Eigen::Index>(i)) = x_train.row(static_cast<Eigen::Index>(fit[i]));
      yf[i] = y_train[fit[i]];
    }
    for (size_t i = 0; i < val.size(); ++i) {
      xv.row(static_cast<Eigen::Index>(i)) = x_train.row(static_cast<Eigen::Index>(val[i]));
      yv[i] = y_train[val[i]];
    }
    SvmTrainParams params;
    params.gamma = req.train.gammas[g];
    params.C = req.train.costs[c];
    params.probability = false;
    const SvmModel m = SvmModel::TrainScaled(xf, yf, params, lo, hi, layout, names);
    fold_auc[static_cast<size_t>(job)] = PrAuc(m.Decision(xv), yv);
  });
  Json grid = Json::array();
  double best_auc = -1, best_gamma = 0, best_c = 0;
  for (size_t g = 0; g < G; ++g) {
    for (size_t c = 0; c < C; ++c) {
      double mean = 0;
      Json per_fold = Json::array();
      for (int f = 0; f < folds; ++f) {
        const double a = fold_auc[(g * C + c) * folds + static_cast<size_t>(f)];
        mean += a / folds;
        per_fold.push_back(a);
      }
      grid.push_back({{"gamma", req.train.gammas[g]}, {"C", req.train.costs[c]}, {"cv_pr_auc", mean}, {"folds", per_fold}});
      if (mean > best_auc + 1e-12) {
        best_auc = mean;
        best_gamma = req.train.gammas[g];
        best_c = req.train.costs[c];
      }
    }
  }
  spdlog::info("grid search: best gamma {} C {} (CV PR-AUC {:.4f})", best_gamma, best_c, best_auc);

  SvmTrainParams best;
  best.gamma = best_gamma;
  best.C = best_c;
  best.probability = true;
  const SvmModel model = SvmModel::TrainScaled(x_train, y_train, best, lo, hi, layout, names);
  const FeatureMatrix x_test = ToMatrix(samples, test, columns);
  const std::vector<bool> y_test = LabelsOf(samples, test);
  const std::vector<double> dec = model.Decision(x_test);
  size_t correct = 0;
  for (size_t i = 0; i < test.size(); ++i) correct += (dec[i] > 0) == y_test[i];
  std::vector<std::pair<double, double>> curve_full, curve_local;
  const double auc_full = PrAuc(dec, y_test, &curve_full);
  Json local = nullptr;
  std::vector<std::pair<std::string, std::vector<std::pair<double, double>>>> plot;
  char label[96];
  std::snprintf(label, sizeof label, "%s (AUC %.3f)", has_global ? "local + global" : "local", auc_full);
  plot.emplace_back(label, curve_full);
  if (has_global) {
    // Local-only: the same samples without the mode-distance column, the same (gamma, C).
    const int lc = columns - 1;
    const FeatureMatrix xl = x_train.leftCols(lc), xlt = x_test.leftCols(lc);
    SvmTrainParams p = best;
    p.probability = false;
    const std::vector<std::string> lnames(names.begin(), names.end() - 1);
    const SvmModel ml = SvmModel::TrainScaled(xl, y_train, p, lo.head(lc), hi.head(lc), layout + "-local", lnames);
    const std::vector<double> dl = ml.Decision(xlt);
    size_t lcorrect = 0;
    for (size_t i = 0; i < test.size(); ++i) lcorrect += (dl[i] > 0) == y_test[i];
    const double auc_local = PrAuc(dl, y_test, &curve_local);
    std::snprintf(label, sizeof label, "local only (AUC %.3f)", auc_local);
    plot.emplace_back(label, curve_local);
    local = {{"pr_auc", auc_local}, {"test_accuracy", double(lcorrect) / double(test.size())}, {"pr_curve", CurveJson(curve_local)}};
  }
  const double accuracy = double(correct) / double(test.size());
  Json training = {{"samples", total}, {"train_samples", train.size()}, {"test_samples", test.size()},
                   {"gamma", best_gamma}, {"C", best_c}, {"cv_pr_auc", best_auc},
                   {"test_pr_auc", auc_full}, {"test_accuracy", accuracy}, {"plants", req.sources.size()},
                   {"seed", req.train.seed}};
  fs::create_directories(fs::absolute(req.model_out).parent_path());
  model.Save(req.model_out, training);
  Json report = {{"format", "phenopod.segment_training"},
                 {"version", 1},
                 {"layout", layout},
                 {"features", names},
                 {"sources", sources},
                 {"samples", {{"total", total}, {"stem", stems}, {"leaf", total - stems}, {"train", train.size()}, {"test", test.size()}}},
                 {"grid", grid},
                 {"best", {{"gamma", best_gamma}, {"C", best_c}, {"cv_pr_auc", best_auc}}},
                 {"support_vectors", model.support_vectors()},
                 {"test", {{"accuracy", accuracy}, {"pr_auc", auc_full}, {"pr_curve", CurveJson(curve_full)}}},
                 {"local_only", local},
                 {"model", req.model_out.string()}};
  if (!req.report_out.empty()) {
    fs::create_directories(fs::absolute(req.report_out).parent_path());
    WriteJsonAtomic(req.report_out, report);
  }
  if (!req.svg_out.empty()) {
    fs::create_directories(fs::absolute(req.svg_out).parent_path());
    WriteFileAtomic(req.svg_out, PrCurveSvg(plot, "stem precision-recall, test set"));
  }
  return report;
}

}  // namespace phenopod
