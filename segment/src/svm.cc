#include "phenopod/segment/svm.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <mutex>
#include <numeric>
#include <sstream>

#include <libsvm/svm.h>

#include "phenopod/core/error.h"
#include "phenopod/core/parallel.h"

namespace phenopod {
namespace fs = std::filesystem;
namespace {

constexpr const char* kModelFormat = "phenopod.segment_model";
constexpr int kModelVersion = 1;

void Quiet(const char*) {}

// libsvm's svm_save_model and svm_load_model switch the process locale with setlocale() and
// free the saved name afterwards; two threads doing so at once corrupt the heap (seen as a
// double free in the parallel grid search). Every save and load holds this lock.
std::mutex& LibsvmIoMutex() {
  static std::mutex m;
  return m;
}

// libsvm reads and writes models only through file names; these round trips go through a
// private temporary file.
class TempFile {
 public:
  TempFile() {
    std::string pattern = (fs::temp_directory_path() / "phenopod-svm-XXXXXX").string();
    const int fd = ::mkstemp(pattern.data());
    if (fd < 0) throw InternalError("cannot create a temporary file in " + fs::temp_directory_path().string());
    ::close(fd);
    path_ = pattern;
  }
  ~TempFile() {
    std::error_code ec;
    fs::remove(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

std::string ReadText(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

svm_model* ModelFromText(const std::string& text) {
  TempFile tmp;
  {
    std::ofstream out(tmp.path(), std::ios::binary);
    out << text;
    if (!out) throw InternalError("cannot write " + tmp.path().string());
  }
  std::lock_guard<std::mutex> lock(LibsvmIoMutex());
  return svm_load_model(tmp.path().c_str());
}

std::vector<svm_node> Nodes(const Eigen::Ref<const Eigen::VectorXd>& x) {
  std::vector<svm_node> nodes(static_cast<size_t>(x.size()) + 1);
  for (Eigen::Index j = 0; j < x.size(); ++j) nodes[j] = {static_cast<int>(j) + 1, x[j]};
  nodes.back() = {-1, 0.0};
  return nodes;
}

}  // namespace

SvmModel::SvmModel() = default;
SvmModel::~SvmModel() {
  if (model_) svm_free_and_destroy_model(&model_);
}
SvmModel::SvmModel(SvmModel&& o) noexcept { *this = std::move(o); }
SvmModel& SvmModel::operator=(SvmModel&& o) noexcept {
  if (this != &o) {
    if (model_) svm_free_and_destroy_model(&model_);
    model_ = o.model_;
    o.model_ = nullptr;
    model_text_ = std::move(o.model_text_);
    layout_ = std::move(o.layout_);
    feature_names_ = std::move(o.feature_names_);
    scale_min_ = std::move(o.scale_min_);
    scale_max_ = std::move(o.scale_max_);
    gamma_ = o.gamma_;
    C_ = o.C_;
    stem_index_ = o.stem_index_;
    sv_ = std::move(o.sv_);
    sv_norm2_ = std::move(o.sv_norm2_);
    coef_ = std::move(o.coef_);
    rho_ = o.rho_;
    prob_a_ = o.prob_a_;
    prob_b_ = o.prob_b_;
  }
  return *this;
}

int SvmModel::support_vectors() const { return model_ ? model_->l : 0; }
bool SvmModel::has_probability() const { return model_ && model_->probA && model_->probB; }

Eigen::MatrixXd SvmModel::Scale(const FeatureMatrix& x, Eigen::Index begin, Eigen::Index end) const {
  const Eigen::Index d = x.cols();
  Eigen::MatrixXd out(end - begin, d);
  for (Eigen::Index j = 0; j < d; ++j) {
    const double lo = scale_min_[j], hi = scale_max_[j];
    const double s = hi > lo ? 2.0 / (hi - lo) : 0.0;
    for (Eigen::Index i = begin; i < end; ++i)
      out(i - begin, j) = hi > lo ? -1.0 + s * (static_cast<double>(x(i, j)) - lo) : 0.0;
  }
  return out;
}

SvmModel SvmModel::Train(const FeatureMatrix& x, const std::vector<bool>& stem,
                         const SvmTrainParams& params, const std::string& layout,
                         const std::vector<std::string>& feature_names) {
  if (x.rows() == 0) throw InternalError("SvmModel::Train: no samples");
  Eigen::VectorXf lo = x.colwise().minCoeff().transpose(), hi = x.colwise().maxCoeff().transpose();
  return TrainScaled(x, stem, params, lo, hi, layout, feature_names);
}

SvmModel SvmModel::TrainScaled(const FeatureMatrix& x, const std::vector<bool>& stem,
                               const SvmTrainParams& params, const Eigen::VectorXf& scale_min,
                               const Eigen::VectorXf& scale_max, const std::string& layout,
                               const std::vector<std::string>& feature_names) {
  if (x.rows() != static_cast<Eigen::Index>(stem.size()) || x.rows() == 0)
    throw InternalError("SvmModel::Train: samples and labels disagree or are empty");
  if (std::count(stem.begin(), stem.end(), true) == 0 || std::count(stem.begin(), stem.end(), false) == 0)
    throw InputError("training data", "needs both stem and leaf samples");
  SvmModel m;
  m.scale_min_ = scale_min;
  m.scale_max_ = scale_max;
  m.layout_ = layout;
  m.feature_names_ = feature_names;
  m.gamma_ = params.gamma;
  m.C_ = params.C;
  const Eigen::MatrixXd xs = m.Scale(x, 0, x.rows());
  const int n = static_cast<int>(x.rows());
  std::vector<std::vector<svm_node>> nodes(n);
  std::vector<svm_node*> rows(n);
  std::vector<double> y(n);
  for (int i = 0; i < n; ++i) {
    nodes[i] = Nodes(xs.row(i).transpose());
    rows[i] = nodes[i].data();
    y[i] = stem[i] ? 1.0 : -1.0;
  }
  svm_problem problem{n, y.data(), rows.data()};
  svm_parameter p{};
  p.svm_type = C_SVC;
  p.kernel_type = RBF;
  p.gamma = params.gamma;
  p.C = params.C;
  p.cache_size = params.cache_mb;
  p.eps = params.eps;
  p.shrinking = 1;
  p.probability = params.probability ? 1 : 0;
  if (const char* why = svm_check_parameter(&problem, &p))
    throw UsageError(std::string("libsvm rejects the parameters: ") + why);
  svm_set_print_string_function(&Quiet);
  svm_model* trained = svm_train(&problem, &p);
  // The trained model points into `nodes`; its saved text form owns its data, so keep that.
  TempFile tmp;
  int rc;
  {
    std::lock_guard<std::mutex> lock(LibsvmIoMutex());
    rc = svm_save_model(tmp.path().c_str(), trained);
  }
  svm_free_and_destroy_model(&trained);
  if (rc != 0) throw InternalError("libsvm could not save a model to " + tmp.path().string());
  m.model_text_ = ReadText(tmp.path());
  m.model_ = ModelFromText(m.model_text_);
  if (!m.model_) throw InternalError("libsvm could not reload the model it saved");
  m.BuildFastPath();
  return m;
}

void SvmModel::BuildFastPath() {
  const int m = model_->l;
  const Eigen::Index d = scale_min_.size();
  stem_index_ = model_->label[0] == 1 ? 0 : 1;
  sv_.setZero(m, d);
  coef_.resize(m);
  for (int i = 0; i < m; ++i) {
    for (const svm_node* p = model_->SV[i]; p->index != -1; ++p)
      if (p->index >= 1 && p->index <= d) sv_(i, p->index - 1) = p->value;
    coef_[i] = model_->sv_coef[0][i];
  }
  sv_norm2_ = sv_.rowwise().squaredNorm();
  rho_ = model_->rho[0];
  // libsvm's decision value favours label[0]; orient it so that positive means stem.
  if (stem_index_ == 1) {
    coef_ = -coef_;
    rho_ = -rho_;
  }
  if (has_probability()) {
    prob_a_ = model_->probA[0];
    prob_b_ = model_->probB[0];
  }
}

std::vector<double> SvmModel::Decision(const FeatureMatrix& x) const {
  if (x.cols() != scale_min_.size())
    throw InternalError("SvmModel::Decision: feature count " + std::to_string(x.cols()) +
                        " != model's " + std::to_string(scale_min_.size()));
  const Eigen::Index n = x.rows();
  std::vector<double> out(static_cast<size_t>(n));
  constexpr Eigen::Index kRows = 512;
  const int blocks = static_cast<int>((n + kRows - 1) / kRows);
  ParallelFor(blocks, [&](int b) {
    const Eigen::Index begin = b * kRows, end = std::min(n, begin + kRows);
    const Eigen::MatrixXd xs = Scale(x, begin, end);
    // |x - s|^2 = |x|^2 + |s|^2 - 2 x.s: the cross terms are one matrix product.
    Eigen::MatrixXd k = xs * sv_.transpose();
    const Eigen::VectorXd xn = xs.rowwise().squaredNorm();
    k = ((-2.0 * k).colwise() + xn).rowwise() + sv_norm2_.transpose();
    k = (-gamma_ * k.array().max(0.0)).exp().matrix();
    const Eigen::VectorXd dec = k * coef_;
    for (Eigen::Index i = begin; i < end; ++i) out[static_cast<size_t>(i)] = dec[i - begin] - rho_;
  });
  return out;
}

double SvmModel::ProbabilityStem(double decision) const {
  // libsvm's sigmoid_predict gives P(label[0]) from its own decision value, then clamps.
  const double dec0 = stem_index_ == 0 ? decision : -decision;
  const double f = dec0 * prob_a_ + prob_b_;
  double p0 = f >= 0 ? std::exp(-f) / (1.0 + std::exp(-f)) : 1.0 / (1.0 + std::exp(f));
  p0 = std::clamp(p0, 1e-7, 1 - 1e-7);
  return stem_index_ == 0 ? p0 : 1.0 - p0;
}

std::vector<bool> SvmModel::LibsvmPredict(const FeatureMatrix& x, std::vector<double>* prob_stem) const {
  std::vector<bool> out(static_cast<size_t>(x.rows()));
  if (prob_stem) prob_stem->resize(out.size());
  for (Eigen::Index i = 0; i < x.rows(); ++i) {
    const Eigen::MatrixXd xs = Scale(x, i, i + 1);
    const std::vector<svm_node> nodes = Nodes(xs.row(0).transpose());
    out[i] = svm_predict(model_, nodes.data()) == 1.0;
    if (prob_stem && has_probability()) {
      double p[2];
      svm_predict_probability(model_, nodes.data(), p);
      (*prob_stem)[i] = p[stem_index_];
    }
  }
  return out;
}

void SvmModel::Save(const fs::path& path, const Json& training_info) const {
  Json doc = {{"format", kModelFormat},
              {"version", kModelVersion},
              {"layout", layout_},
              {"features", feature_names_},
              {"scale_min", std::vector<float>(scale_min_.data(), scale_min_.data() + scale_min_.size())},
              {"scale_max", std::vector<float>(scale_max_.data(), scale_max_.data() + scale_max_.size())},
              {"gamma", gamma_},
              {"C", C_},
              {"support_vectors", support_vectors()},
              {"stem_label", 1},
              {"training", training_info},
              {"libsvm_model", model_text_}};
  WriteJsonAtomic(path, doc);
}

SvmModel SvmModel::Load(const fs::path& path, const std::string& expected_layout) {
  if (!fs::exists(path))
    throw InputError(path, "segment model file does not exist (set segment.model, or run "
                           "scripts/train-segment-models to regenerate the defaults)");
  const Json doc = ReadJsonArtefact(path, kModelFormat, kModelVersion);
  JsonReader r(doc, path);
  SvmModel m;
  m.layout_ = r.String("layout");
  if (!expected_layout.empty() && m.layout_ != expected_layout)
    throw InputError(path, "model was trained on feature layout '" + m.layout_ +
                               "' but this run computes '" + expected_layout +
                               "'; retrain it or change segment.features.* to match");
  for (const auto& f : r.Raw("features")) m.feature_names_.push_back(f.get<std::string>());
  const auto lo = r.Numbers("scale_min", static_cast<int>(m.feature_names_.size()));
  const auto hi = r.Numbers("scale_max", static_cast<int>(m.feature_names_.size()));
  m.scale_min_.resize(static_cast<Eigen::Index>(lo.size()));
  m.scale_max_.resize(static_cast<Eigen::Index>(hi.size()));
  for (size_t j = 0; j < lo.size(); ++j) {
    m.scale_min_[static_cast<Eigen::Index>(j)] = static_cast<float>(lo[j]);
    m.scale_max_[static_cast<Eigen::Index>(j)] = static_cast<float>(hi[j]);
  }
  m.gamma_ = r.Number("gamma");
  m.C_ = r.Number("C");
  m.model_text_ = r.String("libsvm_model");
  m.model_ = ModelFromText(m.model_text_);
  if (!m.model_) throw InputError(path, "libsvm_model: libsvm cannot parse the embedded model");
  if (m.model_->nr_class != 2 || m.model_->param.kernel_type != RBF || m.model_->param.svm_type != C_SVC)
    throw InputError(path, "libsvm_model: expected a two-class C-SVC with an RBF kernel");
  if ((m.model_->label[0] != 1 && m.model_->label[0] != -1) || m.model_->label[0] + m.model_->label[1] != 0)
    throw InputError(path, "libsvm_model: expected labels +1 (stem) and -1 (leaf)");
  if (std::abs(m.model_->param.gamma - m.gamma_) > 1e-9 * std::max(1.0, m.gamma_))
    throw InputError(path, "gamma disagrees with the embedded libsvm model");
  m.BuildFastPath();
  return m;
}

double PrAuc(const std::vector<double>& score, const std::vector<bool>& truth,
             std::vector<std::pair<double, double>>* curve, size_t max_points) {
  std::vector<size_t> order(score.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return score[a] > score[b]; });
  const double positives = static_cast<double>(std::count(truth.begin(), truth.end(), true));
  if (positives == 0) return 0;
  double tp = 0, fp = 0, ap = 0, last_recall = 0;
  std::vector<std::pair<double, double>> full;
  for (size_t r = 0; r < order.size(); ++r) {
    (truth[order[r]] ? tp : fp) += 1;
    // Ties share one threshold: only step at the end of a run of equal scores.
    if (r + 1 < order.size() && score[order[r + 1]] == score[order[r]]) continue;
    const double recall = tp / positives, precision = tp / (tp + fp);
    ap += (recall - last_recall) * precision;
    last_recall = recall;
    full.emplace_back(recall, precision);
  }
  if (curve) {
    curve->clear();
    const size_t step = std::max<size_t>(1, full.size() / max_points);
    for (size_t i = 0; i < full.size(); i += step) curve->push_back(full[i]);
    if (!full.empty() && curve->back() != full.back()) curve->push_back(full.back());
  }
  return ap;
}

}  // namespace phenopod
