// Temporal consistency across the overlapping frames of a row pass (ours, beyond the paper):
// crop components are linked through frames by projecting their points with the known cart
// motion, and each linked set (a track: one object seen in several frames) is judged on its
// best view. A weed cut by the image edge, or one just above the per-frame area bound, is
// judged by the view that shows it whole; a plant cut by the edge keeps its label because the
// next frames show it large at the predicted position.
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <opencv2/imgproc.hpp>

#include <spdlog/spdlog.h>

#include "phenopod/segment/crop_stage.h"

namespace phenopod::crop {
namespace {

struct Component {
  std::vector<int32_t> pixels;
  std::vector<Eigen::Vector4f> points;  // homogeneous camera-frame points of the pixels
  double area_m2 = 0;
};

struct FrameComponents {
  cv::Mat labels;                   // CV_32S, 0 = none; components below min px are 0 here too
  std::vector<Component> comps;     // index = label - 1
};

int Find(std::vector<int>& parent, int a) {
  while (parent[static_cast<size_t>(a)] != a) a = parent[static_cast<size_t>(a)] = parent[static_cast<size_t>(parent[static_cast<size_t>(a)])];
  return a;
}

}  // namespace

double TopViewArea(const Frame& fr, size_t i, const Eigen::Vector3f& up_cam, double focal_px) {
  // Horizontal area of the surface seen through the pixel (a level leaf): (z/f)^2 cos(alpha) /
  // |ray . up| = (z/f)^2 z / |p . up|, the denominator bounded for grazing rays.
  const Eigen::Vector3f p(fr.x[i], fr.y[i], fr.z[i]);
  const double denom = std::max(std::abs(static_cast<double>(p.dot(up_cam))), 0.2 * p.norm());
  const double s = p.z() / focal_px;
  return s * s * p.z() / denom;
}

TrackSummary ConfirmAcrossFrames(std::vector<PassFrame>& pass, Crop crop, const PinholeIntrinsics& k, const CropOptions& o) {
  TrackSummary summary;
  const double min_area_cm2 = crop == Crop::kBroccoli ? o.broccoli.min_track_area_cm2 : 0.0;
  const double min_reappear = crop == Crop::kBroccoli ? o.broccoli.track_min_reappear : o.greenbean.track_min_reappear;
  const double vote = crop == Crop::kBroccoli ? o.broccoli.track_vote : o.greenbean.track_vote;
  if (o.track_frames <= 0 || (min_area_cm2 <= 0 && min_reappear <= 0 && vote <= 0)) return summary;
  const size_t nf = pass.size();
  std::vector<FrameComponents> fc(nf);
  std::vector<int> base(nf + 1, 0);  // global node id = base[frame] + comp
  for (size_t f = 0; f < nf; ++f) {
    const Frame& fr = *pass[f].frame;
    std::vector<uint8_t> crop_px(fr.size());
    for (size_t i = 0; i < crop_px.size(); ++i) crop_px[i] = pass[f].result->labels[i] == 6;
    cv::Mat lab;
    const int count = cv::connectedComponents(cv::Mat(fr.height, fr.width, CV_8U, crop_px.data()), lab, 8, CV_32S);
    std::vector<std::vector<int32_t>> px(static_cast<size_t>(count));
    const int32_t* l = lab.ptr<int32_t>(0);
    for (size_t i = 0; i < crop_px.size(); ++i)
      if (l[i] > 0) px[static_cast<size_t>(l[i])].push_back(static_cast<int32_t>(i));
    std::vector<int32_t> renumber(static_cast<size_t>(count), 0);
    const Eigen::Vector3f up = pass[f].pose.topLeftCorner<3, 3>().row(2).transpose().cast<float>();
    for (int c = 1; c < count; ++c) {
      if (static_cast<double>(px[static_cast<size_t>(c)].size()) < o.min_detection_px) continue;
      Component comp;
      comp.pixels = std::move(px[static_cast<size_t>(c)]);
      for (int32_t i : comp.pixels) comp.area_m2 += TopViewArea(fr, static_cast<size_t>(i), up, k.fx);
      comp.points.reserve(comp.pixels.size());
      for (int32_t i : comp.pixels)
        comp.points.emplace_back(fr.x[static_cast<size_t>(i)], fr.y[static_cast<size_t>(i)], fr.z[static_cast<size_t>(i)], 1.0f);
      fc[f].comps.push_back(std::move(comp));
      renumber[static_cast<size_t>(c)] = static_cast<int32_t>(fc[f].comps.size());
    }
    int32_t* lw = lab.ptr<int32_t>(0);
    for (size_t i = 0; i < crop_px.size(); ++i) lw[i] = renumber[static_cast<size_t>(lw[i])];
    fc[f].labels = lab;
    base[f + 1] = base[f] + static_cast<int>(fc[f].comps.size());
  }
  const int nodes = base[nf];
  std::vector<int> parent(static_cast<size_t>(nodes));
  std::iota(parent.begin(), parent.end(), 0);
  // Links: the points of a component, moved into frame j by the two capture poses and
  // projected, land on a component of frame j at the depth frame j measured there.
  const float tol = static_cast<float>(o.track_max_depth_m);
  std::vector<int> hits;
  // Per component: frames that should show it again (most of its points project inside them)
  // and those that do (a link).
  std::vector<int> seen(static_cast<size_t>(nodes), 0), confirmed(static_cast<size_t>(nodes), 0);
  const size_t span = static_cast<size_t>(o.track_frames);
  for (size_t f = 0; f < nf; ++f) {
    for (size_t g = f > span ? f - span : 0; g < nf && g <= f + span; ++g) {
      if (g == f) continue;
      const Frame& fg = *pass[g].frame;
      const Eigen::Matrix4f m = (pass[g].pose.inverse() * pass[f].pose).cast<float>();
      const int32_t* lg = fg.size() ? fc[g].labels.ptr<int32_t>(0) : nullptr;
      for (size_t c = 0; c < fc[f].comps.size(); ++c) {
        hits.assign(fc[g].comps.size() + 1, 0);
        int inside = 0;
        const uint8_t* vg = fg.valid.data();
        const float* zg = fg.z.data();
        for (const Eigen::Vector4f& p : fc[f].comps[c].points) {
          const Eigen::Vector4f q = m * p;
          if (!(q.z() > 0)) continue;
          const double u = k.fx * q.x() / q.z() + k.cx, v = k.fy * q.y() / q.z() + k.cy;
          if (!(u >= 0 && v >= 0 && u < fg.width && v < fg.height)) continue;
          ++inside;
          const size_t j = static_cast<size_t>(static_cast<int>(v)) * fg.width + static_cast<size_t>(static_cast<int>(u));
          if (!vg[j] || !(std::abs(zg[j] - q.z()) <= tol)) continue;
          ++hits[static_cast<size_t>(lg[j])];
        }
        if (inside == 0) continue;
        const size_t node = static_cast<size_t>(base[f]) + c;
        const bool expected = inside >= 0.5 * fc[f].comps[c].pixels.size();
        seen[node] += expected;
        bool linked = false;
        for (size_t d = 1; d < hits.size(); ++d)
          // Relative to the smaller side: a plant that the next frame shows in pieces links to
          // each piece, and a piece to the whole plant.
          if (hits[d] > 0 && hits[d] >= o.track_min_overlap * std::min<double>(inside, fc[g].comps[d - 1].pixels.size())) {
            linked = true;
            const int a = Find(parent, base[f] + static_cast<int>(c)), b = Find(parent, base[g] + static_cast<int>(d) - 1);
            if (a != b) parent[static_cast<size_t>(std::max(a, b))] = std::min(a, b);
          }
        confirmed[node] += expected && linked;
      }
    }
  }
  std::vector<double> best(static_cast<size_t>(nodes), 0.0);
  for (size_t f = 0; f < nf; ++f)
    for (size_t c = 0; c < fc[f].comps.size(); ++c) {
      const int r = Find(parent, base[f] + static_cast<int>(c));
      best[static_cast<size_t>(r)] = std::max(best[static_cast<size_t>(r)], fc[f].comps[c].area_m2);
    }
  for (size_t f = 0; f < nf; ++f)
    for (size_t c = 0; c < fc[f].comps.size(); ++c) {
      const int r = Find(parent, base[f] + static_cast<int>(c));
      if (r == base[f] + static_cast<int>(c)) ++summary.tracks;
      const size_t node = static_cast<size_t>(base[f]) + c;
      const bool small = best[static_cast<size_t>(r)] * 1e4 < min_area_cm2;
      const bool flicker = min_reappear > 0 && seen[node] > 0 && confirmed[node] < min_reappear * seen[node];
      if (!small && !flicker) {
        if (spdlog::should_log(spdlog::level::trace)) {
          double su = 0, sv = 0;
          for (int32_t i : fc[f].comps[c].pixels) su += i % pass[f].frame->width, sv += i / pass[f].frame->width;
          const double n = static_cast<double>(fc[f].comps[c].pixels.size());
          spdlog::trace("track keep: frame {} component at ({:.0f}, {:.0f}) {} px {:.1f} cm2, track {} best {:.1f} cm2, seen again in {} of {} frames", f, su / n, sv / n,
                        fc[f].comps[c].pixels.size(), fc[f].comps[c].area_m2 * 1e4, r, best[static_cast<size_t>(r)] * 1e4, confirmed[node], seen[node]);
        }
        continue;
      }
      summary.flicker_components += flicker;
      ++summary.rejected_components;
      {
        double su = 0, sv = 0;
        for (int32_t i : fc[f].comps[c].pixels) su += i % pass[f].frame->width, sv += i / pass[f].frame->width;
        const double n = static_cast<double>(fc[f].comps[c].pixels.size());
        spdlog::debug("track reject: frame {} component at ({:.0f}, {:.0f}) {} px {:.1f} cm2, track best {:.1f} cm2, seen again in {} of {} frames", f, su / n, sv / n,
                      fc[f].comps[c].pixels.size(), fc[f].comps[c].area_m2 * 1e4, best[static_cast<size_t>(r)] * 1e4, confirmed[node], seen[node]);
      }
      FrameResult& res = *pass[f].result;
      for (int32_t i : fc[f].comps[c].pixels)
        res.labels[static_cast<size_t>(i)] = res.height_m[static_cast<size_t>(i)] > o.weed_min_height_m ? 5 : 3;
    }
  spdlog::debug("tracks: {} components, {} tracks, {} components relabelled weed", nodes, summary.tracks, summary.rejected_components);

  // Pixel vote across views: each point of a frame is looked up in the other frames of the
  // span that see it (it projects inside them onto a measured depth within tolerance); it is
  // crop when at least `vote` of those views, its own included, label it crop. A leaf that
  // passes the seed rules in only some of the ~8 frames that show it is recovered in the rest,
  // and a pixel that only one view calls crop is dropped.
  if (vote <= 0) return summary;
  std::vector<std::vector<uint8_t>> snapshot(nf);
  for (size_t f = 0; f < nf; ++f) snapshot[f] = pass[f].result->labels;
  // Invalid pixels read as unlabelled (0), so one test covers both (no per-pass copy of the
  // depths: fresh multi-megabyte arrays cost page faults).
  for (size_t f = 0; f < nf; ++f)
    for (size_t i = 0; i < snapshot[f].size(); ++i)
      if (!pass[f].frame->valid[i]) snapshot[f][i] = 0;
  std::vector<uint8_t> views, crop_views;
  std::vector<int32_t> voters;           // the pixels that take part, in pixel order
  std::vector<Eigen::Vector4f> points;   // ... and their homogeneous camera-frame points
  for (size_t f = 0; f < nf; ++f) {
    const Frame& fr = *pass[f].frame;
    FrameResult& res = *pass[f].result;
    const size_t n = fr.size();
    views.assign(n, 0);
    crop_views.assign(n, 0);
    voters.clear();
    points.clear();
    for (size_t i = 0; i < n; ++i)
      if (fr.valid[i] && snapshot[f][i] != 0) {
        views[i] = 1, crop_views[i] = snapshot[f][i] == 6;
        if (res.height_m[i] >= o.min_crop_height_m) {
          voters.push_back(static_cast<int32_t>(i));
          points.emplace_back(fr.x[i], fr.y[i], fr.z[i], 1.0f);
        }
      }
    const float fx = static_cast<float>(k.fx), fy = static_cast<float>(k.fy);
    const float cx = static_cast<float>(k.cx), cy = static_cast<float>(k.cy);
    for (size_t g = f > span ? f - span : 0; g < nf && g <= f + span; ++g) {
      if (g == f) continue;
      const Frame& fg = *pass[g].frame;
      const Eigen::Matrix4f m = (pass[g].pose.inverse() * pass[f].pose).cast<float>();
      const uint8_t* lg = snapshot[g].data();
      const float* zg = fg.z.data();
      const float wg = static_cast<float>(fg.width), hg = static_cast<float>(fg.height);
      for (size_t e = 0; e < voters.size(); ++e) {
        const Eigen::Vector4f q = m * points[e];
        if (!(q.z() > 0)) continue;
        const float u = fx * q.x() / q.z() + cx;
        const float v = fy * q.y() / q.z() + cy;
        if (!(u >= 0 && v >= 0 && u < wg && v < hg)) continue;
        const size_t j = static_cast<size_t>(static_cast<int>(v)) * fg.width + static_cast<size_t>(static_cast<int>(u));
        if (lg[j] == 0 || !(std::abs(zg[j] - q.z()) <= tol)) continue;
        const size_t i = static_cast<size_t>(voters[e]);
        ++views[i];
        crop_views[i] += lg[j] == 6;
      }
    }
    for (size_t i = 0; i < n; ++i) {
      if (!views[i]) continue;
      const bool is_crop = res.height_m[i] >= o.min_crop_height_m && crop_views[i] >= vote * views[i];
      const uint8_t label = is_crop ? 6 : (res.height_m[i] > o.weed_min_height_m ? 5 : 3);
      summary.voted_crop += label == 6 && res.labels[i] != 6;
      summary.voted_background += label != 6 && res.labels[i] == 6;
      res.labels[i] = label;
    }
  }
  spdlog::debug("vote: {} pixels became crop, {} background", summary.voted_crop, summary.voted_background);
  return summary;
}

}  // namespace phenopod::crop
