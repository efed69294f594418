#pragma once
// Stem width from a row robot's side camera (issue #10, paper 001): `phenotype stem-width
// --scan SCAN --out WORK` for `stem_video` scans, writing WORK/phenotype/stem_width/frames.csv,
// stems.csv and plot_stem_width.csv (FORMATS.md), and `phenotype stem-width-evaluate`.
// docs/stem-width.md describes the method, its options and the departures from the paper.

#include <filesystem>
#include <string>
#include <vector>

#include "phenopod/core/config.h"
#include "phenopod/core/json_io.h"

namespace phenopod {

struct StemWidthOptions {
  static constexpr const char* kSection = "phenotype.stem_width";

  std::string camera = "side";      // the rig camera that filmed the row
  // The fixed window at the frame's left (paper 3.1). Height 0 = to the bottom of the frame.
  int window_x = 0, window_y = 0, window_width = 192, window_height = 0;
  // Foreground (paper 3.1): Canny, dilate, erode, invert; tuned per crop.
  double canny_low = 40, canny_high = 120;
  // Edges of colour as well as of grey (not in the paper): Canny (the same thresholds) also on
  // weight x (G - R) + 128 at half resolution, and the mask cut along those edges. Leaves are
  // greener than the stems' sheaths; where one of the stem's grey crosses or touches it, the
  // grey edges leave the two joined (most of the stems the tuning plots never detected). Off:
  // with 2, tuning plots found 526 -> 542 of 548 visible stems and the LIDAR plot means were no
  // better (rms error 0.253 -> 0.252 mm), the flow means worse (worst 95.82 -> 95.45 %, the
  // short pass 97.98 -> 96.45 %, under its test's 97.5); docs/stem-width.md, round 8. 0 = off.
  double canny_green_red = 0;
  // The paper dilates by 25x3 and erodes by 15x15. The dilation erases every stem narrower than
  // itself in pixels (25 px: 13.5 mm at 30 cm; the 21 px of the round before still lost the
  // 9-11 mm stems, and the plot means read up to 7 % high by selection), so 15 x 3 and 9 x 9:
  // the same 6 px difference (correct.morphology adds it back), stems down to ~8 mm kept. The
  // smaller erosion also widens less: the square's dilation of the white interior takes the
  // widest of its rows along a leaning or rippled edge (pixel widths +0.9 % with 21/15, -0.3 %
  // with 15/9 against the true row depth). 17/11 and 13/7 measured worse (docs/stem-width.md).
  // Chosen on simulated tuning seeds 201-206.
  int dilate_width = 15, dilate_height = 3;
  int erode_size = 9;
  int min_area_px = 3000;                     // component size (over the whole window height)
  int bands = 3;                              // components are found per horizontal band
  // Cut the inverted mask along the raw Canny edges (dilated by cut_edges_px) before labelling:
  // the 15x15 erosion erases near-horizontal edges, so a leaf crossing a stem joins the two
  // smooth regions; cut, the stem's pieces stand alone. 0 = off (the paper).
  int cut_edges_px = 3;
  double min_solidity = 0.9;                  // component area / convex hull area
  double min_eccentricity = 0.8;
  // Orientation from vertical: the paper's 40 lets leaves hanging at 50-55 deg from horizontal
  // through as stems (3 of the 4 false stems on tuning plot 203); stems lean a few degrees.
  // 20 and 28 measured the same on the tuning plots; 28 keeps the most margin for leaning stems.
  double max_tilt_deg = 28;
  int lines = 8;                              // N horizontal lines
  int min_lines = 2;                          // a detection needs this many lines across it
  // The median of a detection's line widths instead of the paper's mean: a line through the
  // slanted end of a piece that a crossing leaf cut off reads a fraction of the stem.
  bool lines_median = true;
  // Corrections the paper does not make (docs/stem-width.md says why and how much).
  bool correct_morphology = true;   // add back the (dilate_width - erode_size) px the morphology eats
  bool correct_view_angle = true;   // silhouettes off the optical axis look 1/cos wider
  bool correct_surface_depth = true;  // LIDAR hits the stem surface, not its axis
  // Farnebäck flow, computed on the window scaled by flow_scale.
  double flow_scale = 0.5;
  double flow_pyr_scale = 0.5;
  int flow_levels = 2, flow_winsize = 15, flow_iterations = 2, flow_poly_n = 5;
  double flow_poly_sigma = 1.2;
  int flow_margin_px = 24;           // flow over the candidates' columns plus this margin (0 = window)
  bool flow_full_frame = false;
  // Per-frame Farnebäck is computed where something uses it: flow_from_track off or
  // frame_flow_check on. Otherwise frames.csv's flow_vx_px / width_flow_mm are the track's; this
  // forces the per-frame medians into frames.csv instead (the benchmark's "with Farneback" run).
  bool flow_per_frame = false;      // flow on the whole frame (the benchmark's baseline), not the window
  // A stem's pixel velocity from the slope of its tracked centroid over all its frames instead of
  // each frame's Farnebäck median (which the slow background drags ~10 % low on smooth stems).
  bool flow_from_track = true;
  double min_flow_px = 0.5;          // px/frame; slower is no usable motion
  // LIDAR row-line fit (paper 3.2.2).
  double lidar_min_range_m = 0.25;   // nearer returns are leaves
  double lidar_min_lateral_m = 0.1, lidar_max_lateral_m = 0.6;  // the camera-side row's band
  double lidar_half_length_m = 1.5;  // along the row, ahead and behind
  int lidar_min_points = 15;
  double lidar_huber_m = 0.02;       // Huber scale of the robust fit
  // Where the fitted row line lies in front of the stems' axes, as a fraction of their radius:
  // beams spread evenly across a round stem hit it on average pi/4 of the radius in front of
  // its axis (the mean of sqrt(1 - p^2) over the impact parameter p in [-1, 1]), not at its
  // nearest point. correct.surface_depth adds this much of the half width to the LIDAR depth.
  double lidar_surface_fraction = 0.785398;
  // Sensor coverage: a frame further than this from a reading has no sensor data.
  double encoder_max_gap_s = 0.45;
  double lidar_max_gap_s = 0.08;
  // Depth from flow and from LIDAR must agree within this fraction, else the detection is a stem
  // of another row (or a flow failure).
  double max_depth_disagreement = 0.5;
  // That check per detection, from its own Farnebäck flow; off by default with flow_from_track,
  // where the track's slope makes it (per-frame flow reads wide smooth stems at half their motion).
  bool frame_flow_check = false;
  // Tracking.
  // The same check on a whole track, whose motion (its centre's Theil-Sen slope) gives depth to
  // a few per cent (encoder noise and slip, the stem's offset from the row line).
  double track_max_depth_disagreement = 0.25;
  double track_gate_px = 14;
  int track_max_missed = 6;
  // Tracks of one stem broken by a long occlusion are merged when their positions along the row
  // are this close and they never share a frame (stems of a row stand >= 3 cm apart).
  double track_merge_m = 0.012;
  // Stems of a row stand >= 3 cm apart (the simulator's min_plant_gap_m; closer ones merge in any
  // side view): of two stems nearer than this along the row, the one seen in fewer frames is a
  // second piece of the other or a stem-like leaf beside it. Below 3 cm by the position error.
  double min_spacing_m = 0.025;
  // Two stems of the row 3-3.5 cm apart read 2-2.5 cm apart often enough that the rule above
  // dropped 7 of the 25 visible stems the 12 tuning plots missed (each seen whole, 8-18 frames).
  // Of two stems nearer than min_spacing_m, both are kept when they are at least this far apart
  // and each is centred on its own LIDAR returns (its centring offset, track.max_lidar_offset's
  // measure, at most track.distinct_lidar_offset): two pieces of one stem or a stem-like leaf
  // beside one is not; and only with comparable frame counts (track.distinct_min_frame_ratio).
  // 0 = off (the rule above alone). Round 6 (without the ratio, centred tracks ranked first) let
  // 2-3 frame pieces in out of sample and stayed off; round 7 with the ratio, ranked by frames:
  // tuning found 523 -> 526 of 548, no double, held-out unchanged (docs/stem-width.md, round 7).
  double distinct_spacing_m = 0.02;
  // Real stems' median offset 0.10; pieces and leaves beside stems 0.23-0.63 on the tuning plots.
  // (Round 6 also ranked centred tracks before frames; out of sample that lost a 16-frame stem
  // to a 3-frame piece, so round 7 ranks by frames alone.)
  double distinct_lidar_offset = 0.2;
  // And only when the two were seen in comparable numbers of frames: the fewer at least this
  // fraction of the more. Round 6's out-of-sample pieces had 2-3 frames beside 16-18.
  double distinct_min_frame_ratio = 0.5;
  double track_max_width_change = 0;  // fraction of the track's median pixel width; 0 = off (measured: no gain)
  // Frames a track needs to be a stem. 2: five of the eight visible stems the tuning plots still
  // missed with 3 were seen whole in only 1-2 frames (leaves across them the rest of the way);
  // 2 found 4 of them and added no false or double stem there (track.min_spacing_m drops 2-frame
  // pieces beside a stem). A 2-frame stem has a LIDAR width but no flow width (the track's
  // Theil-Sen V_X needs 3 frames).
  int min_track_frames = 2;
  // LIDAR support (not in the paper): a stem of the row is seen by the LIDAR too, at its own
  // place along the row; a leaf hanging at the row's depth (a stem-like leaf, a row leaf) is
  // not (the LIDAR plane, 0.2 m below the camera, sees stems only), so no row return lies
  // where its track says it is. A track whose median distance, over its frames, from its
  // position (carried down to the LIDAR's height along the stem's own lean in the image) to the
  // nearest LIDAR return on the row line is more than this is dropped. 0 = off. On the tuning
  // plots 201-206: 9 of the 10 false stems lay 10-99 mm from any row return, real stems'
  // median 0.8 mm (98 % under 11 mm without the lean term).
  double track_max_lidar_gap_m = 0.012;
  // Stems stand nearly upright; leaves that look like stems hang at 2-15 deg from vertical. A
  // track's lean (the median over its frames of its component's du/dv, far steadier than one
  // frame's tilt, which components.max_tilt_deg gates) above this is a leaf. Tuning plots
  // 201-206: real stems' |lean| at most 0.123 (98 % under 0.097), 7 of the 10 false stems
  // 0.138-0.32. 0 = off.
  double track_max_lean = 0.13;
  // LIDAR centring (not in the paper): a stem's own returns span it evenly, so their mean along
  // the row, among those within its half width of its track's position, lies at that position;
  // a leaf hanging beside a stem (within track.max_lidar_gap_m of the stem's edge returns)
  // catches only the neighbour's edge, off to one side, or none. A track whose median offset
  // (|mean - position| / half width; +inf for a frame without returns) is above this is
  // dropped. 0 = off.
  double track_max_lidar_offset = 0.7;
  // A stem's LIDAR width at its own depth: the row line's plus the median lateral offset of its
  // own returns from the line (the same near-surface offset the row line has, so the
  // surface term stays). Stems stand 8 mm (sd) off the row line, ~2.7 % of the depth each.
  bool lidar_stem_depth = true;
  double lidar_band_m = 0.03;           // row returns: within this of the fitted row line
  // debug.tracks: a stem's LIDAR extent (its run of row returns along the row, debug_stems.csv),
  // read in the scans that see it within this of abreast (the 1 cm range noise moves returns
  // along the row by its sine). Diagnosis only: as a per-stem width check it flagged wide stems
  // beside a neighbour (their runs merge) more than partly hidden ones (round 8).
  double lidar_extent_abreast_m = 0.05;
  double lidar_extent_gap_m = 0.005;    // a stem's returns lie closer (beam step ~1.7 mm at 0.38 m)
  double camera_above_lidar_m = 0.2;    // heights (the simulated rig: 0.45 and 0.25 m)
  double camera_ahead_of_lidar_m = 0;   // along the row (the simulated rig: the same x)
  bool lidar_gap_lean = true;           // carry the position down along the stem's lean in the image
  // Positions along the row from the encoder's travel scaled, frame by frame, by the tracked
  // stems' own motion (wheel slip moves encoder positions by centimetres).
  bool position_from_flow = true;
  double trim_fraction = 0.2;       // each end, for a stem's robust mean over its frames
  // A stem's widths are the trimmed means over this fraction of its frames whose line widths
  // agree best ((max - min) / median of the lines): a leaf in front only narrows a stem, and the
  // piece it leaves has a ragged line pattern (0: all frames, round 8; 0.5 measured in round 9).
  double width_smooth_fraction = 0.5;
  double histogram_bin_mm = 2;
  bool debug_tracks = false;        // debug_tracks.csv / debug_stems.csv for scripts/diagnose-stem-width
  bool debug_components = false;    // debug_components.csv: every sizeable component's fate per frame (same script)

  // The scans' row returns are kept (and each frame's support computed) for these.
  bool UsesLidarBand() const { return track_max_lidar_gap_m > 0 || track_max_lidar_offset > 0 || lidar_stem_depth; }

  void Declare(OptionSet& s);
  void Check() const { CheckDeclared(*this); }
};

struct StemWidthRequest {
  std::filesystem::path scan;
  std::filesystem::path work;
  StemWidthOptions options;
  std::vector<std::string> command_line;
  bool force = false;
};

// Runs the stage; the marker is WORK/phenotype/stem_width/stem_width.json.
void RunStemWidth(const StemWidthRequest& request);

struct StemWidthEvaluation {
  Json figures;
  // Per reported stem (stems.csv order): the ground-truth stem (1-based, 0 = none), its class
  // ("match", "double", "false") and its position mapped onto the world, for diagnosis.
  std::vector<int> found_gt;
  std::vector<std::string> found_class;
  std::vector<double> found_world_x;
};
// Compares WORK/phenotype/stem_width/ with <scan>/gt/ (stems.csv, stem_width.json, distance.csv).
StemWidthEvaluation EvaluateStemWidth(const std::filesystem::path& gt_dir, const std::filesystem::path& work);

// `phenotype stem-width` and `phenotype stem-width-evaluate`: the main() of each, so
// phenotype/src/main.cc only dispatches.
int StemWidthMain(int argc, char** argv);
int StemWidthEvaluateMain(int argc, char** argv);

}  // namespace phenopod
