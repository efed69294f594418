#include "phenopod/phenotype/stem_width.h"

#include <algorithm>
#include <climits>
#include <limits>
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <numeric>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <opencv2/videoio.hpp>
#include <sstream>

#include "phenopod/core/atomic_file.h"
#include "phenopod/core/cli.h"
#include "phenopod/core/error.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/scan.h"
#include "phenopod/core/stage.h"
#include "phenopod/phenotype/stem_width_internal.h"

namespace phenopod {
namespace fs = std::filesystem;

void StemWidthOptions::Declare(OptionSet& s) {
  s.Add("camera", &camera, "rig camera that filmed the row", NonEmpty());
  s.Add("window.x", &window_x, "left edge of the fixed window, px", AtLeast(0));
  s.Add("window.y", &window_y, "top edge of the fixed window, px", AtLeast(0));
  s.Add("window.width", &window_width, "window width, px", AtLeast(16));
  s.Add("window.height", &window_height, "window height, px; 0 = to the bottom of the frame", AtLeast(0));
  s.Add("canny.low", &canny_low, "Canny lower hysteresis threshold", GreaterThan(0.0));
  s.Add("canny.high", &canny_high, "Canny upper hysteresis threshold", GreaterThan(0.0));
  s.AddOrdered("canny.low", &canny_low, "canny.high", &canny_high);
  s.Add("canny.green_red", &canny_green_red, "also cut the mask along Canny edges of weight x (G - R) + 128 at half resolution: leaves of a stem's grey but greener (0 = off, the paper)", AtLeast(0.0));
  s.Add("dilate.width", &dilate_width, "dilation rectangle width, px (paper: 25)", AtLeast(1));
  s.Add("dilate.height", &dilate_height, "dilation rectangle height, px (paper: 3)", AtLeast(1));
  s.Add("erode.size", &erode_size, "erosion square side, px (paper: 15)", AtLeast(1));
  s.Add("components.min_area_px", &min_area_px, "smallest component kept as a stem", AtLeast(1));
  s.Add("components.bands", &bands, "horizontal bands the mask is cut into before labelling (1 = the paper)", AtLeast(1));
  s.Add("components.cut_edges_px", &cut_edges_px, "cut the inverted mask along Canny edges dilated by this square (0 = off, the paper)", AtLeast(0));
  s.Add("components.min_solidity", &min_solidity, "least ratio of a component's area to its convex hull's (0 = off, the paper)", InRange(0.0, 1.0));
  s.Add("components.min_eccentricity", &min_eccentricity, "least eccentricity of a stem component", InRange(0.0, 1.0));
  s.Add("components.max_tilt_deg", &max_tilt_deg, "largest tilt of a stem component from vertical", InRange(0.0, 90.0));
  s.Add("lines", &lines, "horizontal lines the pixel width is read on (paper: N = 8)", AtLeast(1));
  s.Add("min_lines", &min_lines, "lines a detection must cross", AtLeast(1));
  s.Add("lines_median", &lines_median, "a detection's pixel width is the median of its lines, not their mean (the paper)");
  s.Add("correct.morphology", &correct_morphology, "add back the width the dilate/erode pair removes");
  s.Add("correct.view_angle", &correct_view_angle, "scale widths by cos of the view angle off the optical axis");
  s.Add("correct.surface_depth", &correct_surface_depth, "LIDAR and flow see the stem surface: add the half width to the depth");
  s.Add("flow.scale", &flow_scale, "the window is resized by this before Farneback flow", InRange(0.1, 1.0));
  s.Add("flow.pyr_scale", &flow_pyr_scale, "Farneback pyramid scale", InRange(0.1, 0.9));
  s.Add("flow.levels", &flow_levels, "Farneback pyramid levels", AtLeast(1));
  s.Add("flow.winsize", &flow_winsize, "Farneback averaging window", AtLeast(3));
  s.Add("flow.iterations", &flow_iterations, "Farneback iterations per level", AtLeast(1));
  s.Add("flow.poly_n", &flow_poly_n, "Farneback polynomial neighbourhood (5 or 7)", InRange(5, 7));
  s.Add("flow.poly_sigma", &flow_poly_sigma, "Farneback polynomial Gaussian sigma", GreaterThan(0.0));
  s.Add("flow.margin_px", &flow_margin_px, "flow only over the candidates' columns plus this margin, px (0 = the whole window)", AtLeast(0));
  s.Add("flow.per_frame", &flow_per_frame, "per-frame Farneback medians in frames.csv even where nothing else uses them (slower)");
  s.Add("flow.full_frame", &flow_full_frame, "compute flow on the whole frame instead of the window (slow; a baseline)");
  s.Add("flow.from_track", &flow_from_track, "a stem's V_X from its tracked centroid's slope, not per-frame Farneback medians");
  s.Add("flow.min_px", &min_flow_px, "least usable flow, px per frame", GreaterThan(0.0));
  s.Add("lidar.min_range_m", &lidar_min_range_m, "nearer LIDAR returns are leaves and are dropped", AtLeast(0.0));
  s.Add("lidar.min_lateral_m", &lidar_min_lateral_m, "camera-side row band, nearest lateral distance", AtLeast(0.0));
  s.Add("lidar.max_lateral_m", &lidar_max_lateral_m, "camera-side row band, farthest lateral distance", GreaterThan(0.0));
  s.AddOrdered("lidar.min_lateral_m", &lidar_min_lateral_m, "lidar.max_lateral_m", &lidar_max_lateral_m, true);
  s.Add("lidar.half_length_m", &lidar_half_length_m, "row points used, ahead and behind the robot", GreaterThan(0.0));
  s.Add("lidar.min_points", &lidar_min_points, "fewest row points for a line fit", AtLeast(2));
  s.Add("lidar.huber_m", &lidar_huber_m, "Huber scale of the weighted robust line fit", GreaterThan(0.0));
  s.Add("lidar.surface_fraction", &lidar_surface_fraction, "the row line lies this fraction of the stems' radius in front of their axes (pi/4: beams spread across a round stem)", InRange(0.0, 1.0));
  s.Add("sensors.encoder_max_gap_s", &encoder_max_gap_s, "a frame this far from an encoder reading has no speed", GreaterThan(0.0));
  s.Add("sensors.lidar_max_gap_s", &lidar_max_gap_s, "a frame this far from a LIDAR scan has no distance", GreaterThan(0.0));
  s.Add("max_depth_disagreement", &max_depth_disagreement, "flow and LIDAR depths must agree within this fraction", GreaterThan(0.0));
  s.Add("frame_flow_check", &frame_flow_check, "also reject single detections by their own Farneback depth (always with flow.from_track off)");
  s.Add("track.max_depth_disagreement", &track_max_depth_disagreement, "a track's depth from its motion must agree with LIDAR within this fraction", GreaterThan(0.0));
  s.Add("track.gate_px", &track_gate_px, "largest jump from a track's predicted position", GreaterThan(0.0));
  s.Add("track.max_missed", &track_max_missed, "frames a track may go unseen", AtLeast(0));
  s.Add("track.merge_m", &track_merge_m, "tracks this close along the row, never seen in the same frame, are one stem (0 = off)", AtLeast(0.0));
  s.Add("track.min_spacing_m", &min_spacing_m, "of two stems closer than this along the row, the one seen in fewer frames is dropped (0 = off)", AtLeast(0.0));
  s.Add("track.distinct_spacing_m", &distinct_spacing_m, "two stems nearer than track.min_spacing_m but this far apart, each centred on its own LIDAR returns, are both kept (0 = off)", AtLeast(0.0));
  s.Add("track.distinct_lidar_offset", &distinct_lidar_offset, "centring offset (track.max_lidar_offset's measure) at most this counts as centred for track.distinct_spacing_m", AtLeast(0.0));
  s.Add("track.distinct_min_frame_ratio", &distinct_min_frame_ratio, "track.distinct_spacing_m keeps both stems only when the one seen in fewer frames has at least this fraction of the other's frames", InRange(0.0, 1.0));
  s.Add("track.max_width_change", &track_max_width_change, "a detection whose width differs from a track's median by more than this fraction is not that track's (0 = off)", AtLeast(0.0));
  s.Add("track.max_lidar_gap_m", &track_max_lidar_gap_m, "a track farther than this (median over its frames) from the LIDAR's row returns is not a stem (0 = off)", AtLeast(0.0));
  s.Add("track.max_lean", &track_max_lean, "a track whose median lean in the image (du/dv) is larger is a leaf, not a stem (0 = off)", AtLeast(0.0));
  s.Add("track.max_lidar_offset", &track_max_lidar_offset, "a track whose own LIDAR returns (within its half width) are centred further off it than this fraction of its half width (median over its frames) is not a stem (0 = off)", AtLeast(0.0));
  s.Add("lidar.stem_depth", &lidar_stem_depth, "a stem's LIDAR width at its own depth (the row line's plus its returns' offset from it), not the row line's");
  s.Add("lidar.extent_abreast_m", &lidar_extent_abreast_m, "debug.tracks: a stem's LIDAR extent is read in the scans that see it within this of abreast, along the row (0 = off)", AtLeast(0.0));
  s.Add("lidar.extent_gap_m", &lidar_extent_gap_m, "returns of one stem in a scan lie closer than this along the row (a missing beam allowed)", GreaterThan(0.0));
  s.Add("lidar.band_m", &lidar_band_m, "row returns for the support check lie within this of the fitted row line", GreaterThan(0.0));
  s.Add("lidar.camera_above_m", &camera_above_lidar_m, "the camera's height above the LIDAR's scan plane", AtLeast(0.0));
  s.Add("lidar.camera_ahead_m", &camera_ahead_of_lidar_m, "the camera's offset ahead of the LIDAR along the row");
  s.Add("track.lidar_gap_lean", &lidar_gap_lean, "carry a track's position down to the LIDAR's height along its lean in the image");
  s.Add("position.from_flow", &position_from_flow, "correct the encoder's travel by the tracked stems' motion for positions along the row");
  s.Add("track.min_frames", &min_track_frames, "frames a track needs to count as a stem", AtLeast(1));
  s.Add("track.trim_fraction", &trim_fraction, "fraction trimmed from each end for a stem's robust mean", InRange(0.0, 0.45));
  s.Add("track.width_smooth_fraction", &width_smooth_fraction,
        "a stem's widths from this fraction of its frames whose line widths agree best (0: all frames)", InRange(0.0, 1.0));
  s.Add("debug.tracks", &debug_tracks, "also write debug_tracks.csv (each track's fate) and debug_stems.csv (stem of each track group)");
  s.Add("debug.components", &debug_components, "also write debug_components.csv (per frame, each component of the mask and the filter that dropped it)");
  s.Add("histogram_bin_mm", &histogram_bin_mm, "bin width of the per-plot histogram", GreaterThan(0.0));
}

namespace stemwidth {

std::vector<std::vector<double>> ReadNumericCsv(const fs::path& file, const std::vector<std::string>& columns) {
  std::ifstream in(file);
  if (!in) throw InputError(file, "cannot open the file");
  std::string line;
  std::string expected;
  for (const auto& c : columns) expected += (expected.empty() ? "" : ",") + c;
  if (!std::getline(in, line)) throw InputError(file, "empty file; expected the header '" + expected + "'");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  if (line != expected) throw InputError(file, "line 1: expected the header '" + expected + "', found '" + line + "'");
  std::vector<std::vector<double>> rows;
  size_t number = 1;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    std::vector<double> row;
    std::stringstream fields(line);
    std::string field;
    while (std::getline(fields, field, ',')) {
      char* end = nullptr;
      const double v = std::strtod(field.c_str(), &end);
      if (field.empty() || end == nullptr || *end != '\0' || !std::isfinite(v))
        throw InputError(file, "line " + std::to_string(number) + ": '" + field + "' is not a finite number");
      row.push_back(v);
    }
    if (row.size() != columns.size())
      throw InputError(file, "line " + std::to_string(number) + ": expected " + std::to_string(columns.size()) +
                                 " fields, found " + std::to_string(row.size()));
    if (!rows.empty() && row[0] < rows.back()[0])
      throw InputError(file, "line " + std::to_string(number) + ": time " + std::to_string(row[0]) +
                                 " s goes back from " + std::to_string(rows.back()[0]) + " s");
    rows.push_back(std::move(row));
  }
  return rows;
}

std::optional<double> EncoderSpeed::At(double t, double max_gap) const {
  if (t_.empty()) return std::nullopt;
  const auto it = std::lower_bound(t_.begin(), t_.end(), t);
  const size_t i = static_cast<size_t>(it - t_.begin());
  if (i < t_.size() && t_[i] == t) return v_[i];
  if (i == 0 || i == t_.size()) {
    // Outside the readings: only the nearest one, within the gap.
    const size_t j = i == 0 ? 0 : t_.size() - 1;
    if (std::abs(t_[j] - t) > max_gap) return std::nullopt;
    return v_[j];
  }
  if (t - t_[i - 1] > max_gap && t_[i] - t > max_gap) return std::nullopt;
  const double w = (t - t_[i - 1]) / (t_[i] - t_[i - 1]);
  return v_[i - 1] * (1 - w) + v_[i] * w;
}

EncoderSpeed::EncoderSpeed(const fs::path& file) {
  for (const auto& row : ReadNumericCsv(file, {"t_s", "speed_mps"})) {
    if (!t_.empty() && row[0] == t_.back()) throw InputError(file, "two readings at t = " + std::to_string(row[0]) + " s");
    t_.push_back(row[0]);
    v_.push_back(row[1]);
  }
  if (t_.empty()) throw InputError(file, "no encoder readings (only a header)");
}

namespace {

// The row line lateral = a + b x fitted to one scan (IRLS with Huber weights); false when too few
// row points. xs, ys: the camera-side band's points.
bool FitRowLine(const std::vector<double>& angle, const std::vector<double>& range, const StemWidthOptions& o,
                std::vector<double>& xs, std::vector<double>& ys, double* a_out, double* b_out) {
  for (size_t i = 0; i < angle.size(); ++i) {
    const double r = range[i];
    if (!(r > 0) || r < o.lidar_min_range_m) continue;
    const double x = r * std::cos(angle[i]), lateral = -r * std::sin(angle[i]);  // camera on the right
    if (lateral < o.lidar_min_lateral_m || lateral > o.lidar_max_lateral_m || std::abs(x) > o.lidar_half_length_m) continue;
    xs.push_back(x);
    ys.push_back(lateral);
  }
  if (static_cast<int>(xs.size()) < o.lidar_min_points) return false;
  // Weighted robust regression lateral = a + b x (IRLS with Huber weights), started from the median:
  // the row's stems and leaves scatter about the line, with a long tail of stray returns.
  double a = Median(ys), b = 0;
  for (int iteration = 0; iteration < 10; ++iteration) {
    double sw = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
    for (size_t i = 0; i < xs.size(); ++i) {
      const double r = std::abs(ys[i] - a - b * xs[i]);
      const double w = r <= o.lidar_huber_m ? 1.0 : o.lidar_huber_m / r;
      sw += w;
      sx += w * xs[i];
      sy += w * ys[i];
      sxx += w * xs[i] * xs[i];
      sxy += w * xs[i] * ys[i];
    }
    const double det = sw * sxx - sx * sx;
    if (std::abs(det) < 1e-12) break;
    b = (sw * sxy - sx * sy) / det;
    a = (sy - b * sx) / sw;
  }
  *a_out = a;
  *b_out = b;
  return true;
}

}  // namespace

std::optional<double> FitRowDistance(const std::vector<double>& angle, const std::vector<double>& range,
                                     const StemWidthOptions& o, int* used) {
  std::vector<double> xs, ys;
  double a = 0, b = 0;
  const bool fitted = FitRowLine(angle, range, o, xs, ys, &a, &b);
  if (used) *used = static_cast<int>(xs.size());
  if (!fitted) return std::nullopt;
  return a / std::sqrt(1 + b * b);
}

namespace {

// The returns within lidar.band_m of the line: x sorted, and (dy) their lateral offsets from it.
std::vector<double> BandOf(const std::vector<double>& xs, const std::vector<double>& ys, double a, double b,
                           const StemWidthOptions& o, std::vector<double>* dy) {
  std::vector<std::pair<double, double>> band;
  for (size_t i = 0; i < xs.size(); ++i) {
    const double r = ys[i] - a - b * xs[i];
    if (std::abs(r) < o.lidar_band_m) band.push_back({xs[i], r});
  }
  std::sort(band.begin(), band.end());
  std::vector<double> x;
  if (dy) dy->clear();
  for (const auto& [bx, r] : band) {
    x.push_back(bx);
    if (dy) dy->push_back(r);
  }
  return x;
}

}  // namespace

std::vector<double> RowBandX(const std::vector<double>& angle, const std::vector<double>& range,
                             const StemWidthOptions& o, std::vector<double>* dy) {
  std::vector<double> xs, ys;
  double a = 0, b = 0;
  if (!FitRowLine(angle, range, o, xs, ys, &a, &b)) return {};
  return BandOf(xs, ys, a, b, o, dy);
}

namespace {

// The index of the value of `sorted_x` nearest to x (a tie goes to the larger); size() when empty.
size_t NearestIndex(const std::vector<double>& sorted_x, double x) {
  const auto it = std::lower_bound(sorted_x.begin(), sorted_x.end(), x);
  size_t i = static_cast<size_t>(it - sorted_x.begin());
  if (it != sorted_x.begin() && (it == sorted_x.end() || x - *(it - 1) < *it - x)) --i;
  return i;
}

}  // namespace

double NearestGap(const std::vector<double>& sorted_x, double x) {
  const size_t i = NearestIndex(sorted_x, x);
  return i == sorted_x.size() ? std::numeric_limits<double>::infinity() : std::abs(sorted_x[i] - x);
}

namespace {

// Where along the row the LIDAR's plane crosses the stem of frame f, the stem put at `depth`:
// its place at that depth (x_m moves by ray x the change of depth), then down the stem by dz_px
// rows, where its image column moves by lean dz_px, i.e. back along the row by that many pixels
// at its depth (x = (cx - u) D / f).
double CarriedDown(const LidarSupportFrame& f, double lean, double fx, double depth) {
  return f.x_m + f.ray * (depth - f.depth_m) - lean * f.dz_px * depth / fx;
}

}  // namespace

double TrackLidarGap(const std::vector<LidarSupportFrame>& frames, double lean, double fx) {
  std::vector<double> gaps;
  for (const LidarSupportFrame& f : frames) {
    if (f.band_x == nullptr) continue;
    gaps.push_back(NearestGap(*f.band_x, CarriedDown(f, lean, fx, f.depth_m)));
  }
  if (gaps.empty()) return std::numeric_limits<double>::infinity();
  return Median(std::move(gaps));
}

namespace {

// One pass of TrackLidarCentre with the stem at depth_m + dy (its position and carry-down too).
LidarCentre CentreAtDepth(const std::vector<LidarSupportFrame>& frames, double lean, double fx, double surface_fraction,
                          double dy) {
  std::vector<double> offsets, dys;
  for (const LidarSupportFrame& f : frames) {
    if (f.band_x == nullptr || !(f.half_m > 0)) continue;
    const double depth = f.depth_m + dy;
    const double axis = CarriedDown(f, lean, fx, depth);
    const double x = axis - surface_fraction * f.half_m * axis / std::hypot(axis, f.lateral_m + dy + f.half_m);
    const auto lo = std::lower_bound(f.band_x->begin(), f.band_x->end(), x - f.half_m);
    const auto hi = std::upper_bound(lo, f.band_x->end(), x + f.half_m);
    if (lo == hi) {
      offsets.push_back(std::numeric_limits<double>::infinity());
      continue;
    }
    double sx = 0, sdy = 0;
    for (auto it = lo; it != hi; ++it) {
      sx += *it;
      if (f.band_dy) sdy += (*f.band_dy)[static_cast<size_t>(it - f.band_x->begin())];
    }
    const double count = static_cast<double>(hi - lo);
    offsets.push_back(std::abs(sx / count - x) / f.half_m);
    if (f.band_dy) dys.push_back(sdy / count);
  }
  LidarCentre c;
  if (!offsets.empty()) c.offset = Median(std::move(offsets));
  if (!dys.empty()) c.dy_m = Median(std::move(dys));
  return c;
}

}  // namespace

double RunExtent(const std::vector<double>& sorted_x, double x, double search_m, double max_gap_m) {
  const size_t i = NearestIndex(sorted_x, x);
  if (i == sorted_x.size() || std::abs(sorted_x[i] - x) > search_m) return std::nan("");
  size_t lo = i, hi = i;
  while (lo > 0 && sorted_x[lo] - sorted_x[lo - 1] <= max_gap_m) --lo;
  while (hi + 1 < sorted_x.size() && sorted_x[hi + 1] - sorted_x[hi] <= max_gap_m) ++hi;
  const double n = static_cast<double>(hi - lo + 1);
  if (n < 3) return std::nan("");
  return (sorted_x[hi] - sorted_x[lo]) * n / (n - 1);
}

std::vector<size_t> KeepSpacedStems(const std::vector<SpacedStem>& stems, double min_spacing, double distinct_spacing,
                                    double distinct_offset, double distinct_min_frame_ratio) {
  const auto centred = [&](const SpacedStem& s) { return distinct_spacing > 0 && s.lidar_offset <= distinct_offset; };
  // Comparable frame counts: a 2-3 frame piece beside an 16-18 frame stem, centred on its own
  // returns as often as not (round 6, fresh P605), is not a second stem.
  const auto comparable = [&](const SpacedStem& a, const SpacedStem& b) {
    return std::min(a.frames, b.frames) >= distinct_min_frame_ratio * std::max(a.frames, b.frames);
  };
  std::vector<size_t> order(stems.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return stems[a].frames > stems[b].frames; });
  std::vector<size_t> kept;
  for (const size_t i : order) {
    bool near = false;
    for (const size_t k : kept) {
      const double dx = std::abs(stems[k].x_m - stems[i].x_m);
      const bool distinct =
          centred(stems[i]) && centred(stems[k]) && dx >= distinct_spacing && comparable(stems[i], stems[k]);
      if (dx < min_spacing && !distinct) {
        near = true;
        break;
      }
    }
    if (!near) kept.push_back(i);
  }
  return kept;
}

LidarCentre TrackLidarCentre(const std::vector<LidarSupportFrame>& frames, double lean, double fx,
                             double surface_fraction) {
  // At the row line's depth first; then again at the stem's own depth, which moves where the
  // camera puts it along the row by ray x dy (a stem 1 cm behind the line, 12 cm ahead of the
  // camera's axis: 4 mm, a thin stem's half width).
  const LidarCentre row = CentreAtDepth(frames, lean, fx, surface_fraction, 0);
  if (!std::isfinite(row.dy_m)) return row;
  const LidarCentre own = CentreAtDepth(frames, lean, fx, surface_fraction, row.dy_m);
  return std::isfinite(own.dy_m) ? own : row;
}

LidarDistances::LidarDistances(const fs::path& file, const StemWidthOptions& o) {
  const auto rows = ReadNumericCsv(file, {"t_s", "angle_rad", "range_m"});
  if (rows.empty()) throw InputError(file, "no LIDAR returns (only a header)");
  size_t i = 0;
  while (i < rows.size()) {
    size_t j = i;
    std::vector<double> angle, range;
    while (j < rows.size() && rows[j][0] == rows[i][0]) {
      angle.push_back(rows[j][1]);
      range.push_back(rows[j][2]);
      ++j;
    }
    t_.push_back(rows[i][0]);
    std::vector<double> xs, ys;
    double a = 0, b = 0;
    const bool fitted = FitRowLine(angle, range, o, xs, ys, &a, &b);
    lateral_.push_back(fitted ? a / std::sqrt(1 + b * b) : std::nan(""));
    // Kept only where the support check reads them (a scan's band is ~100 positions).
    std::vector<double> dy;
    band_x_.push_back(fitted && o.UsesLidarBand() ? BandOf(xs, ys, a, b, o, &dy) : std::vector<double>{});
    band_dy_.push_back(std::move(dy));
    if (!fitted) ++empty_scans_;
    i = j;
  }
  if (empty_scans_ == static_cast<int>(t_.size()))
    throw InputError(file, "no LIDAR scan has the " + std::to_string(o.lidar_min_points) +
                               " row points a line fit needs (every scan empty or filtered out; check lidar.* options)");
}

std::optional<double> LidarDistances::LateralAt(double t, double max_gap) const {
  const auto i = ScanAt(t, max_gap);
  if (!i) return std::nullopt;
  return lateral_[*i];
}

std::optional<size_t> LidarDistances::ScanAt(double t, double max_gap) const {
  const auto it = std::lower_bound(t_.begin(), t_.end(), t);
  size_t best = t_.size();
  double gap = 1e300;
  for (const size_t k : {static_cast<size_t>(it - t_.begin()), static_cast<size_t>(it - t_.begin()) - 1}) {
    if (k >= t_.size() || std::isnan(lateral_[k])) continue;
    if (std::abs(t_[k] - t) < gap) {
      gap = std::abs(t_[k] - t);
      best = k;
    }
  }
  if (best == t_.size() || gap > max_gap) return std::nullopt;
  return best;
}

// ---- foreground ----

namespace {

// A detection's pixel width from its lines: their mean (the paper's mean(W_P)), or with
// lines_median their median (the two middle ones averaged), NaN lines skipped. Why the median:
// a leaf crossing a stem diagonally leaves its pieces with slanted ends, and a line through
// such an end reads a fraction of the stem (15 px on a 47 px stem); the mean took it in.
double LineWidth(const std::vector<double>& wp, bool median) {
  std::vector<double> v;
  for (const double w : wp)
    if (!std::isnan(w)) v.push_back(w);
  if (v.empty()) return std::nan("");
  if (!median) return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  std::sort(v.begin(), v.end());
  const size_t h = v.size() / 2;
  return v.size() % 2 ? v[h] : 0.5 * (v[h - 1] + v[h]);
}

// Stem candidates among the components of one band of the inverted edge mask (rows y0.. of a
// window `rows` tall); boxes in window coordinates.
void DetectInBand(const cv::Mat& band_mask, int y0, int rows, const StemWidthOptions& o, std::vector<Detection>* out,
                  std::vector<ComponentRecord>* records) {
  const double max_tilt = o.max_tilt_deg * M_PI / 180;
  const int correction = o.correct_morphology ? o.dilate_width - o.erode_size : 0;
  cv::Mat labels;
  // Labels only, then area and box in one pass of our own: OpenCV 4.6's
  // connectedComponentsWithStats took 0.7 ms on a 192x480 window against 0.16 ms for the
  // labels alone (the cluttered background leaves ~80 specks per window).
  const int n = cv::connectedComponents(band_mask, labels, 8, CV_32S);
  struct Box { int area = 0, x0 = INT_MAX, y0 = INT_MAX, x1 = -1, y1 = -1; };
  std::vector<Box> boxes(static_cast<size_t>(n));
  for (int r = 0; r < labels.rows; ++r) {
    const int* row = labels.ptr<int>(r);
    for (int c = 0; c < labels.cols; ++c) {
      if (row[c] == 0) continue;
      Box& b = boxes[static_cast<size_t>(row[c])];
      ++b.area;
      b.x0 = std::min(b.x0, c);
      b.x1 = std::max(b.x1, c);
      b.y0 = std::min(b.y0, r);
      b.y1 = std::max(b.y1, r);
    }
  }
  for (int k = 1; k < n; ++k) {
    const Box& b = boxes[static_cast<size_t>(k)];
    const int area = b.area;
    const int left = b.x0, width = b.x1 - b.x0 + 1;
    const int top = b.y0, height = b.y1 - b.y0 + 1;
    ComponentRecord record;
    const bool logged = records != nullptr && area * o.bands * 10 >= o.min_area_px;
    if (logged) {
      record.box = cv::Rect(left, top + y0, width, height);
      record.area = area;
    }
    auto drop = [&](const char* why) {
      if (!logged) return;
      record.fate = why;
      records->push_back(record);
    };
    if (area * o.bands < o.min_area_px) {
      drop("area");
      continue;
    }
    // A component cut by the window's side is a stem partly outside it: its width would be short.
    // (The paper's single window does not need this; tracking measures the stem in other frames.)
    if (left == 0 || left + width >= band_mask.cols) {
      drop("side");
      continue;
    }
    const cv::Rect box(left, top, width, height);
    const cv::Mat component = labels(box) == k;
    const cv::Moments m = cv::moments(component, true);
    const double mu20 = m.mu20 / m.m00, mu02 = m.mu02 / m.m00, mu11 = m.mu11 / m.m00;
    const double common = std::sqrt(0.25 * (mu20 - mu02) * (mu20 - mu02) + mu11 * mu11);
    const double l1 = 0.5 * (mu20 + mu02) + common, l2 = 0.5 * (mu20 + mu02) - common;
    if (!(l1 > 0)) {  // degenerate moments: a one-pixel line
      drop("moments");
      continue;
    }
    const double eccentricity = std::sqrt(std::max(0.0, 1 - l2 / l1));
    record.eccentricity = eccentricity;
    const double major = 0.5 * std::atan2(2 * mu11, mu20 - mu02);  // from the image x axis
    const double tilt = std::abs(std::abs(major) - M_PI / 2);
    record.tilt_deg = tilt * 180 / M_PI;
    if (eccentricity < o.min_eccentricity) {
      drop("eccentricity");
      continue;
    }
    if (tilt > max_tilt) {
      drop("tilt");
      continue;
    }
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(component, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
    std::vector<cv::Point> all;
    for (const auto& c : contours) all.insert(all.end(), c.begin(), c.end());
    std::vector<cv::Point> hull;
    cv::convexHull(all, hull);
    cv::Mat hull_box = cv::Mat::zeros(box.size(), CV_8U);
    cv::fillConvexPoly(hull_box, hull, cv::Scalar(255));
    // A stem's piece is nearly convex; the gaps between background clutter (more of them once
    // the mask is cut along edges) are ragged.
    const int hull_area = cv::countNonZero(hull_box);
    record.solidity = hull_area > 0 ? static_cast<double>(area) / hull_area : 0.0;
    if (area < o.min_solidity * hull_area) {
      drop("solidity");
      continue;
    }
    Detection d;
    d.box = box;
    d.eccentricity = eccentricity;
    d.tilt_deg = tilt * 180 / M_PI;
    d.lean = mu02 > 0 ? mu11 / mu02 : 0;  // the regression of u on v over the component
    for (int i = 0; i < o.lines; ++i) {
      const int row = static_cast<int>((i + 0.5) * rows / o.lines) - y0;
      if (row < top || row >= top + height) {
        d.wp.push_back(std::nan(""));
        continue;
      }
      const int count = cv::countNonZero(hull_box.row(row - top));
      d.wp.push_back(count > 0 ? count + correction : std::nan(""));
    }
    d.wp_mean = LineWidth(d.wp, o.lines_median);
    if (std::isnan(d.wp_mean)) {
      drop("lines");
      continue;
    }
    drop("kept");
    d.u = left + m.m10 / m.m00;
    d.v = y0 + top + m.m01 / m.m00;
    d.box.y += y0;
    d.hull = hull_box;
    out->push_back(std::move(d));
  }
}

}  // namespace


std::vector<Detection> DetectStems(const cv::Mat& window_gray, const StemWidthOptions& o, cv::Mat* hull_mask,
                                   std::vector<ComponentRecord>* components, const cv::Mat& window_bgr) {
  cv::Mat edges, mask;
  cv::Canny(window_gray, edges, o.canny_low, o.canny_high);
  // Not in the paper: edges of colour too (canny.green_red). A leaf of the stem's grey but
  // greener leaves no grey edge where it crosses or touches a stem, so the stem's white region
  // runs into the leaf's and the joint component fails the filters (12 of the 25 visible stems
  // the tuning plots missed were never detected, most of them so). The colour edges only cut
  // the mask, as the raw edges do below, and are not dilated and eroded: OR'd into the edges
  // they doubled the stems' boundaries where both lie a pixel apart, and the morphology
  // correction then read every stem ~1 % narrow. Found at half resolution: MJPG stores colour
  // at half resolution anyway, and it costs a quarter.
  cv::Mat chroma_edges;
  if (o.canny_green_red > 0 && window_bgr.channels() == 3) {
    cv::Mat half, g, r, chroma;
    cv::resize(window_bgr, half, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
    cv::extractChannel(half, g, 1);
    cv::extractChannel(half, r, 2);
    cv::addWeighted(g, o.canny_green_red, r, -o.canny_green_red, 128, chroma);
    cv::Canny(chroma, chroma_edges, o.canny_low, o.canny_high);
    cv::resize(chroma_edges, chroma_edges, window_bgr.size(), 0, 0, cv::INTER_NEAREST);
  }
  cv::dilate(edges, mask, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(o.dilate_width, o.dilate_height)));
  cv::erode(mask, mask, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(o.erode_size, o.erode_size)));
  cv::bitwise_not(mask, mask);
  if (o.cut_edges_px > 0) {
    // Not in the paper: the erosion has erased the edges of leaves crossing a stem, and their
    // smooth blades would join the stem's region; the raw edges cut them apart again. Inside a
    // stem's white region there are no edges (else it would not be white), so widths keep.
    cv::Mat cut;
    cv::dilate(edges, cut, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(o.cut_edges_px, o.cut_edges_px)));
    mask.setTo(0, cut);
  }
  if (!chroma_edges.empty()) {
    cv::Mat cut;
    const int px = std::max(1, o.cut_edges_px);
    cv::dilate(chroma_edges, cut, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(px, px)));
    mask.setTo(0, cut);
  }
  std::vector<Detection> out;
  *hull_mask = cv::Mat::zeros(window_gray.size(), CV_8U);
  // Labelled per horizontal band: a leaf whose near-horizontal edge the 25x3 / 15x15 pair erases
  // joins the stem's white region to its own, and the joint component fails every filter. Cut
  // into bands, the stem's other pieces still pass; pieces of one stem are merged below.
  // (The paper labels the whole window: components.bands = 1.)
  const int band_height = (window_gray.rows + o.bands - 1) / o.bands;
  for (int band = 0; band < o.bands; ++band) {
    const int y0 = band * band_height, y1 = std::min(window_gray.rows, y0 + band_height);
    if (y1 <= y0) break;
    const cv::Mat band_mask = mask.rowRange(y0, y1).clone();
    DetectInBand(band_mask, y0, window_gray.rows, o, &out, components);
  }
  std::sort(out.begin(), out.end(), [](const Detection& a, const Detection& b) { return a.u < b.u; });
  // A leaf crossing a stem cuts it into pieces above and below: pieces that overlap in x are one
  // stem (else tracking would count it twice). Their lines do not overlap; where they do, average.
  std::vector<Detection> merged;
  for (auto& d : out) {
    if (!merged.empty()) {
      Detection& m = merged.back();
      const int lo = std::max(m.box.x, d.box.x), hi = std::min(m.box.x + m.box.width, d.box.x + d.box.width);
      if (hi - lo > 0.5 * std::min(m.box.width, d.box.width)) {
        const double am = cv::countNonZero(m.hull), ad = cv::countNonZero(d.hull);
        for (size_t i = 0; i < m.wp.size(); ++i)
          m.wp[i] = std::isnan(m.wp[i]) ? d.wp[i] : std::isnan(d.wp[i]) ? m.wp[i] : 0.5 * (m.wp[i] + d.wp[i]);
        // Two pieces of one stem: the line through their centres is its lean over a longer reach.
        if (std::abs(d.v - m.v) > 40) m.lean = (d.u - m.u) / (d.v - m.v);
        else m.lean = (m.lean * am + d.lean * ad) / (am + ad);
        m.u = (m.u * am + d.u * ad) / (am + ad);
        m.v = (m.v * am + d.v * ad) / (am + ad);
        const cv::Rect box = m.box | d.box;
        cv::Mat hull = cv::Mat::zeros(box.size(), CV_8U);
        m.hull.copyTo(hull(m.box - box.tl()));
        cv::Mat part = hull(d.box - box.tl());
        cv::bitwise_or(part, d.hull, part);
        m.hull = hull;
        m.box = box;
        m.wp_mean = LineWidth(m.wp, o.lines_median);
        continue;
      }
    }
    merged.push_back(std::move(d));
  }
  std::vector<Detection> kept;
  for (auto& d : merged) {
    int valid = 0;
    for (const double w : d.wp) valid += !std::isnan(w);
    if (valid < o.min_lines) {
      if (components) {
        // Its pieces were logged "kept" one by one; the merged whole fails here.
        ComponentRecord r;
        r.box = d.box;
        r.area = cv::countNonZero(d.hull);
        r.fate = "merged_lines";
        components->push_back(r);
      }
      continue;
    }
    cv::Mat target = (*hull_mask)(d.box);
    cv::bitwise_or(target, d.hull, target);
    kept.push_back(std::move(d));
  }
  return kept;
}

double MedianFlowX(const cv::Mat& flow, const Detection& d, double scale) {
  std::vector<float> values;
  for (int r = 0; r < d.hull.rows; r += 2)
    for (int c = 0; c < d.hull.cols; c += 2) {
      if (!d.hull.at<uchar>(r, c)) continue;
      const int fr = std::min(flow.rows - 1, static_cast<int>((d.box.y + r) * scale));
      const int fc = std::min(flow.cols - 1, static_cast<int>((d.box.x + c) * scale));
      values.push_back(flow.at<cv::Vec2f>(fr, fc)[0]);
    }
  if (values.empty()) return std::nan("");
  std::nth_element(values.begin(), values.begin() + static_cast<long>(values.size() / 2), values.end());
  return values[values.size() / 2] / scale;
}

double TrimmedMean(std::vector<double> v, double trim) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return std::isnan(x); }), v.end());
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const size_t cut = static_cast<size_t>(std::floor(trim * static_cast<double>(v.size())));
  double sum = 0;
  size_t n = 0;
  for (size_t i = cut; i + cut < v.size(); ++i, ++n) sum += v[i];
  return n ? sum / static_cast<double>(n) : std::nan("");
}

double LineSpread(const std::vector<double>& wp) {
  std::vector<double> v;
  for (const double w : wp)
    if (!std::isnan(w)) v.push_back(w);
  if (v.size() < 2) return std::nan("");
  const auto [lo, hi] = std::minmax_element(v.begin(), v.end());
  return (*hi - *lo) / Median(v);
}

std::vector<size_t> LeastRagged(const std::vector<double>& spread, double fraction) {
  std::vector<size_t> order(spread.size());
  std::iota(order.begin(), order.end(), size_t{0});
  auto key = [&](size_t i) { return std::isnan(spread[i]) ? std::numeric_limits<double>::infinity() : spread[i]; };
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return key(a) < key(b); });
  if (fraction <= 0 || order.empty()) return order;
  const size_t n = std::clamp<size_t>(static_cast<size_t>(std::ceil(fraction * static_cast<double>(order.size()))), 1, order.size());
  order.resize(n);
  return order;
}

double Median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

}  // namespace stemwidth

namespace {

using namespace stemwidth;

std::string Num(double v, int digits) {
  if (std::isnan(v)) return "";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

// CPU time of this thread: per-frame cost that a loaded machine does not inflate.
double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

struct Track {
  int id = 0;
  double u = 0;           // last centre, full-frame px
  double velocity = 0;    // px per frame
  int last_frame = 0;
  std::vector<double> flow_mm, lidar_mm, x_m;
  std::vector<double> frames, us, metres_per_frame, k;  // for the track-slope V_X
  std::vector<double> wp;                                // pixel widths, for the width gate
  std::vector<double> distance;                          // depth of the stem's axis per frame (LIDAR)
  std::vector<int> members;                              // ids of the tracks merged into this one
  std::vector<LidarSupportFrame> support;                // per frame, with track.max_lidar_gap_m
  std::vector<double> leans;                             // per frame, du/dv in the image
  std::vector<double> ragged;                            // per frame, spread of the line widths / median
};

// Where a track's stem should be in frame n: the line through its last few centres (a single
// frame's flow median or a centroid shifted by a crossing leaf would throw a one-step
// prediction off), or the last centre plus the last flow while it is young.
double PredictU(const Track& t, int n) {
  constexpr size_t kRecent = 8;
  const size_t m = t.us.size();
  if (m < 3) return t.u + t.velocity * (n - t.last_frame);
  double sn = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (size_t i = m > kRecent ? m - kRecent : 0; i < m; ++i) {
    sn += 1; sx += t.frames[i]; sy += t.us[i]; sxx += t.frames[i] * t.frames[i]; sxy += t.frames[i] * t.us[i];
  }
  const double det = sn * sxx - sx * sx;
  if (det <= 0) return t.u + t.velocity * (n - t.last_frame);
  const double b = (sn * sxy - sx * sy) / det;
  return (sy - b * sx) / sn + b * n;
}

// Pixel velocity of a track: the Theil-Sen slope of u over frames (the median of the pairwise
// slopes), which a wrongly associated detection or a centroid shifted by a crossing leaf does
// not move; a least-squares slope did (one bad frame made a stem's flow width 3.7x its LIDAR one).
double TrackSlope(const Track& t) {
  std::vector<double> slopes;
  for (size_t i = 0; i < t.us.size(); ++i)
    for (size_t j = i + 1; j < t.us.size(); ++j)
      if (t.frames[j] != t.frames[i]) slopes.push_back((t.us[j] - t.us[i]) / (t.frames[j] - t.frames[i]));
  if (slopes.size() < 3) return std::nan("");
  return Median(std::move(slopes));
}

// Tracks of one stem broken by an occlusion longer than track.max_missed: the stem's position
// along the row is the same in both, and they never hold a detection in the same frame (two
// stems of a row are at least a few centimetres apart). Merges such pairs, nearest first;
// returns how many merges were made.
int MergeTracks(std::vector<Track>* tracks, double merge_m) {
  if (merge_m <= 0) return 0;
  int merges = 0;
  for (;;) {
    double best = merge_m;
    size_t bi = 0, bj = 0;
    std::vector<double> x(tracks->size());
    for (size_t i = 0; i < tracks->size(); ++i) x[i] = TrimmedMean((*tracks)[i].x_m, 0.2);
    for (size_t i = 0; i < tracks->size(); ++i)
      for (size_t j = i + 1; j < tracks->size(); ++j) {
        const double d = std::abs(x[i] - x[j]);
        if (!(d < best)) continue;
        const auto& fi = (*tracks)[i].frames;
        const auto& fj = (*tracks)[j].frames;
        bool shared = false;
        for (const double f : fi) shared = shared || std::find(fj.begin(), fj.end(), f) != fj.end();
        if (shared) continue;
        best = d;
        bi = i;
        bj = j;
      }
    if (!(best < merge_m)) return merges;
    Track& a = (*tracks)[bi];
    const Track& b = (*tracks)[bj];
    for (auto [dst, src] : {std::pair{&a.flow_mm, &b.flow_mm}, {&a.lidar_mm, &b.lidar_mm}, {&a.x_m, &b.x_m},
                            {&a.frames, &b.frames}, {&a.us, &b.us}, {&a.metres_per_frame, &b.metres_per_frame},
                            {&a.k, &b.k}, {&a.wp, &b.wp}, {&a.distance, &b.distance}, {&a.leans, &b.leans},
                            {&a.ragged, &b.ragged}})
      dst->insert(dst->end(), src->begin(), src->end());
    a.support.insert(a.support.end(), b.support.begin(), b.support.end());
    a.members.insert(a.members.end(), b.members.begin(), b.members.end());
    tracks->erase(tracks->begin() + static_cast<long>(bj));
    ++merges;
  }
}

// The camera's travel along the row per frame: the encoder's, scaled by the stems' own motion.
// A tracked stem moving at `slope` px per frame at depth D says the camera moved slope D / f per
// frame; each track gives the encoder's scale over its frames. Wheel slip biases the encoder
// (here +1 %: 3 cm over a 3 m plot, half a stem spacing), and a stem's depth is the LIDAR row
// line's, which is off by the stem's own offset from the line (8 mm, ~3 %): so one scale, the
// median over all tracks. (Each frame taking the median of the tracks spanning it, the first
// version, put those 3 % per-track errors into the positions as a +-1.5 cm wander; measured
// against the true camera path after an affine fit, rms 0.8-1.05 cm against the encoder's
// 0.3-0.4 cm on the tuning plots.)
std::vector<double> VisualTravel(const std::vector<Track>& tracks, const std::vector<double>& travel, double fx,
                                 const StemWidthOptions& o) {
  const size_t n = travel.size();
  std::vector<double> scales;
  for (const Track& t : tracks) {
    if (static_cast<int>(t.frames.size()) < o.min_track_frames) continue;
    const double slope = TrackSlope(t);
    if (!(slope > o.min_flow_px)) continue;
    const double first = *std::min_element(t.frames.begin(), t.frames.end());
    const double last = *std::max_element(t.frames.begin(), t.frames.end());
    double visual = 0, encoder = 0;
    const double depth = Median(t.distance);
    for (size_t f = static_cast<size_t>(first) + 1; f <= static_cast<size_t>(last) && f < n; ++f) {
      visual += slope * depth / fx;
      encoder += travel[f];
    }
    if (!(encoder > 0)) continue;
    const double scale = visual / encoder;
    if (std::abs(scale - 1) > o.track_max_depth_disagreement) continue;  // not a stem of this row
    scales.push_back(scale);
  }
  const double scale = scales.empty() ? 1.0 : Median(scales);
  std::vector<double> x(n, 0.0);
  for (size_t f = 0; f < n; ++f) x[f] = (f ? x[f - 1] : 0.0) + travel[f] * scale;
  return x;
}

struct Stem {
  int id = 0;
  int track = 0;  // the (merged) track it came from
  double x_m = 0;
  int frames = 0;
  double flow_mm = 0, lidar_mm = 0;
  double lidar_offset = std::numeric_limits<double>::infinity();  // centring offset, for track.min_spacing_m
  double lidar_extent_mm = std::nan("");  // the LIDAR's own width (RunExtent over the scans abreast)
};

void DrawHistogram(const fs::path& file, const std::vector<Stem>& stems, double bin_mm, const std::string& title) {
  double hi = 10;
  for (const auto& s : stems) hi = std::max({hi, s.flow_mm, s.lidar_mm});
  const int bins = std::max(1, static_cast<int>(std::ceil(hi / bin_mm)));
  std::vector<int> flow(static_cast<size_t>(bins), 0), lidar(static_cast<size_t>(bins), 0);
  for (const auto& s : stems) {
    if (!std::isnan(s.flow_mm)) ++flow[static_cast<size_t>(std::clamp(static_cast<int>(s.flow_mm / bin_mm), 0, bins - 1))];
    if (!std::isnan(s.lidar_mm)) ++lidar[static_cast<size_t>(std::clamp(static_cast<int>(s.lidar_mm / bin_mm), 0, bins - 1))];
  }
  const int peak = std::max(1, std::max(*std::max_element(flow.begin(), flow.end()), *std::max_element(lidar.begin(), lidar.end())));
  const int w = 640, h = 360, left = 40, bottom = 320, top = 40;
  cv::Mat3b img(h, w, cv::Vec3b(255, 255, 255));
  const double bw = static_cast<double>(w - left - 20) / bins;
  for (int b = 0; b < bins; ++b) {
    const int x0 = left + static_cast<int>(b * bw);
    const int hf = (bottom - top) * flow[static_cast<size_t>(b)] / peak, hl = (bottom - top) * lidar[static_cast<size_t>(b)] / peak;
    cv::rectangle(img, cv::Point(x0, bottom - hf), cv::Point(x0 + static_cast<int>(bw / 2), bottom), cv::Scalar(40, 40, 220), -1);
    cv::rectangle(img, cv::Point(x0 + static_cast<int>(bw / 2), bottom - hl), cv::Point(x0 + static_cast<int>(bw), bottom), cv::Scalar(0, 200, 230), -1);
    if (b % 5 == 0) cv::putText(img, Num(b * bin_mm, 0), cv::Point(x0, bottom + 16), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0));
  }
  cv::line(img, cv::Point(left, bottom), cv::Point(w - 20, bottom), cv::Scalar(0, 0, 0));
  cv::putText(img, title + ": stem width, mm (red flow, yellow LIDAR)", cv::Point(left, 24), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0));
  std::vector<uchar> bytes;
  cv::imencode(".png", img, bytes);
  WriteFileAtomic(file, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace

void RunStemWidth(const StemWidthRequest& request) {
  const StemWidthOptions& o = request.options;
  const Scan scan = LoadScan(request.scan);
  if (scan.kind != ScanKind::kStemVideo)
    throw UsageError(scan.file.string() + ": kind \"" + ScanKindName(scan.kind) + "\"; stem-width reads stem_video scans");
  const RigCamera* camera = scan.rig->Find(o.camera);
  if (camera == nullptr) {
    std::string names;
    for (const auto& c : scan.rig->cameras) names += (names.empty() ? "" : ", ") + c.name;
    throw InputError(scan.rig->file, "no camera named \"" + o.camera + "\" (phenotype.stem_width.camera); the rig has " + names);
  }
  if (!camera->params)
    throw InputError(scan.rig->file, "camera \"" + o.camera + "\" has no intrinsics ('params'); stem width needs the focal length");
  const double fx = (*camera->params)[0];
  const bool simple = camera->model == CameraModel::kSimplePinhole || camera->model == CameraModel::kSimpleRadial;
  const double cx = simple ? (*camera->params)[1] : (*camera->params)[2];
  const double fy = simple ? fx : (*camera->params)[1];
  const double cy = simple ? (*camera->params)[2] : (*camera->params)[3];

  StageRun run({.name = "stem_width",
                .out_dir = request.work / "phenotype" / "stem_width",
                .inputs = scan.ReferencedFiles(),
                .outputs = {"frames.csv", "stems.csv", "plot_stem_width.csv", "histogram.png"},
                .config = OptionsJson(o),
                .command_line = request.command_line,
                .force = request.force});
  if (!run.Prepare()) return;
  const auto started = std::chrono::steady_clock::now();
  // One thread: a campaign runs scans side by side, and OpenCV's pool on a small window costs
  // more in hand-offs than it saves (and makes per-frame times depend on the machine's load).
  cv::setNumThreads(1);

  std::string frames_csv = "capture,frame,t_s,status,track";
  for (int i = 1; i <= o.lines; ++i) frames_csv += ",wp" + std::to_string(i) + "_px";
  frames_csv += ",wp_mean_px,u_px,flow_vx_px,speed_mps,distance_m,width_flow_mm,width_lidar_mm\n";
  // frames.csv rows, kept until the tracks are closed: without per-frame Farneback a detection's
  // V_X (flow_vx_px) and W_S (width_flow_mm) are its track's, known only then.
  struct FrameRow {
    std::string head;          // up to u_px (or the whole row, for a frame without a detection)
    int track = 0;
    double vx = std::nan(""), k = 0, metres_per_frame = 0, w_flow = std::nan("");
    std::string middle, tail;  // speed and distance; W_L
  };
  std::vector<FrameRow> frame_rows;
  std::map<int, double> track_slope;  // track id (merged ones too) -> its stem's V_X
  // Per-frame Farneback feeds only frames.csv when the stems' V_X is their track's slope and
  // detections are not checked one by one: then it is not computed (it was 40 % of the time).
  const bool per_frame_flow = o.flow_per_frame || o.frame_flow_check || !o.flow_from_track;
  std::vector<Stem> stems;
  std::map<std::string, int> counts;
  std::string tracks_csv = "track,group,fate,lidar_gap_mm,lidar_gap_straight_mm,lean,lidar_offset,lidar_dy_mm,frames\n";  // debug.tracks: every track's fate
  std::string travel_csv = "frame,encoder_x_m,camera_x_m\n";
  std::string components_csv = "capture,frame,x_px,y_px,width_px,height_px,area_px,eccentricity,tilt_deg,solidity,fate\n";
  int frames_total = 0, next_track = 1;
  double process_seconds = 0, decode_seconds = 0, process_cpu_seconds = 0;

  for (const Capture& cap : scan.captures) {
    const EncoderSpeed encoder(cap.encoder);
    const LidarDistances lidar(cap.lidar, o);
    if (lidar.empty_scans() > 0)
      spdlog::warn("{}: {} of {} LIDAR scans have too few row points for a fit; frames near them have no distance",
                        cap.lidar.string(), lidar.empty_scans(), lidar.scans());
    const bool pattern = cap.video.find('%') != std::string::npos;
    cv::VideoCapture video(cap.video, pattern ? cv::CAP_IMAGES : cv::CAP_ANY);
    if (!video.isOpened()) throw InputError(cap.video, "OpenCV cannot open this as a video (unknown codec, or not a video)");
    const double declared = video.get(cv::CAP_PROP_FRAME_COUNT);
    cv::Mat frame, gray, window, small, prev_small, flow;
    std::vector<Track> active;
    std::vector<Track> closed;
    std::vector<double> camera_x;  // visually corrected camera travel per frame (position.from_flow)
    auto close_track = [&](const Track& t) { closed.push_back(t); };
    auto fate = [&](const Track& t, const std::string& what) {
      if (!o.debug_tracks) return;
      const double gap = o.track_max_lidar_gap_m > 0 ? TrackLidarGap(t.support, Median(t.leans), fx) : std::nan("");
      const double straight = o.track_max_lidar_gap_m > 0 ? TrackLidarGap(t.support, 0, fx) : std::nan("");
      const LidarCentre centre = o.UsesLidarBand() ? TrackLidarCentre(t.support, o.lidar_gap_lean ? Median(t.leans) : 0.0, fx, o.lidar_surface_fraction)
                                                   : LidarCentre{};
      for (const int m : t.members)
        tracks_csv += std::to_string(m) + "," + std::to_string(t.id) + "," + what + "," + Num(1000 * gap, 2) + "," +
                      Num(1000 * straight, 2) + "," + Num(t.leans.empty() ? std::nan("") : Median(t.leans), 4) + "," +
                      Num(centre.offset, 3) + "," + Num(1000 * centre.dy_m, 2) + "," + std::to_string(t.frames.size()) + "\n";
    };
    auto make_stem = [&](const Track& t) {
      if (static_cast<int>(t.flow_mm.size()) < o.min_track_frames) {
        ++counts["short_tracks"];
        fate(t, "short");
        return;
      }
      Stem s;
      s.id = static_cast<int>(stems.size()) + 1;
      s.frames = static_cast<int>(t.flow_mm.size());
      // A leaf in front only narrows a stem, and leaves the piece it cuts with a ragged line
      // pattern: the widths come from the frames whose lines agree best.
      const std::vector<size_t> run = LeastRagged(t.ragged, o.width_smooth_fraction);
      auto in_run = [&](const std::vector<double>& v) {
        std::vector<double> r;
        for (const size_t i : run) r.push_back(v[i]);
        return r;
      };
      s.flow_mm = TrimmedMean(in_run(t.flow_mm), o.trim_fraction);
      const double slope = TrackSlope(t);
      if (o.flow_from_track && slope > o.min_flow_px) {
        // The whole track's motion gives its depth far better than one frame's flow: a track
        // that moves at another depth's pace is a stem of the next row (or a leaf near the
        // camera) that the per-frame check let through.
        std::vector<double> ratio;
        for (size_t i = 0; i < t.k.size(); ++i) ratio.push_back(t.metres_per_frame[i] / slope * fx / t.distance[i]);
        if (std::abs(Median(ratio) - 1) > o.track_max_depth_disagreement) {
          ++counts["rejected_track_depth"];
          fate(t, "track_depth");
          return;
        }
        std::vector<double> widths;
        for (size_t i = 0; i < t.k.size(); ++i) widths.push_back(1000 * t.k[i] * t.metres_per_frame[i] / slope * fx);
        s.flow_mm = TrimmedMean(in_run(widths), o.trim_fraction);
      }
      // A leaf at the row's depth (stem-like, or hanging in the row) moves like a stem, but it
      // hangs further off vertical than a stem stands (track.max_lean), or the LIDAR sees no
      // stem where it is (track.max_lidar_gap_m).
      const double lean = Median(t.leans);
      if (o.track_max_lean > 0 && std::abs(lean) > o.track_max_lean) {
        ++counts["rejected_lean"];
        fate(t, "lean");
        return;
      }
      if (o.track_max_lidar_gap_m > 0 &&
          TrackLidarGap(t.support, o.lidar_gap_lean ? lean : 0.0, fx) > o.track_max_lidar_gap_m) {
        ++counts["rejected_lidar_gap"];
        fate(t, "lidar_gap");
        return;
      }
      const LidarCentre centre = o.track_max_lidar_offset > 0 || o.lidar_stem_depth
                                     ? TrackLidarCentre(t.support, o.lidar_gap_lean ? lean : 0.0, fx, o.lidar_surface_fraction)
                                     : LidarCentre{};
      if (o.track_max_lidar_offset > 0 && !(centre.offset <= o.track_max_lidar_offset)) {
        ++counts["rejected_lidar_offset"];
        fate(t, "lidar_offset");
        return;
      }
      if (o.lidar_stem_depth && std::isfinite(centre.dy_m)) {
        // The stem's own depth: the row line's plus its returns' offset from the line.
        std::vector<double> widths;
        for (size_t i = 0; i < t.lidar_mm.size(); ++i) widths.push_back(t.lidar_mm[i] * (1 + centre.dy_m / t.distance[i]));
        s.lidar_mm = TrimmedMean(in_run(widths), o.trim_fraction);
      } else {
        s.lidar_mm = TrimmedMean(in_run(t.lidar_mm), o.trim_fraction);
      }
      if (!camera_x.empty()) {
        std::vector<double> x;
        for (size_t i = 0; i < t.frames.size(); ++i)
          x.push_back(camera_x[static_cast<size_t>(t.frames[i])] + (cx - t.us[i]) * t.distance[i] / fx);
        s.x_m = TrimmedMean(x, o.trim_fraction);
      } else {
        s.x_m = TrimmedMean(t.x_m, o.trim_fraction);
      }
      s.lidar_offset = centre.offset;
      s.track = t.id;
      fate(t, "stem");
      stems.push_back(s);
    };
    int n = 0;
    double x_camera = 0, last_t = 0;
    std::vector<double> travel;  // the encoder's travel into each frame, m
    std::optional<double> last_speed;
    for (;; ++n) {
      const auto decode0 = std::chrono::steady_clock::now();
      if (!video.read(frame) || frame.empty()) break;
      const auto t0 = std::chrono::steady_clock::now();
      const double cpu0 = ThreadCpuSeconds();
      decode_seconds += std::chrono::duration<double>(t0 - decode0).count();
      ++frames_total;
      const double t = n / cap.fps;
      if (frame.cols != camera->width || frame.rows != camera->height)
        throw InputError(cap.video, "frame " + std::to_string(n) + " is " + std::to_string(frame.cols) + "x" +
                                        std::to_string(frame.rows) + ", but rig camera \"" + o.camera + "\" is " +
                                        std::to_string(camera->width) + "x" + std::to_string(camera->height));
      const int wh = o.window_height > 0 ? o.window_height : frame.rows - o.window_y;
      const cv::Rect roi(o.window_x, o.window_y, o.window_width, wh);
      if ((roi & cv::Rect(0, 0, frame.cols, frame.rows)) != roi)
        throw UsageError("phenotype.stem_width.window (" + std::to_string(roi.x) + ", " + std::to_string(roi.y) + ", " +
                         std::to_string(roi.width) + "x" + std::to_string(roi.height) + ") does not fit the " +
                         std::to_string(frame.cols) + "x" + std::to_string(frame.rows) + " frame");
      if (frame.channels() == 3) cv::cvtColor(frame(roi), window, cv::COLOR_BGR2GRAY);
      else frame(roi).copyTo(window);
      if (o.flow_full_frame) {
        cv::Mat full;
        if (frame.channels() == 3) cv::cvtColor(frame, full, cv::COLOR_BGR2GRAY);
        else full = frame;
        cv::resize(full, small, cv::Size(), o.flow_scale, o.flow_scale, cv::INTER_AREA);
      } else {
        cv::resize(window, small, cv::Size(), o.flow_scale, o.flow_scale, cv::INTER_AREA);
      }
      // The camera's travel from the encoder, for positions along the row.
      const auto speed = encoder.At(t, o.encoder_max_gap_s);
      const double x_before = x_camera;
      if (speed && last_speed) x_camera += 0.5 * (*speed + *last_speed) * (t - last_t);
      else if (speed) x_camera += *speed * (t - last_t);
      travel.push_back(x_camera - x_before);
      last_t = t;
      last_speed = speed;
      const auto lateral = lidar.LateralAt(t, o.lidar_max_gap_s);
      std::string status;
      if (prev_small.empty()) status = "first_frame";
      else if (!speed) status = "no_encoder";
      else if (!lateral) status = "no_lidar";
      std::vector<Detection> detections;
      if (status.empty()) {
        cv::Mat hull_mask;
        std::vector<ComponentRecord> records;
        detections = DetectStems(window, o, &hull_mask, o.debug_components ? &records : nullptr,
                                 o.canny_green_red > 0 && frame.channels() == 3 ? frame(roi) : cv::Mat());
        for (const ComponentRecord& r : records)
          components_csv += cap.id + "," + std::to_string(n) + "," + std::to_string(r.box.x + o.window_x) + "," +
                            std::to_string(r.box.y + o.window_y) + "," + std::to_string(r.box.width) + "," +
                            std::to_string(r.box.height) + "," + std::to_string(r.area) + "," + Num(r.eccentricity, 3) + "," +
                            Num(r.tilt_deg, 1) + "," + Num(r.solidity, 3) + "," + r.fate + "\n";
        if (detections.empty()) status = "no_stem";
        else if (!per_frame_flow) {
          // no per-frame flow (above)
        } else if (o.flow_full_frame || o.flow_margin_px <= 0)
          cv::calcOpticalFlowFarneback(prev_small, small, flow, o.flow_pyr_scale, o.flow_levels, o.flow_winsize,
                                       o.flow_iterations, o.flow_poly_n, o.flow_poly_sigma, 0);
        else {
          // Flow only over the columns the candidates span (plus a margin for Farneback's
          // window): the rest of the window is never sampled, and flow costs per pixel.
          int lo = window.cols, hi = 0;
          for (const Detection& d : detections) {
            lo = std::min(lo, d.box.x);
            hi = std::max(hi, d.box.x + d.box.width);
          }
          const int c0 = std::max(0, static_cast<int>(std::floor((lo - o.flow_margin_px) * o.flow_scale)));
          const int c1 = std::min(small.cols, static_cast<int>(std::ceil((hi + o.flow_margin_px) * o.flow_scale)));
          flow.create(small.size(), CV_32FC2);
          flow.setTo(cv::Scalar::all(0));
          cv::Mat part;
          cv::calcOpticalFlowFarneback(prev_small.colRange(c0, c1).clone(), small.colRange(c0, c1).clone(), part,
                                       o.flow_pyr_scale, o.flow_levels, o.flow_winsize, o.flow_iterations,
                                       o.flow_poly_n, o.flow_poly_sigma, 0);
          part.copyTo(flow.colRange(c0, c1));
        }
      }
      small.copyTo(prev_small);
      const std::string prefix = cap.id + "," + std::to_string(n) + "," + Num(t, 4) + ",";
      if (!status.empty()) {
        ++counts[status];
        FrameRow row;
        row.head = prefix + status + ",";
        for (int i = 0; i < o.lines + 4; ++i) row.head += ",";  // track, the W_P,i, mean, u, flow: empty
        row.head += (speed ? Num(*speed, 4) : "") + "," +
                    (lateral ? Num(*lateral - cap.camera_from_lidar_lateral_m, 4) : "") + ",,\n";
        frame_rows.push_back(std::move(row));
      } else {
        ++counts["with_stems"];
      }
      const double distance = lateral ? *lateral - cap.camera_from_lidar_lateral_m : 0;
      // Associate detections with tracks by predicted position, nearest first.
      std::vector<int> assigned(detections.size(), -1);
      std::vector<bool> used(active.size(), false);
      std::vector<std::pair<double, std::pair<size_t, size_t>>> pairs;
      for (size_t d = 0; d < detections.size(); ++d)
        for (size_t k = 0; k < active.size(); ++k) {
          const double predicted = PredictU(active[k], n);
          const double gap = std::abs(predicted - (detections[d].u + o.window_x));
          // A stem keeps its width from frame to frame; a much wider detection is the stem
          // merged with a leaf (or another object), which would drag the track off.
          if (active[k].wp.size() >= 2 && o.track_max_width_change > 0) {
            const double w = Median(active[k].wp);
            if (std::abs(detections[d].wp_mean - w) > o.track_max_width_change * w) continue;
          }
          if (gap < std::max(o.track_gate_px, 0.3 * detections[d].wp_mean)) pairs.push_back({gap, {d, k}});
        }
      std::sort(pairs.begin(), pairs.end());
      for (const auto& [gap, dk] : pairs)
        if (assigned[dk.first] < 0 && !used[dk.second]) {
          assigned[dk.first] = static_cast<int>(dk.second);
          used[dk.second] = true;
        }
      for (size_t d = 0; d < detections.size(); ++d) {
        Detection& det = detections[d];
        const double u = det.u + o.window_x;
        Detection at = det;  // flow is sampled in the flow image's own frame
        if (o.flow_full_frame) at.box += cv::Point(o.window_x, o.window_y);
        const double vx = per_frame_flow ? MedianFlowX(flow, at, o.flow_scale) : std::nan("");
        const double cosine = o.correct_view_angle ? std::cos(std::atan((u - cx) / fx)) : 1.0;
        const double k = det.wp_mean * cosine / fx;  // width per metre of depth
        // Depth of the stem's axis: the LIDAR's row line runs through the stems' near surfaces,
        // on average lidar.surface_fraction (pi/4) of a half width in front of their axes. (The
        // whole half width, as first written, put every depth ~0.9 % too far on the simulated
        // plots: the fitted line lay 6.9-8.8 mm in front of the row's axes, not ~10.5.)
        const double surface = o.correct_surface_depth ? 1.0 / (1.0 - 0.5 * o.lidar_surface_fraction * k) : 1.0;
        const double depth_flow = (*speed / cap.fps) / vx * fx;
        // Pixel velocity the encoder and LIDAR predict for a stem of this row.
        const double expected_vx = (*speed / cap.fps) * fx / (distance * surface);
        std::string why;
        // Per-frame Farneback on a wide smooth stem reads as little as half its motion (its
        // interior has no texture), which put 30 mm stems "at another depth" in every frame and
        // lost them (and biased the plot mean low). With flow.from_track the track's slope,
        // which is right on them, makes this check once per track.
        if (o.frame_flow_check || !o.flow_from_track) {
          if (!(vx > o.min_flow_px)) why = "no_flow";
          else if (std::abs(depth_flow - distance) > o.max_depth_disagreement * distance) why = "other_row";
        }
        // The flow of the hull is the axis's (its median sits mid-stem), so no surface term here.
        const double w_flow = why.empty() ? 1000 * k * depth_flow : std::nan("");
        const double w_lidar = why.empty() ? 1000 * k * distance * surface : std::nan("");
        int track = 0;
        if (why.empty()) {
          if (assigned[d] < 0) {
            const double v0 = o.flow_from_track ? expected_vx : vx;
            active.push_back(Track{next_track, u, v0, n, {}, {}, {}, {}, {}, {}, {}, {}, {}, {next_track}, {}, {}, {}});
            ++next_track;
            used.push_back(true);
            assigned[d] = static_cast<int>(active.size()) - 1;
          }
          Track& tr = active[static_cast<size_t>(assigned[d])];
          tr.velocity = o.flow_from_track ? expected_vx : vx;
          tr.u = u;
          tr.last_frame = n;
          tr.flow_mm.push_back(w_flow);
          tr.frames.push_back(n);
          tr.us.push_back(u);
          tr.metres_per_frame.push_back(*speed / cap.fps);
          tr.k.push_back(k);
          tr.wp.push_back(det.wp_mean);
          tr.ragged.push_back(LineSpread(det.wp));
          tr.distance.push_back(distance * surface);  // the axis's depth: what the centre's motion and offset scale with
          tr.lidar_mm.push_back(w_lidar);
          if (o.UsesLidarBand()) {
            // Where the LIDAR should see this stem: its place along the row at the scan's time
            // (the robot moved speed x (t - t_scan) meanwhile), and how far below the
            // detection's centre the LIDAR's plane crosses the stem in the image.
            LidarSupportFrame f;
            if (const auto scan_i = lidar.ScanAt(t, o.lidar_max_gap_s)) {
              f.depth_m = distance * surface;
              f.x_m = (cx - u) * f.depth_m / fx + o.camera_ahead_of_lidar_m + *speed * (t - lidar.ScanTime(*scan_i));
              f.dz_px = cy + o.camera_above_lidar_m * fy / f.depth_m - (det.v + o.window_y);
              f.band_x = &lidar.BandX(*scan_i);
              f.band_dy = &lidar.BandDy(*scan_i);
              f.half_m = 0.5 * k * f.depth_m;
              f.ray = (cx - u) / fx;
              f.lateral_m = distance + cap.camera_from_lidar_lateral_m;
              f.t_scan = lidar.ScanTime(*scan_i);
            }
            tr.support.push_back(f);
          }
          tr.leans.push_back(det.lean);
          // Along the row: the camera's travel plus the stem's offset from the optical axis. The
          // stem moves towards +u as the robot drives on, so it lies ahead by (cx - u) D / f.
          tr.x_m.push_back(x_camera + (cx - u) * distance / fx);
          track = tr.id;
        } else {
          ++counts["rejected_" + why];
        }
        FrameRow row;
        row.head = prefix + (why.empty() ? "stem" : why) + "," + (track ? std::to_string(track) : "");
        for (const double w : det.wp) row.head += "," + Num(w, 0);
        row.head += "," + Num(det.wp_mean, 2) + "," + Num(u, 1) + ",";
        row.track = track;
        row.vx = vx;
        row.k = k;
        row.metres_per_frame = *speed / cap.fps;
        row.w_flow = w_flow;
        row.middle = "," + Num(*speed, 4) + "," + Num(distance, 4) + ",";
        row.tail = "," + Num(w_lidar, 2) + "\n";
        frame_rows.push_back(std::move(row));
      }
      // Close tracks unseen for too long.
      for (size_t k = 0; k < active.size();) {
        if (n - active[k].last_frame > o.track_max_missed) {
          close_track(active[k]);
          active.erase(active.begin() + static_cast<long>(k));
        } else {
          ++k;
        }
      }
      process_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      process_cpu_seconds += ThreadCpuSeconds() - cpu0;
    }
    for (const Track& t : active) close_track(t);
    counts["merged_tracks"] += MergeTracks(&closed, o.track_merge_m);
    if (o.position_from_flow) camera_x = VisualTravel(closed, travel, fx, o);
    std::vector<double> encoder_x(travel.size(), 0.0);  // the encoder's travel up to each frame
    for (size_t f = 0; f < travel.size(); ++f) encoder_x[f] = (f ? encoder_x[f - 1] : 0.0) + travel[f];
    if (o.debug_tracks) {
      for (size_t f = 0; f < travel.size(); ++f)
        travel_csv += std::to_string(f) + "," + Num(encoder_x[f], 5) + "," + (camera_x.empty() ? "" : Num(camera_x[f], 5)) + "\n";
    }
    for (const Track& t : closed)
      for (const int m : t.members) track_slope[m] = TrackSlope(t);
    const size_t first_stem = stems.size();
    // debug.tracks: the LIDAR's own width of each stem, from the scans that see it abreast (its
    // beams cross the row nearly square on, so the 1 cm range noise hardly moves them along it):
    // the stem's place at the LIDAR's height, carried to each scan by the encoder's travel.
    const double video_end_s = static_cast<double>(encoder_x.size() - 1) / cap.fps;
    auto encoder_at = [&](double ts) {
      const double p = std::clamp(ts * cap.fps, 0.0, static_cast<double>(encoder_x.size() - 1));
      const size_t f = static_cast<size_t>(p);
      const double w = p - static_cast<double>(f);
      return f + 1 < encoder_x.size() ? (1 - w) * encoder_x[f] + w * encoder_x[f + 1] : encoder_x[f];
    };
    auto lidar_extent = [&](const Track& t) {
      if (!o.debug_tracks || !(o.lidar_extent_abreast_m > 0) || t.support.empty()) return std::nan("");
      const double lean = o.lidar_gap_lean ? Median(t.leans) : 0.0;
      const LidarCentre centre = TrackLidarCentre(t.support, lean, fx, o.lidar_surface_fraction);
      const double dy = std::isfinite(centre.dy_m) ? centre.dy_m : 0.0;
      std::vector<double> place, half;
      for (const LidarSupportFrame& f : t.support) {
        if (f.band_x == nullptr) continue;
        place.push_back(CarriedDown(f, lean, fx, f.depth_m + dy) + encoder_at(f.t_scan));
        half.push_back(f.half_m);
      }
      if (place.empty()) return std::nan("");
      const double x0 = Median(place), h = Median(half);
      std::vector<double> extents;
      for (size_t i = 0; i < static_cast<size_t>(lidar.scans()); ++i) {
        // Outside the video the encoder position is clamped, frozen: no place for the stem.
        const double ts = lidar.ScanTime(i);
        if (!lidar.fitted(i) || ts < 0 || ts > video_end_s) continue;
        const double x = x0 - encoder_at(ts);
        if (std::abs(x) > o.lidar_extent_abreast_m) continue;
        const double e = RunExtent(lidar.BandX(i), x, h + o.lidar_extent_gap_m, o.lidar_extent_gap_m);
        if (!std::isnan(e)) extents.push_back(1000 * e);
      }
      return extents.empty() ? std::nan("") : Median(std::move(extents));
    };
    for (const Track& t : closed) {
      const size_t before = stems.size();
      make_stem(t);
      if (stems.size() > before) stems.back().lidar_extent_mm = lidar_extent(t);
    }
    if (o.min_spacing_m > 0) {
      // Two stems of one row stand apart: two tracks whose positions along the row are closer
      // than that and that were seen at the same time (else merging joined them) are one stem
      // seen twice (two pieces side by side) or a stem and a stem-like leaf hanging next to it.
      // Keep the one seen in more frames (the whole stem), drop the other.
      std::vector<Stem> mine(stems.begin() + static_cast<long>(first_stem), stems.end());
      std::vector<SpacedStem> spaced;
      for (const Stem& c : mine) spaced.push_back({c.x_m, c.frames, c.lidar_offset});
      const std::vector<size_t> keep = KeepSpacedStems(spaced, o.min_spacing_m, o.distinct_spacing_m, o.distinct_lidar_offset,
                                                       o.distinct_min_frame_ratio);
      counts["suppressed_tracks"] += static_cast<int>(mine.size() - keep.size());
      stems.resize(first_stem);
      for (const size_t i : keep) stems.push_back(mine[i]);
    }
    if (n == 0) throw InputError(cap.video, "no frame could be read (empty or damaged video)");
    if (declared > 0 && n < static_cast<int>(declared) - 1)
      throw InputError(cap.video, "the video stops early: read " + std::to_string(n) + " of the " +
                                      std::to_string(static_cast<int>(declared)) + " frames its header declares (truncated file?)");
    const int without = counts["no_encoder"] + counts["no_lidar"];
    if (without >= n - 1)
      throw InputError(cap.encoder, "no frame of " + cap.video + " (0 to " + Num((n - 1) / cap.fps, 2) +
                                        " s) has both an encoder reading (" + cap.encoder.string() + ") and a LIDAR row distance (" +
                                        cap.lidar.string() + ") in time: their timestamps do not cover the video");
    if (without > 0)
      spdlog::warn("{}: {} of {} frames skipped without sensor data ({} no encoder speed, {} no LIDAR distance)",
                        cap.video, without, n, counts["no_encoder"], counts["no_lidar"]);
  }
  std::sort(stems.begin(), stems.end(), [](const Stem& a, const Stem& b) { return a.x_m < b.x_m; });
  std::string stems_csv = "scan_id,plot,stem,x_m,frames,width_flow_mm,width_lidar_mm\n";
  double sf = 0, sl = 0, qf = 0, ql = 0;
  int nf = 0, nl = 0;
  for (size_t i = 0; i < stems.size(); ++i) {
    const Stem& s = stems[i];
    stems_csv += scan.scan_id + "," + scan.plot + "," + std::to_string(i + 1) + "," + Num(s.x_m, 4) + "," +
                 std::to_string(s.frames) + "," + Num(s.flow_mm, 2) + "," + Num(s.lidar_mm, 2) + "\n";
    if (!std::isnan(s.flow_mm)) { sf += s.flow_mm; qf += s.flow_mm * s.flow_mm; ++nf; }
    if (!std::isnan(s.lidar_mm)) { sl += s.lidar_mm; ql += s.lidar_mm * s.lidar_mm; ++nl; }
  }
  if (stems.empty())
    throw InputError(scan.folder, "no stem was found in " + std::to_string(frames_total) +
                                      " frames (check the window and components.* options); nothing to tabulate");
  auto mean = [](double s, int n) { return n ? s / n : std::nan(""); };
  auto sd = [](double s, double q, int n) { return n > 1 ? std::sqrt(std::max(0.0, (q - s * s / n) / (n - 1))) : std::nan(""); };
  const double mf = mean(sf, nf), ml = mean(sl, nl), df = sd(sf, qf, nf), dl = sd(sl, ql, nl);
  const std::string plot_csv = "scan_id,plot,stems,width_flow_mean_mm,width_flow_sd_mm,width_lidar_mean_mm,width_lidar_sd_mm\n" +
                               scan.scan_id + "," + scan.plot + "," + std::to_string(stems.size()) + "," + Num(mf, 2) + "," +
                               Num(df, 2) + "," + Num(ml, 2) + "," + Num(dl, 2) + "\n";
  for (const FrameRow& row : frame_rows) {
    frames_csv += row.head;
    if (row.middle.empty()) continue;  // a frame without a detection: the row is whole
    double vx = row.vx, w_flow = row.w_flow;
    if (!per_frame_flow && row.track) {
      const auto it = track_slope.find(row.track);
      if (it != track_slope.end() && it->second > o.min_flow_px) {
        vx = it->second;
        w_flow = 1000 * row.k * row.metres_per_frame / vx * fx;
      }
    }
    frames_csv += Num(vx, 3) + row.middle + Num(w_flow, 2) + row.tail;
  }
  WriteFileAtomic(run.Output("frames.csv"), frames_csv);
  WriteFileAtomic(run.Output("stems.csv"), stems_csv);
  WriteFileAtomic(run.Output("plot_stem_width.csv"), plot_csv);
  if (o.debug_tracks) {
    std::string groups = "group,stem,lidar_extent_mm\n";
    for (size_t i = 0; i < stems.size(); ++i)
      groups += std::to_string(stems[i].track) + "," + std::to_string(i + 1) + "," + Num(stems[i].lidar_extent_mm, 2) + "\n";
    WriteFileAtomic(run.Output("debug_tracks.csv"), tracks_csv);
    WriteFileAtomic(run.Output("debug_stems.csv"), groups);
    WriteFileAtomic(run.Output("debug_travel.csv"), travel_csv);
  }
  if (o.debug_components) WriteFileAtomic(run.Output("debug_components.csv"), components_csv);
  DrawHistogram(run.Output("histogram.png"), stems, o.histogram_bin_mm, scan.plot);
  Json frame_counts = Json::object();
  for (const auto& [k, v] : counts) frame_counts[k] = v;
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  run.Complete({{"frames", frames_total}, {"frame_status", frame_counts}, {"stems", stems.size()},
                {"width_flow_mean_mm", mf}, {"width_lidar_mean_mm", ml},
                {"ms_per_frame", 1000 * process_seconds / std::max(1, frames_total)},
                {"cpu_ms_per_frame", 1000 * process_cpu_seconds / std::max(1, frames_total)},
                {"ms_per_frame_decode", 1000 * decode_seconds / std::max(1, frames_total)}, {"seconds", seconds}});
  spdlog::info("{}: {} stems in {} frames; plot mean {} mm (flow), {} mm (LIDAR); {:.2f} ms per frame",
                    scan.scan_id, stems.size(), frames_total, Num(mf, 2), Num(ml, 2), 1000 * process_seconds / std::max(1, frames_total));
}

int StemWidthMain(int argc, char** argv) {
  return RunTool("phenotype stem-width", [&](CLI::App& app) {
    app.description("stem_video scan -> WORK/phenotype/stem_width/{frames,stems,plot_stem_width}.csv (FORMATS.md)");
    CommonOptions common;
    std::string scan, work;
    app.add_option("--scan", scan, "stem_video scan folder (or its scan.json)")->required();
    app.add_option("--out", work, "work folder")->required();
    AddCommonOptions(app, common);
    app.footer(ConfigFooter<StemWidthOptions>());
    app.parse(argc, argv);
    SetupLogging("phenotype", ParseLogLevel(common.log_level));
    StemWidthRequest request;
    request.scan = scan;
    request.work = work;
    request.options = LoadOptions<StemWidthOptions>(common.config_file, common.sets);
    request.command_line = CommandLine(argc, argv);
    request.force = common.force;
    RunStemWidth(request);
    return 0;
  });
}

}  // namespace phenopod
