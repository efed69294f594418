// The command lines of `segment crop`, `segment crop-evaluate` and `segment crop-bench`.
#include <chrono>
#include <cmath>
#include <ctime>
#include <cstdio>
#include <opencv2/core.hpp>

#include "phenopod/core/cli.h"
#include "phenopod/core/error.h"
#include "phenopod/segment/crop_stage.h"

namespace phenopod::crop {
namespace fs = std::filesystem;

namespace {

// Same frames through our pipeline and through the PCL kd-tree baseline, one thread.
int Bench(const fs::path& work, const std::string& crop_arg, int repeat, bool baseline, const CropOptions& o) {
  cv::setNumThreads(1);
  const Scan scan = LoadScan(ScanOfWork(work));
  Crop crop;
  if (!ParseCrop(crop_arg.empty() ? scan.crop : crop_arg, &crop))
    throw UsageError("--crop '" + crop_arg + "': must be one of broccoli|greenbean");
  std::vector<Frame> frames;
  std::vector<Eigen::Matrix4d> poses;
  double read_ms = 0;
  for (size_t c = 0; c < scan.captures.size(); ++c) {
    timespec a, b;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &a);
    frames.push_back(ReadFrame(work / "reconstruct" / "frames" / (scan.captures[c].id + ".pcd"), o));
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &b);
    read_ms += (b.tv_sec - a.tv_sec) * 1e3 + (b.tv_nsec - a.tv_nsec) * 1e-6;
    poses.push_back(CapturePose(scan, c));
  }
  StepTimes sum[2];
  size_t differing_labels = 0, differing_nc = 0, pixels = 0;
  double max_curvature_diff = 0;
  for (int r = 0; r < repeat; ++r) {
    for (size_t k = 0; k < frames.size(); ++k) {
      FrameResult res[2];
      for (int b = 0; b < (baseline ? 2 : 1); ++b) {
        res[b] = ProcessFrame(frames[k], crop, poses[k], o, b == 1);
        StepTimes& s = sum[b];
        s.neighbours += res[b].times.neighbours;
        s.noise += res[b].times.noise;
        s.gradients += res[b].times.gradients;
        s.api += res[b].times.api;
        s.curvature += res[b].times.curvature;
        s.segment += res[b].times.segment;
        s.total += res[b].times.total;
      }
      if (r == 0 && baseline) {
        for (size_t i = 0; i < res[0].labels.size(); ++i) differing_labels += res[0].labels[i] != res[1].labels[i];
        pixels += res[0].labels.size();
        Features fa, fb;
        ComputeNeighbours(frames[k], o, &fa);
        ComputeNeighboursPcl(frames[k], o, &fb);
        for (size_t i = 0; i < fa.nc.size(); ++i) {
          differing_nc += fa.nc[i] != fb.nc[i];
          if (std::isfinite(fa.curvature[i]) && std::isfinite(fb.curvature[i]))
            max_curvature_diff = std::max(max_curvature_diff, static_cast<double>(std::abs(fa.curvature[i] - fb.curvature[i])));
          else if (std::isfinite(fa.curvature[i]) != std::isfinite(fb.curvature[i]))
            max_curvature_diff = 1;
        }
      }
    }
  }
  // The across-frame steps (crop_tracks.cc) on the whole pass, once per repeat.
  double track_ms = 0;
  {
    std::vector<FrameResult> results(frames.size());
    std::vector<Frame> kept = frames;
    for (size_t k = 0; k < frames.size(); ++k) {
      results[k] = ProcessFrame(frames[k], crop, poses[k], o);
      for (size_t i = 0; i < kept[k].size(); ++i) kept[k].valid[i] = results[k].labels[i] != 0;
    }
    PinholeIntrinsics intr{results[0].focal_px, results[0].focal_px, o.frame_width / 2.0, o.frame_height / 2.0};
    if (scan.rig && scan.rig->cameras.size() == 1 && scan.rig->cameras[0].params && scan.rig->cameras[0].params->size() == 4) {
      const auto& p = *scan.rig->cameras[0].params;
      intr = {p[0], p[1], p[2], p[3]};
    }
    for (int r = 0; r < repeat; ++r) {
      std::vector<FrameResult> copy = results;
      std::vector<PassFrame> pass;
      for (size_t k = 0; k < frames.size(); ++k) pass.push_back({&kept[k], &copy[k], poses[k]});
      timespec a, b;
      clock_gettime(CLOCK_THREAD_CPUTIME_ID, &a);
      ConfirmAcrossFrames(pass, crop, intr, o);
      clock_gettime(CLOCK_THREAD_CPUTIME_ID, &b);
      track_ms += (b.tv_sec - a.tv_sec) * 1e3 + (b.tv_nsec - a.tv_nsec) * 1e-6;
    }
  }
  const double n = static_cast<double>(frames.size()) * repeat;
  track_ms /= n;
  std::printf("crop-bench %s: %zu frames x %d, one thread; thread CPU ms per frame (mean)\n", CropName(crop), frames.size(), repeat);
  std::printf("  %-34s %10s %10s\n", "step", "ours", "pcl-kdtree");
  auto row = [&](const char* name, double StepTimes::*f) { std::printf("  %-34s %10.3f %10.3f\n", name, sum[0].*f / n, sum[1].*f / n); };
  row("neighbours, N_C, curvature", &StepTimes::neighbours);
  row("further noise filter (3-D regions)", &StepTimes::noise);
  row("Sobel G_z, G_I", &StepTimes::gradients);
  row("API per column", &StepTimes::api);
  row("heights; delta where a rule needs it", &StepTimes::curvature);
  row("S1/S2 and crop steps", &StepTimes::segment);
  row("total (frame in memory)", &StepTimes::total);
  std::printf("  %-34s %10.3f\n", "across frames (ours, per frame)", track_ms);
  std::printf("  %-34s %10.3f\n", "PCD read + initial filter", read_ms / frames.size());
  const double fps0 = 1000.0 / (sum[0].total / n), fps1 = 1000.0 / (sum[1].total / n);
  const double fps_io = 1000.0 / (sum[0].total / n + read_ms / frames.size());
  const double fps_track = 1000.0 / (sum[0].total / n + track_ms);
  std::printf("  frames per second: ours %.0f (%.0f with the across-frame steps, %.0f with PCD reading), pcl-kdtree %.0f; speed-up %.1fx; paper 30.6-37.3 fps\n",
              fps0, fps_track, fps_io, fps1, fps0 / fps1);
  std::printf("  equal output: %zu of %zu labels differ, %zu N_C differ, max |delta| difference %.2g\n", differing_labels, pixels,
              differing_nc, max_curvature_diff);
  std::printf("RESULT fps_ours=%.1f fps_ours_with_tracks=%.1f fps_ours_with_io=%.1f fps_pcl=%.1f speedup=%.2f label_diff=%zu nc_diff=%zu\n", fps0,
              fps_track, fps_io, fps1, fps0 / fps1, differing_labels, differing_nc);
  return 0;
}

}  // namespace

int RunCropCommand(int argc, char** argv) {
  const std::string word = argc > 1 ? argv[1] : "";
  return RunTool("segment " + word, [&](CLI::App& app) {
    CommonOptions common;
    std::string work, crop, scan, gt, json_out;
    int repeat = 3;
    bool no_baseline = false;
    EvaluateRequest eval;
    app.add_option("--in", work, "work folder with a completed reconstruct (tof ingest)")->required();
    AddCommonOptions(app, common);
    app.footer(ToolFooter("segment", OptionsHelp<CropOptions>()));
    if (word == "crop") {
      app.description("ToF frames -> crop/weed labels per frame and crops.csv (WORK/segment/crop/).");
      app.add_option("--crop", crop, "broccoli or greenbean (default: the scan's crop)");
      app.add_option("--scan", scan, "scan folder or scan.json (default: the one reconstruct ingested)");
    } else if (word == "crop-evaluate") {
      app.description("The paper's measures against SCAN/gt, beside an Otsu-on-amplitude baseline.");
      app.add_option("--gt", gt, "the scan's gt/ folder")->required();
      app.add_option("--json", json_out, "also write the figures to this JSON file");
      app.add_option("--min-leaf-px", eval.min_leaf_px, "green-bean leaves with fewer visible pixels are not counted")->capture_default_str();
    } else {
      app.description("Frames per second of segment crop against the PCL kd-tree baseline, one thread.");
      app.add_option("--crop", crop, "broccoli or greenbean (default: the scan's crop)");
      app.add_option("--repeat", repeat, "passes over the frames")->check(CLI::PositiveNumber)->capture_default_str();
      app.add_flag("--no-baseline", no_baseline, "ours only, without the PCL kd-tree baseline (for profiling)");
    }
    app.parse(argc - 1, argv + 1);
    SetupLogging("segment", ParseLogLevel(common.log_level));
    const CropOptions options = LoadCropOptions(common.config_file, common.sets);
    if (word == "crop") {
      CropRequest q;
      q.work = work;
      q.crop = crop;
      q.scan = scan;
      q.options = options;
      q.command_line = CommandLine(argc, argv);
      q.force = common.force;
      RunCropStage(q);
    } else if (word == "crop-evaluate") {
      eval.work = work;
      eval.gt = gt;
      eval.json_out = json_out;
      EvaluateCrop(eval, options);
    } else {
      return Bench(work, crop, repeat, !no_baseline, options);
    }
    return 0;
  });
}

}  // namespace phenopod::crop
