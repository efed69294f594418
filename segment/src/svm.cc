#include "phenopod/segment/svm.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <mutex>
#include <numeric>
#include <sstream>

#include <immintrin.h>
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
    svf_ = std::move(o.svf_);
    svf_norm2_ = std::move(o.svf_norm2_);
    svc_ = std::move(o.svc_);
    svt_ = std::move(o.svt_);
    svc_norm2_ = std::move(o.svc_norm2_);
    center_ = std::move(o.center_);
    bound_w_f_ = std::move(o.bound_w_f_);
    bound_w_d_ = std::move(o.bound_w_d_);
    coef_ = std::move(o.coef_);
    rho_ = o.rho_;
    prob_a_ = o.prob_a_;
    prob_b_ = o.prob_b_;
    use_avx2_ = o.use_avx2_;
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
  // The float path works on coordinates centred on the support vectors' mean: distances do not
  // change, and the smaller |x|, |s| shrink the cancellation error of |x|^2 + |s|^2 - 2 x.s.
  center_ = m > 0 ? Eigen::RowVectorXd(sv_.colwise().mean()) : Eigen::RowVectorXd::Zero(d);
  svc_ = sv_.rowwise() - center_;
  svc_norm2_ = svc_.rowwise().squaredNorm();
  svf_ = svc_.cast<float>();
  svf_norm2_ = svf_.rowwise().squaredNorm();
  svt_ = svf_.transpose();
  bound_w_d_.resize(m, 3);
  bound_w_d_.col(0) = coef_.cwiseAbs();
  bound_w_d_.col(1) = coef_.cwiseAbs().cwiseProduct(svc_norm2_.cwiseSqrt());
  bound_w_d_.col(2) = coef_.cwiseAbs().cwiseProduct(svc_norm2_);
  bound_w_f_ = bound_w_d_.cast<float>();
  if (has_probability()) {
    prob_a_ = model_->probA[0];
    prob_b_ = model_->probB[0];
  }
}

double SvmModel::ExactRow(const Eigen::Ref<const Eigen::RowVectorXd>& xs) const {
  double sum = 0;
  for (Eigen::Index j = 0; j < sv_.rows(); ++j) {
    // libsvm's k_function for RBF: the sum of squared differences, then exp(-gamma * sum).
    double d2 = 0;
    for (Eigen::Index c = 0; c < sv_.cols(); ++c) {
      const double t = xs[c] - sv_(j, c);
      d2 += t * t;
    }
    sum += coef_[j] * std::exp(-gamma_ * d2);
  }
  return sum - rho_;
}

std::vector<double> SvmModel::DecisionExact(const FeatureMatrix& x) const {
  if (x.cols() != scale_min_.size())
    throw InternalError("SvmModel::DecisionExact: feature count " + std::to_string(x.cols()) +
                        " != model's " + std::to_string(scale_min_.size()));
  std::vector<double> out(static_cast<size_t>(x.rows()));
  constexpr Eigen::Index kRows = 256;
  const int blocks = static_cast<int>((x.rows() + kRows - 1) / kRows);
  ParallelFor(blocks, [&](int b) {
    const Eigen::Index begin = b * kRows, end = std::min(x.rows(), begin + kRows);
    const Eigen::MatrixXd xs = Scale(x, begin, end);
    for (Eigen::Index i = begin; i < end; ++i) out[static_cast<size_t>(i)] = ExactRow(xs.row(i - begin));
  });
  return out;
}

namespace {

template <class T>
using RowMatrix = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// exp(-gamma |x - s|^2) for centred rows x against centred support vectors s, as
// exp(gamma (2 x.s - |x|^2 - |s|^2)): the cross terms are one matrix product.
template <class T>
RowMatrix<T> KernelBlock(const RowMatrix<T>& xc, const RowMatrix<T>& svc,
                         const Eigen::Matrix<T, Eigen::Dynamic, 1>& sn, T g) {
  const Eigen::Array<T, Eigen::Dynamic, 1> gxn = g * xc.rowwise().squaredNorm().array();
  const Eigen::Array<T, 1, Eigen::Dynamic> gsn = g * sn.transpose().array();
  RowMatrix<T> k(xc.rows(), svc.rows());
  k.noalias() = xc * svc.transpose();
  k.array() = (((T(2) * g) * k.array()).colwise() - gxn).rowwise() - gsn;
  k.array() = k.array().min(T(0)).exp();
  return k;
}

// Forward error bound of a decision value computed by KernelBlock in a type of unit roundoff u
// (Higham's gamma_k = k u / (1 - k u) bounds, rounded up, then doubled for safety). For support
// vector s the squared distance |x|^2 + |s|^2 - 2 x.s carries at most (d + 8) u (|x| + |s|)^2
// absolute error (the dot product, the two sums, rounding the centred x to the type); gamma times
// that is the kernel's relative error, plus 8 u for exp() and its argument (a e^-a u <= u / e).
// Weighted by |coef_s| K_s and summed: w = K * [|c|, |c||s|, |c||s|^2] gives
// sum |c| K (|x| + |s|)^2 = |x|^2 w0 + 2 |x| w1 + w2. `sum_terms` adds the error of summing the
// m terms in the type itself (0 when the sum is taken in double from float kernels).
double DecisionBound(double gamma, Eigen::Index d, double u, double x_norm2, double w0, double w1,
                     double w2, double sum_terms) {
  const double spread = x_norm2 * w0 + 2.0 * std::sqrt(x_norm2) * w1 + w2;
  return 2.0 * (gamma * static_cast<double>(d + 8) * u * spread + (8.0 + sum_terms) * u * w0) * (1.0 + 1e-3);
}

// One row of the float path fused into a single pass over its kernel row, with AVX2 and FMA:
// k_j = exp(min(0, 2 g dot_j - g |x|^2 - g |s_j|^2)), the decision sum of coef_j k_j in double,
// and the three bound sums of w_j k_j in float. Eigen here is built for SSE2 only (no -march, see
// CMakeLists.txt), and as four array passes over the block. Measurably faster: on the bench
// cloud (field model, 2476 support vectors, 20000 rows) the Eigen path took 0.40 s CPU, this
// kernel 0.19-0.21 s with Eigen's matrix product and 0.17 s with its own dot products
// (svm_predict 2.9 s CPU in the same run).
// exp() is Cephes' expf (as Eigen's pexp<float>): relative error about 1 ulp, inside the 8 u the
// bound allows; arguments below -87 give 0 (exp(-87) < 1.7e-38, covered by DecisionBound's
// absolute term).
// The dot products x.s come from the support vectors stored transposed (svt[c * m + j]), 32
// at a time in 8 independent FMA chains, instead of Eigen's SSE matrix product.
__attribute__((target("avx2,fma"))) void FusedRowAvx2(const float* x, const float* svt, Eigen::Index d,
                                                      const float* gsn, float gxn, float g2,
                                                      const double* coef, const float* w0, const float* w1,
                                                      const float* w2, Eigen::Index m, double& dec, double* w) {
  const __m256 log2e = _mm256_set1_ps(1.44269504088896341f), c1 = _mm256_set1_ps(0.693359375f),
               c2 = _mm256_set1_ps(-2.12194440e-4f), lo = _mm256_set1_ps(-87.0f), zero = _mm256_setzero_ps(),
               one = _mm256_set1_ps(1.0f);
  const __m256 p0 = _mm256_set1_ps(1.9875691500e-4f), p1 = _mm256_set1_ps(1.3981999507e-3f),
               p2 = _mm256_set1_ps(8.3334519073e-3f), p3 = _mm256_set1_ps(4.1665795894e-2f),
               p4 = _mm256_set1_ps(1.6666665459e-1f), p5 = _mm256_set1_ps(5.0000001201e-1f);
  const __m256 vg2 = _mm256_set1_ps(g2), vgxn = _mm256_set1_ps(gxn);
  __m256d acc0 = _mm256_setzero_pd(), acc1 = _mm256_setzero_pd();
  __m256 s0 = zero, s1 = zero, s2 = zero;
  alignas(32) float dot[32];
  Eigen::Index j = 0;
  for (; j + 8 <= m; j += 8) {
    if (j % 32 == 0) {
      if (j + 32 <= m) {
        __m256 e0 = zero, e1 = zero, e2 = zero, e3 = zero, o0 = zero, o1 = zero, o2 = zero, o3 = zero;
        Eigen::Index c = 0;
        for (; c + 2 <= d; c += 2) {
          const float* r0 = svt + c * m + j;
          const float* r1 = r0 + m;
          const __m256 xa = _mm256_set1_ps(x[c]), xb = _mm256_set1_ps(x[c + 1]);
          e0 = _mm256_fmadd_ps(xa, _mm256_loadu_ps(r0), e0);
          e1 = _mm256_fmadd_ps(xa, _mm256_loadu_ps(r0 + 8), e1);
          e2 = _mm256_fmadd_ps(xa, _mm256_loadu_ps(r0 + 16), e2);
          e3 = _mm256_fmadd_ps(xa, _mm256_loadu_ps(r0 + 24), e3);
          o0 = _mm256_fmadd_ps(xb, _mm256_loadu_ps(r1), o0);
          o1 = _mm256_fmadd_ps(xb, _mm256_loadu_ps(r1 + 8), o1);
          o2 = _mm256_fmadd_ps(xb, _mm256_loadu_ps(r1 + 16), o2);
          o3 = _mm256_fmadd_ps(xb, _mm256_loadu_ps(r1 + 24), o3);
        }
        for (; c < d; ++c) {
          const float* r0 = svt + c * m + j;
          const __m256 xa = _mm256_set1_ps(x[c]);
          e0 = _mm256_fmadd_ps(xa, _mm256_loadu_ps(r0), e0);
          e1 = _mm256_fmadd_ps(xa, _mm256_loadu_ps(r0 + 8), e1);
          e2 = _mm256_fmadd_ps(xa, _mm256_loadu_ps(r0 + 16), e2);
          e3 = _mm256_fmadd_ps(xa, _mm256_loadu_ps(r0 + 24), e3);
        }
        _mm256_store_ps(dot, _mm256_add_ps(e0, o0));
        _mm256_store_ps(dot + 8, _mm256_add_ps(e1, o1));
        _mm256_store_ps(dot + 16, _mm256_add_ps(e2, o2));
        _mm256_store_ps(dot + 24, _mm256_add_ps(e3, o3));
      } else {
        for (Eigen::Index t = j; t < std::min<Eigen::Index>(m, j + 32); ++t) {
          float acc = 0;
          for (Eigen::Index c = 0; c < d; ++c) acc += x[c] * svt[c * m + t];
          dot[t - j] = acc;
        }
      }
    }
    __m256 a = _mm256_sub_ps(_mm256_fmsub_ps(vg2, _mm256_load_ps(dot + (j % 32)), vgxn), _mm256_loadu_ps(gsn + j));
    a = _mm256_min_ps(a, zero);
    const __m256 tiny = _mm256_cmp_ps(a, lo, _CMP_LT_OQ);
    a = _mm256_max_ps(a, lo);
    const __m256 fx = _mm256_round_ps(_mm256_mul_ps(a, log2e), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    __m256 r = _mm256_fnmadd_ps(fx, c1, a);
    r = _mm256_fnmadd_ps(fx, c2, r);
    __m256 y = _mm256_fmadd_ps(p0, r, p1);
    y = _mm256_fmadd_ps(y, r, p2);
    y = _mm256_fmadd_ps(y, r, p3);
    y = _mm256_fmadd_ps(y, r, p4);
    y = _mm256_fmadd_ps(y, r, p5);
    y = _mm256_fmadd_ps(y, _mm256_mul_ps(r, r), _mm256_add_ps(r, one));
    const __m256i e = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(fx), _mm256_set1_epi32(127)), 23);
    __m256 k = _mm256_mul_ps(y, _mm256_castsi256_ps(e));
    k = _mm256_andnot_ps(tiny, k);
    acc0 = _mm256_fmadd_pd(_mm256_loadu_pd(coef + j), _mm256_cvtps_pd(_mm256_castps256_ps128(k)), acc0);
    acc1 = _mm256_fmadd_pd(_mm256_loadu_pd(coef + j + 4), _mm256_cvtps_pd(_mm256_extractf128_ps(k, 1)), acc1);
    s0 = _mm256_fmadd_ps(_mm256_loadu_ps(w0 + j), k, s0);
    s1 = _mm256_fmadd_ps(_mm256_loadu_ps(w1 + j), k, s1);
    s2 = _mm256_fmadd_ps(_mm256_loadu_ps(w2 + j), k, s2);
  }
  alignas(32) double a4[4];
  _mm256_store_pd(a4, _mm256_add_pd(acc0, acc1));
  double sum = (a4[0] + a4[1]) + (a4[2] + a4[3]);
  alignas(32) float f0[8], f1[8], f2[8];
  _mm256_store_ps(f0, s0);
  _mm256_store_ps(f1, s1);
  _mm256_store_ps(f2, s2);
  double t0 = 0, t1 = 0, t2 = 0;
  for (int l = 0; l < 8; ++l) {
    t0 += f0[l];
    t1 += f1[l];
    t2 += f2[l];
  }
  for (; j < m; ++j) {
    float dj = 0;
    for (Eigen::Index c = 0; c < d; ++c) dj += x[c] * svt[c * m + j];
    const float k = std::exp(std::min(0.0f, g2 * dj - gxn - gsn[j]));
    sum += coef[j] * static_cast<double>(k);
    t0 += static_cast<double>(w0[j] * k);
    t1 += static_cast<double>(w1[j] * k);
    t2 += static_cast<double>(w2[j] * k);
  }
  dec = sum;
  w[0] = t0;
  w[1] = t1;
  w[2] = t2;
}

}  // namespace

std::vector<double> SvmModel::Decision(const FeatureMatrix& x, DecisionStats* stats) const {
  if (x.cols() != scale_min_.size())
    throw InternalError("SvmModel::Decision: feature count " + std::to_string(x.cols()) +
                        " != model's " + std::to_string(scale_min_.size()));
  const Eigen::Index n = x.rows(), d = x.cols(), m = svf_.rows();
  std::vector<double> out(static_cast<size_t>(n));
  // Rows per block: the block's kernel matrix (kRows x support vectors floats) stays in cache.
  constexpr Eigen::Index kRows = 128;
  const int blocks = static_cast<int>((n + kRows - 1) / kRows);
  constexpr double u_float = 1.0 / (1 << 24), u_double = 1.0 / (1ull << 53);
  std::vector<char> tier(static_cast<size_t>(n), 0);  // 1 = double batch, 2 = exact
  const bool avx2 = use_avx2_ && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  const Eigen::VectorXf gsn_f = static_cast<float>(gamma_) * svf_norm2_;
  // Kernels the float exp() flushes to 0 (exp(-87) < 1.7e-38), at most all of them.
  const double tiny_mass = 1.7e-38 * (m > 0 ? bound_w_d_.col(0).sum() : 0.0) * 2.0;
  ParallelFor(blocks, [&](int b) {
    const Eigen::Index begin = b * kRows, rows = std::min(n, begin + kRows) - begin;
    const RowMatrix<double> xs_d = Scale(x, begin, begin + rows);  // what libsvm is given
    const RowMatrix<double> xc_d = xs_d.rowwise() - center_;
    const RowMatrix<float> xc = xc_d.cast<float>();
    std::vector<Eigen::Index> again;
    // The sums over support vectors in double: their own error is then negligible.
    auto check = [&](Eigen::Index r, double sum, double w0, double w1, double w2) {
      const double dec = sum - rho_;
      const double bound = DecisionBound(gamma_, d, u_float, xc.row(r).squaredNorm(), w0, w1, w2, 0.0) + tiny_mass;
      out[static_cast<size_t>(begin + r)] = dec;
      if (std::abs(dec) <= bound) again.push_back(r);
    };
    if (avx2) {
      const float g = static_cast<float>(gamma_);
      for (Eigen::Index r = 0; r < rows; ++r) {
        double sum, w[3];
        FusedRowAvx2(xc.row(r).data(), svt_.data(), d, gsn_f.data(), g * xc.row(r).squaredNorm(), 2.0f * g, coef_.data(),
                     bound_w_f_.col(0).data(), bound_w_f_.col(1).data(), bound_w_f_.col(2).data(), m, sum, w);
        check(r, sum, w[0], w[1], w[2]);
      }
    } else {
      const RowMatrix<float> k = KernelBlock<float>(xc, svf_, svf_norm2_, static_cast<float>(gamma_));
      const Eigen::MatrixXf w = k * bound_w_f_;
      for (Eigen::Index r = 0; r < rows; ++r)
        check(r, k.row(r).cast<double>().dot(coef_.transpose()), w(r, 0), w(r, 1), w(r, 2));
    }
    if (again.empty()) return;
    RowMatrix<double> xa(static_cast<Eigen::Index>(again.size()), d);
    for (size_t a = 0; a < again.size(); ++a) xa.row(static_cast<Eigen::Index>(a)) = xc_d.row(again[a]);
    const RowMatrix<double> kd = KernelBlock<double>(xa, svc_, svc_norm2_, gamma_);
    const Eigen::VectorXd dec_d = kd * coef_;
    const Eigen::MatrixXd wd = kd * bound_w_d_;
    for (size_t a = 0; a < again.size(); ++a) {
      const Eigen::Index r = again[a], ai = static_cast<Eigen::Index>(a);
      const size_t i = static_cast<size_t>(begin + r);
      const double dec = dec_d[ai] - rho_;
      const double bound = DecisionBound(gamma_, d, u_double, xa.row(ai).squaredNorm(), wd(ai, 0), wd(ai, 1), wd(ai, 2),
                                         static_cast<double>(m)) + 4.0 * u_double * std::abs(rho_);
      if (std::abs(dec) <= bound) {
        out[i] = ExactRow(xs_d.row(r));
        tier[i] = 2;
      } else {
        out[i] = dec;
        tier[i] = 1;
      }
    }
  });
  if (stats) {
    stats->exact_rows = static_cast<size_t>(std::count(tier.begin(), tier.end(), 2));
    stats->double_rows = stats->exact_rows + static_cast<size_t>(std::count(tier.begin(), tier.end(), 1));
  }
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
