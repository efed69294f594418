#pragma once
// The stem/leaf classifier: an RBF SVM trained and stored by libsvm, with per-feature [-1, 1]
// scaling from the training minimum and maximum, libsvm's Platt probabilities for prob_stem, and
// a batched predictor of our own.
//
// Why our own predictor: libsvm's svm_predict evaluates one kernel at a time over linked lists of
// sparse nodes. We scale all rows once, evaluate a block of rows against all support vectors as
// one float matrix product (Eigen), exp() the block (Eigen's vectorised float exp), and take its
// product with the coefficients. Float is safe for the labels because every row also gets a
// forward error bound on its float decision value: a row whose |decision| is within its bound of
// 0 is evaluated again, batched in double, with its own (2^29 times smaller) bound, and a row
// still within that is evaluated as libsvm does (DecisionExact). So the sign, hence the label, is
// libsvm's (tests/unit/segment_svm_test.cc; scripts/bench-segment on every row of its cloud).
// Probabilities differ from libsvm's only through the float decision (at most |A|/4 times its
// bound, Platt slope A) and libsvm's own pairwise coupling; the test names the tolerance.
//
// Model file (docs/segment.md): one JSON document
//   {"format": "phenopod.segment_model", "version": 1,
//    "layout": "<canonical feature layout string>", "features": [<names, in order>],
//    "scale_min": [...], "scale_max": [...], "gamma": g, "C": c,
//    "stem_label": 1, "training": {...}, "libsvm_model": "<libsvm's own text model>"}
// A reader refuses another format, version or feature layout, naming both layouts.

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/json_io.h"

struct svm_model;

namespace phenopod {

// Row-major feature matrix, one row per point.
using FeatureMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct SvmTrainParams {
  double gamma = 0.1;
  double C = 10;
  bool probability = true;  // fit Platt's sigmoid (libsvm's internal 5-fold CV)
  double cache_mb = 200;
  double eps = 1e-3;
};

class SvmModel {
 public:
  SvmModel();
  ~SvmModel();
  SvmModel(SvmModel&&) noexcept;
  SvmModel& operator=(SvmModel&&) noexcept;

  // x: features (unscaled); stem: true for stem samples. Computes the scaling from x.
  static SvmModel Train(const FeatureMatrix& x, const std::vector<bool>& stem,
                        const SvmTrainParams& params, const std::string& layout,
                        const std::vector<std::string>& feature_names);
  // As Train, with the scaling given (cross-validation folds share the training scaling).
  static SvmModel TrainScaled(const FeatureMatrix& x, const std::vector<bool>& stem,
                              const SvmTrainParams& params, const Eigen::VectorXf& scale_min,
                              const Eigen::VectorXf& scale_max, const std::string& layout,
                              const std::vector<std::string>& feature_names);

  // Throws InputError naming the file when it is missing or malformed, or when its layout is
  // not `expected_layout` (unless that is empty).
  static SvmModel Load(const std::filesystem::path& path, const std::string& expected_layout);
  void Save(const std::filesystem::path& path, const Json& training_info) const;

  struct DecisionStats {
    size_t double_rows = 0;  // rows re-evaluated batched in double (float bound reached 0)
    size_t exact_rows = 0;   // of those, rows evaluated as libsvm does (double bound reached 0)
  };
  // Decision values, positive = stem (our batched predictor; float, with the fallbacks near 0
  // described above).
  std::vector<double> Decision(const FeatureMatrix& x, DecisionStats* stats = nullptr) const;
  // The same in double, one row at a time, summing squared differences as libsvm's RBF kernel
  // does: the reference for the fallback, the tests and the benchmark.
  std::vector<double> DecisionExact(const FeatureMatrix& x) const;
  // Platt probability of stem from a decision value (libsvm's sigmoid_predict).
  double ProbabilityStem(double decision) const;
  bool has_probability() const;
  // The float path's fused AVX2 row kernel, when the CPU has AVX2 and FMA (default on); off, the
  // same path in Eigen array expressions. For the tests and the benchmark.
  void set_use_avx2(bool on) { use_avx2_ = on; }

  // libsvm's own prediction, point by point, for tests and benchmarks: svm_predict labels
  // (true = stem) and svm_predict_probability stem probabilities.
  std::vector<bool> LibsvmPredict(const FeatureMatrix& x, std::vector<double>* prob_stem = nullptr) const;

  const std::string& layout() const { return layout_; }
  int support_vectors() const;
  double gamma() const { return gamma_; }
  double C() const { return C_; }

 private:
  void BuildFastPath();
  Eigen::MatrixXd Scale(const FeatureMatrix& x, Eigen::Index begin, Eigen::Index end) const;
  double ExactRow(const Eigen::Ref<const Eigen::RowVectorXd>& xs) const;

  svm_model* model_ = nullptr;
  std::string model_text_;  // libsvm's text form, what Save() embeds
  std::string layout_;
  std::vector<std::string> feature_names_;
  Eigen::VectorXf scale_min_, scale_max_;
  double gamma_ = 0, C_ = 0;
  int stem_index_ = 0;        // which of libsvm's two labels is stem
  Eigen::MatrixXd sv_;        // support vectors, m x d (scaled space)
  Eigen::VectorXd sv_norm2_;  // |sv|^2
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> svf_;  // centred, float
  Eigen::VectorXf svf_norm2_;                                                 // |svf|^2
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> svt_;  // svf_ transposed
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> svc_;  // centred, double
  Eigen::VectorXd svc_norm2_;                                                    // |svc|^2
  Eigen::RowVectorXd center_;      // mean support vector; svf_ = svc_ = sv_ - center_
  Eigen::MatrixXf bound_w_f_;      // m x 3: |coef|, |coef| |svc|, |coef| |svc|^2 (error bounds)
  Eigen::MatrixXd bound_w_d_;      // the same in double
  Eigen::VectorXd coef_;      // signed so that a positive decision is stem
  double rho_ = 0;            // same orientation
  double prob_a_ = 0, prob_b_ = 0;
  bool use_avx2_ = true;
};

// Area under the precision-recall curve (average precision) of `score` for positives `truth`,
// and the curve itself when asked (recall, precision pairs, at most `max_points`).
double PrAuc(const std::vector<double>& score, const std::vector<bool>& truth,
             std::vector<std::pair<double, double>>* curve = nullptr, size_t max_points = 200);

}  // namespace phenopod
