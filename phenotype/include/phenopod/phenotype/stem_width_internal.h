#pragma once
// The pieces of the stem-width method, exposed for unit tests and the benchmark.

#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "phenopod/phenotype/stem_width.h"

namespace phenopod::stemwidth {

// A numeric CSV with exactly `columns` as its header; the first column is a time that never goes
// back. InputError names the file and line otherwise.
std::vector<std::vector<double>> ReadNumericCsv(const std::filesystem::path& file,
                                                const std::vector<std::string>& columns);

// Encoder speed, linearly interpolated between readings; nothing when the nearest reading is
// further than max_gap (so the timestamps do not cover that moment).
class EncoderSpeed {
 public:
  explicit EncoderSpeed(const std::filesystem::path& file);
  std::optional<double> At(double t, double max_gap) const;

 private:
  std::vector<double> t_, v_;
};

// Lateral LIDAR-to-row distance of the camera-side row, fitted per scan.
std::optional<double> FitRowDistance(const std::vector<double>& angle, const std::vector<double>& range,
                                     const StemWidthOptions& o, int* used = nullptr);

// The returns of one scan on the fitted row line (within lidar.band_m of it): their positions
// along the row (LIDAR x, forward), sorted. Empty when the scan has no fit.
// dy (optional): each return's lateral offset from the line, in the same order.
std::vector<double> RowBandX(const std::vector<double>& angle, const std::vector<double>& range,
                             const StemWidthOptions& o, std::vector<double>* dy = nullptr);

// Distance from x to the nearest of the sorted positions; +inf when there are none.
double NearestGap(const std::vector<double>& sorted_x, double x);

// One frame of a track, for the LIDAR support check: where the track says its stem is along the
// row in the LIDAR's frame at the scan's time (x_m, at the detection's centre height), how many
// image rows the LIDAR's plane lies below that centre (dz_px), the depth and the scan's returns.
struct LidarSupportFrame {
  double x_m = 0, dz_px = 0, depth_m = 0;
  const std::vector<double>* band_x = nullptr;
  // For the centring check and the stem's own depth: the scan's returns' lateral offsets from the
  // row line (parallel to band_x; + is farther from the robot) and the stem's half width, m.
  const std::vector<double>* band_dy = nullptr;
  double half_m = 0;
  double lateral_m = 0;  // the LIDAR's distance to the row line
  double ray = 0;        // (cx - u) / f: x_m moves by ray x a change of depth
  double t_scan = 0;     // the scan's time (for lidar extent: the stem's place in other scans)
};
// The track's median gap to the row returns, each frame's position carried down dz_px rows
// along `lean` (du/dv of the stem in the image; 0 = straight down). +inf without frames.
double TrackLidarGap(const std::vector<LidarSupportFrame>& frames, double lean, double fx);

// The returns a track's stem gives the LIDAR, frame by frame: those within its half width of
// where their mean should lie (its position, carried down along `lean` as for TrackLidarGap,
// moved towards the LIDAR by surface_fraction (lidar.surface_fraction, pi/4) of the half width
// times the sine of the angle it is seen at: the beams hit the near side of a round stem). offset: the median over frames of |their mean x
// - that place| / half width (+inf for a frame with none): ~0 for a stem, whose returns span it
// evenly; >= ~0.5 for a leaf hanging beside a stem, which catches only the neighbour's edge;
// +inf when the median frame has none. dy_m: the median over frames with
// returns of their mean lateral offset from the row line (the stem's own depth is the row's plus
// this); NaN when no frame has returns or band_dy is missing.
struct LidarCentre {
  double offset = std::numeric_limits<double>::infinity();
  double dy_m = std::numeric_limits<double>::quiet_NaN();
};
LidarCentre TrackLidarCentre(const std::vector<LidarSupportFrame>& frames, double lean, double fx,
                             double surface_fraction);

// Of stems nearer than min_spacing along the row, which are kept (indices, in rank order: more
// frames first). A stem is dropped when a kept one lies nearer than min_spacing, unless both are
// centred on their own LIDAR returns (offset <= distinct_offset), at least distinct_spacing apart
// (when distinct_spacing > 0) and seen in comparable numbers of frames (the fewer at least
// distinct_min_frame_ratio of the more): two stems of the row, not a stem and a second piece of
// it or a leaf beside it.
struct SpacedStem {
  double x_m = 0;
  int frames = 0;
  double lidar_offset = std::numeric_limits<double>::infinity();
};
std::vector<size_t> KeepSpacedStems(const std::vector<SpacedStem>& stems, double min_spacing, double distinct_spacing,
                                    double distinct_offset, double distinct_min_frame_ratio);

// The LIDAR's own width of a stem in one scan: the run of sorted row returns around x (the
// nearest return within search_m of x starts it; neighbours closer than max_gap_m extend it),
// its extent scaled by n / (n - 1) (n evenly spaced beams across a width span n - 1 steps).
// NaN when no return lies within search_m or the run has fewer than 3 returns.
double RunExtent(const std::vector<double>& sorted_x, double x, double search_m, double max_gap_m);

class LidarDistances {
 public:
  LidarDistances(const std::filesystem::path& file, const StemWidthOptions& o);
  // The lateral distance of the nearest usable scan within max_gap.
  std::optional<double> LateralAt(double t, double max_gap) const;
  // The nearest usable scan within max_gap (index for ScanTime / BandX).
  std::optional<size_t> ScanAt(double t, double max_gap) const;
  double ScanTime(size_t i) const { return t_[i]; }
  const std::vector<double>& BandX(size_t i) const { return band_x_[i]; }
  const std::vector<double>& BandDy(size_t i) const { return band_dy_[i]; }
  int scans() const { return static_cast<int>(t_.size()); }
  bool fitted(size_t i) const { return !std::isnan(lateral_[i]); }
  int empty_scans() const { return empty_scans_; }

 private:
  std::vector<double> t_, lateral_;
  std::vector<std::vector<double>> band_x_, band_dy_;  // sorted by x; dy parallel
  int empty_scans_ = 0;
};

// One stem candidate in the window.
struct Detection {
  cv::Rect box;             // in window coordinates
  cv::Mat hull;             // 8-bit convex-hull mask over box
  std::vector<double> wp;   // pixel width on each of the N lines (NaN where a line misses it)
  double wp_mean = 0;
  double u = 0, v = 0;      // centroid, window coordinates
  double eccentricity = 0, tilt_deg = 0;
  double lean = 0;          // du/dv of the major axis (signed: + leans right going down)
};

// For debug.components (diagnosis of stems never detected): a component of the inverted mask
// and the first filter that dropped it ("area", "side", "moments", "eccentricity", "tilt",
// "solidity", "lines"; "kept"; "merged_lines" for a merged detection whose pieces were kept but
// whose whole holds too few lines, with its hull's area), with the measures computed before that
// filter (NaN otherwise; eccentricity and tilt are computed together).
struct ComponentRecord {
  cv::Rect box;  // window coordinates
  int area = 0;
  double eccentricity = std::numeric_limits<double>::quiet_NaN();
  double tilt_deg = std::numeric_limits<double>::quiet_NaN();
  double solidity = std::numeric_limits<double>::quiet_NaN();
  std::string fate;
};

// Foreground extraction (paper 3.1) on the grey window: Canny, dilate, erode, invert,
// components by size, eccentricity and tilt, convex hull, widths on N lines. components
// (optional): every component of at least a tenth of components.min_area_px (per band), with
// its fate. window_bgr (optional): the same window in colour, for canny.green_red's edges.
std::vector<Detection> DetectStems(const cv::Mat& window_gray, const StemWidthOptions& o, cv::Mat* hull_mask,
                                   std::vector<ComponentRecord>* components = nullptr, const cv::Mat& window_bgr = cv::Mat());

// The median x flow over a detection's hull (flow computed at `scale`), in window px per frame.
double MedianFlowX(const cv::Mat& flow, const Detection& d, double scale);

// Mean after trimming `trim` of the values from each end; NaNs ignored.
double TrimmedMean(std::vector<double> v, double trim);

// The middle value (of an even count, the upper of the two middle ones); NaN when empty.
double Median(std::vector<double> v);
// (max - min) / median of a detection's line widths (NaN lines skipped; NaN under two lines).
double LineSpread(const std::vector<double>& wp);
// Indices of the ceil(fraction n) frames of least spread (NaN last; fraction 0: all, by spread).
std::vector<size_t> LeastRagged(const std::vector<double>& spread, double fraction);

}  // namespace phenopod::stemwidth
