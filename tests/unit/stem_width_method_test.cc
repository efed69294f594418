// The stem-width method's pieces against known answers: the row-line fit, the foreground and
// pixel widths, encoder interpolation and coverage, the CSV readers and the config subsection.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "phenopod/core/config.h"
#include "phenopod/phenotype/phenotype.h"
#include "phenopod/phenotype/stem_width.h"
#include "phenopod/phenotype/stem_width_internal.h"
#include "test_support.h"

namespace phenopod {
namespace {

using namespace stemwidth;

constexpr double kRowFitToleranceM = 0.004;  // a UTM-30LX's noise is ~1 cm per return
constexpr double kPixelWidthTolerancePx = 2.5;

TEST(StemWidthLidar, RowLineFitIgnoresNearLeavesAndOtherRows) {
  StemWidthOptions o;
  std::vector<double> angle, range;
  cv::RNG rng(7);
  const double lateral = 0.38;
  for (int b = 0; b <= 1080; ++b) {
    const double a = (-135 + 0.25 * b) * M_PI / 180;
    double r = 0;
    if (std::sin(a) < -0.05) r = lateral / -std::sin(a) + rng.gaussian(0.01);  // the row on the right
    if (std::abs(r * std::cos(a)) > 2.5) r = 0;
    if (rng.uniform(0.0, 1.0) < 0.1) r = rng.uniform(0.04, 0.24);               // leaves at the robot
    if (std::sin(a) > 0.05) r = 0.38 / std::sin(a);                              // the other row
    angle.push_back(a);
    range.push_back(r);
  }
  int used = 0;
  const auto d = FitRowDistance(angle, range, o, &used);
  ASSERT_TRUE(d.has_value());
  EXPECT_NEAR(*d, lateral, kRowFitToleranceM);
  EXPECT_GT(used, 100);
}

TEST(StemWidthLidar, EmptyScanHasNoFit) {
  StemWidthOptions o;
  EXPECT_FALSE(FitRowDistance({}, {}, o).has_value());
  EXPECT_FALSE(FitRowDistance({-1.5, -1.4}, {0.0, 0.0}, o).has_value());
}

// The window's cluttered background: dark leaf-like ellipses, the same for every call.
cv::Mat ClutteredWindow() {
  cv::Mat img(480, 192, CV_8U);
  cv::RNG rng(3);
  img.setTo(30);
  for (int i = 0; i < 400; ++i)
    cv::ellipse(img, cv::Point(rng.uniform(0, 192), rng.uniform(0, 480)), cv::Size(rng.uniform(3, 20), rng.uniform(2, 8)),
                rng.uniform(0.0, 180.0), 0, 360, cv::Scalar(rng.uniform(10, 70)), -1);
  return img;
}

// A round stem's shading at fraction t of its width: bright on the axis, darker at the edges.
uchar StemShade(double t) {
  return static_cast<uchar>(80 + 120 * std::sqrt(std::max(0.0, 1 - (2 * t - 1) * (2 * t - 1))));
}

// A smooth shaded stem of known width on a cluttered background.
cv::Mat StemWindow(int stem_px, int left) {
  cv::Mat img = ClutteredWindow();
  for (int c = left; c < left + stem_px; ++c) img.col(c).setTo(StemShade((c + 0.5 - left) / stem_px));
  return img;
}

TEST(StemWidthForeground, OneStemItsWidthOnEightLines) {
  StemWidthOptions o;
  for (const int width : {30, 45, 60}) {
    cv::Mat hull;
    const auto found = DetectStems(StemWindow(width, 70), o, &hull);
    ASSERT_EQ(found.size(), 1u) << width;
    EXPECT_NEAR(found[0].wp_mean, width, kPixelWidthTolerancePx) << width;
    EXPECT_EQ(found[0].wp.size(), 8u);
    EXPECT_NEAR(found[0].u, 70 + width / 2.0, 2.0);
    EXPECT_GT(found[0].eccentricity, 0.8);
  }
}

// A 10 mm stem at 30 cm is ~18 px: the paper's 25 px dilation (and the 21 px one before)
// closes its interior, the default 15 px keeps it at its width.
TEST(StemWidthForeground, ThinStemSurvivesTheDefaultDilationOnly) {
  StemWidthOptions o;
  cv::Mat hull;
  const auto found = DetectStems(StemWindow(18, 70), o, &hull);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_NEAR(found[0].wp_mean, 18, kPixelWidthTolerancePx);
  for (const int paper_like : {21, 25}) {
    StemWidthOptions wide;
    wide.dilate_width = paper_like;
    wide.erode_size = 15;
    EXPECT_TRUE(DetectStems(StemWindow(18, 70), wide, &hull).empty()) << paper_like;
  }
}

// The median of the lines: a piece whose slanted end (cut by a crossing leaf) crosses one line
// at a fraction of the stem still reads the stem's width.
TEST(StemWidthForeground, SlantedCutEndDoesNotNarrowTheWidth) {
  cv::Mat img = StemWindow(40, 70);
  // A smooth blade over the stem's top whose lower edge runs at 45 deg (y = x): line 2 (row 90)
  // crosses the stem's piece where the edge cuts it, at about half the stem's width.
  const std::vector<std::vector<cv::Point>> leaf{{{0, 0}, {191, 0}, {191, 191}}};
  cv::fillPoly(img, leaf, cv::Scalar(150));
  StemWidthOptions o;
  cv::Mat hull;
  const auto found = DetectStems(img, o, &hull);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_NEAR(found[0].wp_mean, 40, kPixelWidthTolerancePx);
}

TEST(StemWidthForeground, WithoutTheCorrectionTheMorphologyNarrowsTheStem) {
  StemWidthOptions o;
  o.correct_morphology = false;
  cv::Mat hull;
  const auto found = DetectStems(StemWindow(45, 70), o, &hull);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_NEAR(found[0].wp_mean, 45 - (o.dilate_width - o.erode_size), kPixelWidthTolerancePx);
}

// A smooth leaf blade across the stem (its near-horizontal edges are erased by the erosion, so its
// white region touches the stem's): the stem's pieces above and below are found as one stem, at
// the stem's width, and the blade is not a stem.
TEST(StemWidthForeground, LeafAcrossTheStemIsCutAway) {
  StemWidthOptions o;
  cv::Mat img = StemWindow(40, 70);
  const std::vector<std::vector<cv::Point>> leaf{{{0, 200}, {191, 150}, {191, 210}, {0, 260}}};
  cv::fillPoly(img, leaf, cv::Scalar(150));
  cv::Mat hull;
  const auto found = DetectStems(img, o, &hull);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_NEAR(found[0].wp_mean, 40, kPixelWidthTolerancePx);
  EXPECT_NEAR(found[0].u, 90, 2.0);
}

// Leaves of the stem's grey but greener, crossing it in every band: the grey edges leave the
// stem's pieces joined to the leaves, which reach the window's sides, so nothing passes; the
// colour edges (canny.green_red) cut the pieces free, at the stem's width.
TEST(StemWidthForeground, LeafOfTheStemsGreyIsCutAwayByItsColour) {
  cv::Mat grey = ClutteredWindow();
  const int left = 70, width = 40;
  grey.colRange(left, left + width).setTo(150);
  cv::Mat bgr;
  cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);  // background and stem: G - R = 0
  const cv::Vec3b leaf(101, 190, 90);             // grey 0.114 B + 0.587 G + 0.299 R = 150, G - R = 100
  for (const int top : {70, 250, 370}) bgr.rowRange(top, top + 40).setTo(leaf);
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  StemWidthOptions o;
  cv::Mat hull;
  o.canny_green_red = 0;
  EXPECT_TRUE(DetectStems(grey, o, &hull, nullptr, bgr).empty());
  o.canny_green_red = 2;
  const auto found = DetectStems(grey, o, &hull, nullptr, bgr);
  ASSERT_EQ(found.size(), 1u);
  EXPECT_NEAR(found[0].wp_mean, width, kPixelWidthTolerancePx);
  EXPECT_NEAR(found[0].u, left + width / 2.0, 2.0);
  // Without the colour window, grey edges only (the paper), whatever the option.
  EXPECT_TRUE(DetectStems(grey, o, &hull).empty());
}

// A stem's run of LIDAR returns, and where none is.
TEST(StemWidthLidar, RunExtentSpansOneStemsReturns) {
  std::vector<double> x;
  for (int i = 0; i <= 12; ++i) x.push_back(0.100 + 0.0017 * i);  // a 22 mm stem, 1.7 mm beam steps
  for (int i = 0; i <= 6; ++i) x.push_back(0.140 + 0.0017 * i);   // the next stem, 2 cm on
  const double e = RunExtent(x, 0.111, 0.015, 0.005);
  EXPECT_NEAR(e, 0.0017 * 12 * 13 / 12, 1e-9);
  EXPECT_TRUE(std::isnan(RunExtent(x, 0.300, 0.015, 0.005)));
  EXPECT_NEAR(RunExtent(x, 0.145, 0.015, 0.005), 0.0017 * 6 * 7 / 6, 1e-9);
}

TEST(StemWidthForeground, StemCutByTheWindowSideAndBlankWindowGiveNothing) {
  StemWidthOptions o;
  cv::Mat hull;
  EXPECT_TRUE(DetectStems(StemWindow(45, 0), o, &hull).empty());
  cv::Mat blank(480, 192, CV_8U, cv::Scalar(40));
  // A blank window is one big round-ish component touching every side: not a stem.
  EXPECT_TRUE(DetectStems(blank, o, &hull).empty());
}

TEST(StemWidthForeground, HorizontalBandIsNotAStem) {
  StemWidthOptions o;
  cv::Mat img = StemWindow(1, 0);
  img.setTo(30);
  cv::RNG rng(5);
  for (int i = 0; i < 400; ++i)
    cv::circle(img, cv::Point(rng.uniform(0, 192), rng.uniform(0, 480)), rng.uniform(2, 8), cv::Scalar(rng.uniform(10, 70)), -1);
  img.rowRange(200, 250).colRange(20, 170).setTo(180);
  cv::Mat hull;
  EXPECT_TRUE(DetectStems(img, o, &hull).empty());
}

class StemWidthFiles : public test::TempDirTest {};

TEST_F(StemWidthFiles, EncoderInterpolatesAndKnowsItsCoverage) {
  test::WriteText(Path("enc.csv"), "t_s,speed_mps\n0,0.4\n0.2,0.5\n0.4,0.3\n");
  const EncoderSpeed e(Path("enc.csv"));
  EXPECT_NEAR(*e.At(0.1, 0.45), 0.45, 1e-12);
  EXPECT_NEAR(*e.At(0.4, 0.45), 0.3, 1e-12);
  EXPECT_TRUE(e.At(0.6, 0.45).has_value());   // within a gap of the last reading
  EXPECT_FALSE(e.At(1.0, 0.45).has_value());  // beyond the readings
  EXPECT_FALSE(e.At(-0.5, 0.45).has_value());
}

TEST_F(StemWidthFiles, BadCsvsNameFileAndLine) {
  test::WriteText(Path("a.csv"), "t,speed\n0,1\n");
  EXPECT_TRUE(test::FailsWithInputError([&] { EncoderSpeed e(Path("a.csv")); }, Path("a.csv"), {"header 't_s,speed_mps'"}));
  test::WriteText(Path("b.csv"), "t_s,speed_mps\n0,0.4\n0.2,abc\n");
  EXPECT_TRUE(test::FailsWithInputError([&] { EncoderSpeed e(Path("b.csv")); }, Path("b.csv"), {"line 3", "'abc'"}));
  test::WriteText(Path("c.csv"), "t_s,speed_mps\n0.5,0.4\n0.2,0.4\n");
  EXPECT_TRUE(test::FailsWithInputError([&] { EncoderSpeed e(Path("c.csv")); }, Path("c.csv"), {"goes back"}));
  test::WriteText(Path("d.csv"), "t_s,speed_mps\n");
  EXPECT_TRUE(test::FailsWithInputError([&] { EncoderSpeed e(Path("d.csv")); }, Path("d.csv"), {"no encoder readings"}));
  StemWidthOptions o;
  test::WriteText(Path("l.csv"), "t_s,angle_rad,range_m\n");
  EXPECT_TRUE(test::FailsWithInputError([&] { LidarDistances l(Path("l.csv"), o); }, Path("l.csv"), {"no LIDAR returns"}));
  test::WriteText(Path("m.csv"), "t_s,angle_rad,range_m\n0,-1.5,0\n0,-1.4,0\n0.05,-1.5,0.1\n");
  EXPECT_TRUE(test::FailsWithInputError([&] { LidarDistances l(Path("m.csv"), o); }, Path("m.csv"), {"no LIDAR scan has"}));
}

TEST(StemWidthRobust, LeastRaggedFramesComeFirst) {
  EXPECT_NEAR(LineSpread({40, 42, 41, 40}), 2.0 / 41, 1e-12);  // the median: the upper middle one
  EXPECT_NEAR(LineSpread({40, std::nan(""), 20, 40}), 0.5, 1e-12);  // a leaf's slanted edge across two lines
  EXPECT_TRUE(std::isnan(LineSpread({40, std::nan("")})));
  const std::vector<double> spread = {0.3, std::nan(""), 0.05, 0.1};
  EXPECT_EQ(LeastRagged(spread, 0.5), (std::vector<size_t>{2, 3}));
  EXPECT_EQ(LeastRagged(spread, 0.0), (std::vector<size_t>{2, 3, 0, 1}));  // all, the line-less one last
  EXPECT_EQ(LeastRagged(spread, 0.01).size(), 1u);
  EXPECT_TRUE(LeastRagged({}, 0.5).empty());
}

TEST(StemWidthRobust, TrimmedMeanDropsTheTails) {
  EXPECT_NEAR(TrimmedMean({1, 2, 3, 4, 100}, 0.2), 3.0, 1e-12);
  EXPECT_NEAR(TrimmedMean({2, std::nan(""), 4}, 0.0), 3.0, 1e-12);
  EXPECT_TRUE(std::isnan(TrimmedMean({}, 0.2)));
}

TEST(StemWidthConfig, SubsectionIsItsOwnAndThePhenotypeSectionSkipsIt) {
  const std::string yaml =
      "phenotype:\n  nodes:\n    radius_expansion: 0.3\n  stem_width:\n    lines: 6\n    dilate: {width: 21}\n";
  StemWidthOptions sw;
  OptionSet a(StemWidthOptions::kSection);
  sw.Declare(a);
  ApplyConfigText(a, yaml, "test.yaml");
  EXPECT_EQ(sw.lines, 6);
  EXPECT_EQ(sw.dilate_width, 21);
  PhenotypeOptions ph;
  OptionSet b(PhenotypeOptions::kSection);
  ph.Declare(b);
  ApplyConfigText(b, yaml, "test.yaml");
  EXPECT_DOUBLE_EQ(ph.node_radius_expansion, 0.3);
  a.SetOverride("phenotype.stem_width.lines=4");
  EXPECT_EQ(sw.lines, 4);
  // Still strict about typos inside the subsection.
  EXPECT_THROW(ApplyConfigText(a, "phenotype:\n  stem_width:\n    linse: 6\n", "t.yaml"), UsageError);
  // The centring check's threshold is checked, and both new options load.
  EXPECT_THROW(LoadOptions<StemWidthOptions>("", {"phenotype.stem_width.track.max_lidar_offset=-0.1"}), UsageError);
  const auto centred = LoadOptions<StemWidthOptions>(
      "", {"phenotype.stem_width.track.max_lidar_offset=0", "phenotype.stem_width.lidar.stem_depth=false"});
  EXPECT_EQ(centred.track_max_lidar_offset, 0);
  EXPECT_FALSE(centred.lidar_stem_depth);
}


// ---- the LIDAR support and lean checks (track.max_lidar_gap_m, track.max_lean) ----

// One 270 deg scan ray-cast against round stems (x along the row, lateral to the right).
struct RoundStem { double x, lateral, radius; };
void CastScan(const std::vector<RoundStem>& stems, std::vector<double>* angle, std::vector<double>* range) {
  for (int b = 0; b <= 1080; ++b) {
    const double a = (-135 + 0.25 * b) * M_PI / 180;
    const double dx = std::cos(a), dy = -std::sin(a);  // lateral is -y
    double best = 0;
    for (const RoundStem& s : stems) {
      const double along = s.x * dx + s.lateral * dy;
      const double perp2 = s.x * s.x + s.lateral * s.lateral - along * along;
      if (along <= 0 || perp2 > s.radius * s.radius) continue;
      const double hit = along - std::sqrt(s.radius * s.radius - perp2);
      if (best == 0 || hit < best) best = hit;
    }
    angle->push_back(a);
    range->push_back(best);
  }
}

constexpr double kSupportedGapM = 0.002;  // a stem's own returns lie within its radius of its centre

TEST(StemWidthLidarSupport, TrackOnAStemIsKeptBetweenStemsOrAtTheNextRowDropped) {
  StemWidthOptions o;
  // The camera-side row at 0.38 m with stems every 6 cm (11 mm radius), and the next row behind.
  std::vector<RoundStem> stems;
  for (int i = -20; i <= 20; ++i) stems.push_back({0.06 * i, 0.38, 0.011});
  for (int i = -20; i <= 20; ++i) stems.push_back({0.06 * i + 0.03, 1.14, 0.011});
  std::vector<double> angle, range;
  CastScan(stems, &angle, &range);
  const std::vector<double> band = RowBandX(angle, range, o);
  ASSERT_GT(band.size(), 50u);
  for (const double x : band) EXPECT_LT(std::abs(x - 0.06 * std::round(x / 0.06)), 0.012) << "a next-row return in the band";
  const double fx = 554.3, depth = 0.30;
  auto track = [&](double x, double dz_px) {
    std::vector<LidarSupportFrame> frames;
    for (int f = 0; f < 10; ++f) frames.push_back({x + 0.0005 * (f % 3 - 1), dz_px, depth, &band});
    return frames;
  };
  const double threshold = o.track_max_lidar_gap_m;  // the default
  ASSERT_GT(threshold, 0);
  // A stem of the row (at 0.12 m ahead, in the window): kept.
  EXPECT_LT(TrackLidarGap(track(0.12, 370), 0, fx), kSupportedGapM);
  // A stem-like leaf hanging halfway between two stems: 3 cm from either's centre, 1.9 cm from
  // their surfaces. A stem of the next row (its depth misread as the row's) where no row stem is.
  EXPECT_GT(TrackLidarGap(track(0.15, 370), 0, fx), threshold);
  EXPECT_GT(TrackLidarGap(track(0.09, 370), 0, fx), threshold);
  // A leaning stem: at the camera's height 2 cm ahead of where the LIDAR sees it (lean du/dv
  // 0.1 over the 370 rows down to the LIDAR's plane at 0.3 m: 0.1 x 370 x 0.3 / 554.3 = 2 cm).
  const double shift = 0.1 * 370 * depth / fx;
  EXPECT_LT(TrackLidarGap(track(0.12 + shift, 370), 0.1, fx), kSupportedGapM);
  EXPECT_GT(TrackLidarGap(track(0.12 + shift, 370), 0, fx), 0.5 * shift);
  // No frame with a scan: no support.
  EXPECT_TRUE(std::isinf(TrackLidarGap({{0.12, 370, depth, nullptr}}, 0, fx)));
  EXPECT_NEAR(NearestGap({0.0, 0.1}, 0.07), 0.03, 1e-12);
  EXPECT_TRUE(std::isinf(NearestGap({}, 0.07)));
}

TEST(StemWidthLidarSupport, CentringDropsALeafBesideAStemAndGivesTheStemsOwnDepth) {
  constexpr double kCentredOffset = 0.25;    // a stem's own returns: centred to a quarter of its half width
  constexpr double kOwnDepthToleranceM = 0.003;
  StemWidthOptions o;
  // The row at 0.38 m, stems every 6 cm (11 mm radius); the one at 0.12 m stands 1 cm behind it.
  std::vector<RoundStem> stems;
  for (int i = -20; i <= 20; ++i) stems.push_back({0.06 * i, i == 2 ? 0.39 : 0.38, 0.011});
  std::vector<double> angle, range, dy;
  CastScan(stems, &angle, &range);
  const std::vector<double> band = RowBandX(angle, range, o, &dy);
  ASSERT_EQ(dy.size(), band.size());
  const double fx = 554.3, depth = 0.30;
  auto track = [&](double x, double half) {
    std::vector<LidarSupportFrame> frames;
    for (int f = 0; f < 10; ++f) frames.push_back({x + 0.0005 * (f % 3 - 1), 370, depth, &band, &dy, half, 0.38, 0.4});
    return frames;
  };
  ASSERT_GT(o.track_max_lidar_offset, 0);
  ASSERT_TRUE(o.lidar_stem_depth);
  // Stems on the row line and 1 cm behind it: centred, at their own depths.
  const LidarCentre on = TrackLidarCentre(track(0.06, 0.011), 0, fx, o.lidar_surface_fraction);
  EXPECT_LT(on.offset, kCentredOffset);
  EXPECT_NEAR(on.dy_m, 0.0, kOwnDepthToleranceM);
  const LidarCentre behind = TrackLidarCentre(track(0.12, 0.011), 0, fx, o.lidar_surface_fraction);
  EXPECT_LT(behind.offset, kCentredOffset);
  EXPECT_NEAR(behind.dy_m, 0.01, kOwnDepthToleranceM);
  // A 2 cm leaf hanging 2 cm beside the stem at 0.06 m: within the support gap of that stem's
  // edge returns, but those lie at one side of it.
  EXPECT_LT(TrackLidarGap(track(0.08, 0.01), 0, fx), o.track_max_lidar_gap_m);
  EXPECT_GT(TrackLidarCentre(track(0.08, 0.01), 0, fx, o.lidar_surface_fraction).offset, o.track_max_lidar_offset);
  // Nothing near it, or no scan: no support.
  EXPECT_TRUE(std::isinf(TrackLidarCentre(track(0.03, 0.008), 0, fx, o.lidar_surface_fraction).offset));
  const LidarCentre none = TrackLidarCentre({{0.06, 370, depth, nullptr, nullptr, 0.011, 0.38, 0.4}}, 0, fx, o.lidar_surface_fraction);
  EXPECT_TRUE(std::isinf(none.offset));
  EXPECT_TRUE(std::isnan(none.dy_m));
}

TEST(StemWidthForeground, LeanOfTheStemIsItsSlopeInTheImage) {
  constexpr double kLeanTolerance = 0.01;  // du/dv
  for (const double lean : {0.0, 0.08, -0.2}) {
    cv::Mat img = ClutteredWindow();
    for (int r = 0; r < 480; ++r) {
      const double left = 96 - 20 + lean * (r - 240);
      for (int c = static_cast<int>(std::ceil(left)); c < left + 40; ++c) img.at<uchar>(r, c) = StemShade((c + 0.5 - left) / 40);
    }
    StemWidthOptions o;
    cv::Mat hull;
    const auto found = DetectStems(img, o, &hull);
    ASSERT_EQ(found.size(), 1u) << lean;
    EXPECT_NEAR(found[0].lean, lean, kLeanTolerance);
  }
}

TEST(StemWidthTracks, NeighbourStemsBothKeptPieceAndLeafBesideDropped) {
  StemWidthOptions o;
  ASSERT_GT(o.distinct_spacing_m, 0);  // on by default with the frame-ratio condition (round 7)
  const double centred = 0.5 * o.distinct_lidar_offset, off = 2 * o.distinct_lidar_offset;
  const double between = 0.5 * (o.distinct_spacing_m + o.min_spacing_m);  // read nearer than min_spacing
  auto keep = [&](const std::vector<SpacedStem>& s) {
    std::vector<size_t> k = KeepSpacedStems(s, o.min_spacing_m, o.distinct_spacing_m, o.distinct_lidar_offset,
                                             o.distinct_min_frame_ratio);
    std::sort(k.begin(), k.end());
    return k;
  };
  // Two stems of the row, each centred on its own returns: both, though nearer than min_spacing.
  EXPECT_EQ(keep({{1.0, 18, centred}, {1.0 + between, 12, centred}}), (std::vector<size_t>{0, 1}));
  // A second piece of one stem (too near) or a leaf beside it (not centred): the fewer frames go.
  EXPECT_EQ(keep({{1.0, 18, centred}, {1.0 + 0.5 * o.distinct_spacing_m, 12, centred}}), (std::vector<size_t>{0}));
  EXPECT_EQ(keep({{1.0, 18, centred}, {1.0 + between, 12, off}}), (std::vector<size_t>{0}));
  // Rank by frames alone (round 7): a centred short piece does not beat a whole stem that is not.
  EXPECT_EQ(keep({{1.0, 16, off}, {1.0 + between, 3, centred}}), (std::vector<size_t>{0}));
  // Off (distinct_spacing 0): the old rule, by frames only.
  EXPECT_EQ(KeepSpacedStems({{1.0, 15, centred}, {1.0 + between, 17, off}}, o.min_spacing_m, 0, o.distinct_lidar_offset,
                            o.distinct_min_frame_ratio),
            (std::vector<size_t>{1}));
}

TEST(StemWidthTracks, NeighbourStemsNeedComparableFrameCounts) {
  StemWidthOptions o;
  ASSERT_GT(o.distinct_spacing_m, 0);  // the defaults, as the stage runs them
  ASSERT_GT(o.distinct_min_frame_ratio, 0);
  const double centred = 0.5 * o.distinct_lidar_offset;
  const double between = 0.5 * (o.distinct_spacing_m + o.min_spacing_m);
  const int whole = 18;
  const int piece = static_cast<int>(std::floor(0.5 * o.distinct_min_frame_ratio * whole));  // under the ratio
  const int peer = static_cast<int>(std::ceil(o.distinct_min_frame_ratio * whole));          // at the ratio
  auto keep = [&](const std::vector<SpacedStem>& s, double ratio) {
    std::vector<size_t> k = KeepSpacedStems(s, o.min_spacing_m, o.distinct_spacing_m, o.distinct_lidar_offset, ratio);
    std::sort(k.begin(), k.end());
    return k;
  };
  // Both centred, far enough apart: a short piece beside a whole stem goes (round 6's fresh P605).
  EXPECT_EQ(keep({{1.0, whole, centred}, {1.0 + between, piece, centred}}, o.distinct_min_frame_ratio),
            (std::vector<size_t>{0}));
  // Comparable frame counts: both stay.
  EXPECT_EQ(keep({{1.0, whole, centred}, {1.0 + between, peer, centred}}, o.distinct_min_frame_ratio),
            (std::vector<size_t>{0, 1}));
  // Ratio 0: round 6's condition (centring and spacing only) keeps the piece too.
  EXPECT_EQ(keep({{1.0, whole, centred}, {1.0 + between, piece, centred}}, 0), (std::vector<size_t>{0, 1}));
}

}  // namespace
}  // namespace phenopod
