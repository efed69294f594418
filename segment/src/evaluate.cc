#include "phenopod/segment/evaluate.h"

#include <algorithm>
#include <array>

#include <nanoflann.hpp>

#include "phenopod/core/error.h"
#include "phenopod/core/labels.h"
#include "phenopod/core/parallel.h"
#include "phenopod/core/ply.h"
#include "phenopod/core/stage.h"

namespace phenopod {
namespace fs = std::filesystem;
namespace {

struct Adaptor {
  const Points3f& p;
  size_t kdtree_get_point_count() const { return p.size(); }
  float kdtree_get_pt(size_t i, size_t d) const { return p[i][static_cast<int>(d)]; }
  template <class B>
  bool kdtree_get_bbox(B&) const {
    return false;
  }
};
using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, Adaptor>, Adaptor, 3, uint32_t>;

Points3f PointsOf(const PlyCloud& c) {
  Points3f p(c.size());
  const auto &x = c.Column("x").values, &y = c.Column("y").values, &z = c.Column("z").values;
  for (size_t i = 0; i < c.size(); ++i) p[i] = Eigen::Vector3f(float(x[i]), float(y[i]), float(z[i]));
  return p;
}

constexpr int kLabels = 8;

}  // namespace

std::vector<int> TransferLabels(const Points3f& points, const Points3f& gt_points,
                                const std::vector<int>& gt_labels, double tolerance) {
  std::vector<int> out(points.size(), -1);
  if (gt_points.empty()) return out;
  Adaptor a{gt_points};
  Tree tree(3, a, nanoflann::KDTreeSingleIndexAdaptorParams(16));
  tree.buildIndex();
  const float tol2 = static_cast<float>(tolerance * tolerance);
  const int blocks = static_cast<int>((points.size() + 1023) / 1024);
  ParallelFor(blocks, [&](int b) {
    const size_t end = std::min(points.size(), static_cast<size_t>(b + 1) * 1024);
    for (size_t i = static_cast<size_t>(b) * 1024; i < end; ++i) {
      uint32_t idx;
      float d2;
      if (tree.knnSearch(points[i].data(), 1, &idx, &d2) == 1 && d2 <= tol2) out[i] = gt_labels[idx];
    }
  });
  return out;
}

void ReadGroundTruth(const fs::path& gt_dir, Points3f& points, std::vector<int>& labels) {
  const fs::path path = gt_dir / "points.ply";
  const PlyCloud gt = ReadPly(path, {.non_finite = NonFinitePolicy::kDrop});
  RequireColumns(gt, path, {"label"});
  points = PointsOf(gt);
  const auto& l = gt.Column("label").values;
  labels.assign(l.begin(), l.end());
  for (int v : labels)
    if (v < 0 || v >= kLabels) throw InputError(path, "label " + std::to_string(v) + " is not in the label enum 0..7");
}

Json LabelMetrics(const std::vector<int>& truth, const std::vector<uint8_t>& predicted) {
  std::array<std::array<size_t, kLabels>, kLabels> confusion{};
  for (size_t i = 0; i < truth.size(); ++i) {
    if (truth[i] < 0) continue;
    confusion[static_cast<size_t>(truth[i])][std::min<size_t>(predicted[i], kLabels - 1)]++;
  }
  const size_t stem = LabelValue(Label::kStem), leaf = LabelValue(Label::kLeaf);
  size_t total = 0, correct = 0;
  for (size_t t : {stem, leaf}) {
    for (size_t p = 0; p < kLabels; ++p) total += confusion[t][p];
    correct += confusion[t][t];
  }
  Json classes = Json::object();
  for (size_t c : {stem, leaf}) {
    size_t tp = confusion[c][c], fn = 0, fp = 0;
    for (size_t p = 0; p < kLabels; ++p)
      if (p != c) fn += confusion[c][p];
    for (size_t t : {stem, leaf})
      if (t != c) fp += confusion[t][c];
    auto ratio = [](size_t a, size_t b) { return b ? Json(double(a) / double(b)) : Json(nullptr); };
    classes[LabelName(static_cast<Label>(c))] = {{"precision", ratio(tp, tp + fp)},
                                                 {"recall", ratio(tp, tp + fn)},
                                                 {"iou", ratio(tp, tp + fp + fn)},
                                                 {"points", tp + fn}};
  }
  Json matrix = Json::array();
  for (const auto& row : confusion) matrix.push_back(row);
  return {{"accuracy", total ? Json(double(correct) / double(total)) : Json(nullptr)},
          {"stem_leaf_points", total},
          {"classes", classes},
          {"confusion", matrix}};
}

Json EvaluateSegmentation(const fs::path& work, const fs::path& gt_dir, double tolerance) {
  if (tolerance <= 0) throw UsageError("--tolerance-m must be > 0");
  RequireCompleteStage(work, "segment");
  const fs::path labels_path = work / "segment" / "labels.ply";
  const PlyCloud cloud = ReadPly(labels_path, {.non_finite = NonFinitePolicy::kReject});
  RequireColumns(cloud, labels_path, {"label", "label_svm", "prob_stem"});
  Points3f gt_points;
  std::vector<int> gt_labels;
  ReadGroundTruth(gt_dir, gt_points, gt_labels);
  const Points3f points = PointsOf(cloud);
  const std::vector<int> truth = TransferLabels(points, gt_points, gt_labels, tolerance);
  const size_t unmatched = static_cast<size_t>(std::count(truth.begin(), truth.end(), -1));
  auto labels_of = [&](const std::string& name) {
    const auto& v = cloud.Column(name).values;
    return std::vector<uint8_t>(v.begin(), v.end());
  };
  return {{"format", "phenopod.segment_evaluation"},
          {"version", 1},
          {"labels", labels_path.string()},
          {"gt", (gt_dir / "points.ply").string()},
          {"tolerance_m", tolerance},
          {"points", points.size()},
          {"matched", points.size() - unmatched},
          {"unmatched", unmatched},
          {"label_order", {"unlabeled", "stem", "leaf", "ground", "structure", "weed", "crop", "other_plant"}},
          {"svm", LabelMetrics(truth, labels_of("label_svm"))},
          {"svm_crf", LabelMetrics(truth, labels_of("label"))}};
}

}  // namespace phenopod
