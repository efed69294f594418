// `simulate`: thin command line over the simulator library.
#include <cstdio>

#include "phenopod/core/cli.h"
#include "phenopod/core/logging.h"
#include "phenopod/simulate/options.h"
#include "phenopod/simulate/rgbd.h"
#include "phenopod/simulate/scan_writer.h"
#include "phenopod/simulate/tof.h"
#include "phenopod/simulate/stem_video.h"

namespace {

using namespace phenopod;
using namespace phenopod::sim;

void Print(const SimulatedScanSummary& s) {
  std::printf("%s: %d images, %d gt points, plant height %.3f m, %d phytomers, rendered in %.1f s\n",
              s.folder.string().c_str(), s.images, s.gt_points, s.plant_height_m, s.phytomers, s.render_seconds);
}

struct ScanFlags {
  uint64_t seed = 1;
  std::string preset;
  std::string out;
  ScanIdentity identity;
};

void AddScanFlags(CLI::App& app, ScanFlags& f, const std::string& default_preset) {
  f.preset = default_preset;
  app.add_option("--seed", f.seed, "plant and scene seed; the same seed gives the same bytes")->capture_default_str();
  app.add_option("--preset", f.preset, "parameter preset: field or greenhouse (configs/*.yaml)")->capture_default_str();
  app.add_option("--out", f.out, "output folder (a scan folder, or a campaign folder)")->required();
  app.add_option("--plot", f.identity.plot, "plot id written into scan.json")->capture_default_str();
  app.add_option("--date", f.identity.date, "acquisition date YYYY-MM-DD written into scan.json")->capture_default_str();
}

}  // namespace

int main(int argc, char** argv) {
  return RunTool("simulate", [&](CLI::App& app) {
    app.description("Synthetic scans with ground truth, in FORMATS.md's scan-folder layout.");
    app.require_subcommand(1);
    CommonOptions common;
    AddCommonOptions(app, common);
    app.footer(ConfigFooter<SimulateOptions>());

    ScanFlags pod_flags, turntable_flags, campaign_flags;
    int heights = 3, campaign_heights = 3, plots = 2, plants = 2;
    std::string campaign_kind = "pod";
    CLI::App* pod = app.add_subcommand("pod", "a field sensor-pod scan (10 cameras per arm height)");
    AddScanFlags(*pod, pod_flags, "field");
    pod->add_option("--heights", heights, "number of arm heights, 10 cm apart")->capture_default_str();
    CLI::App* turntable = app.add_subcommand("turntable", "a greenhouse turntable RGB-D scan");
    AddScanFlags(*turntable, turntable_flags, "greenhouse");
    CLI::App* campaign = app.add_subcommand("campaign", "K plots x P plants, each its own scan folder");
    AddScanFlags(*campaign, campaign_flags, "field");
    campaign->add_option("--kind", campaign_kind, "pod or turntable")->check(CLI::IsMember({"pod", "turntable"}))->capture_default_str();
    campaign->add_option("--plots", plots, "plots")->check(CLI::PositiveNumber)->capture_default_str();
    campaign->add_option("--plants", plants, "plants per plot")->check(CLI::PositiveNumber)->capture_default_str();
    campaign->add_option("--heights", campaign_heights, "arm heights of each pod scan")->capture_default_str();

    ScanFlags tof_flags;
    std::string tof_crop = "broccoli";
    CLI::App* tof = app.add_subcommand("tof", "a ToF row pass over broccoli or green bean under weeds (simulate.tof.*)");
    AddScanFlags(*tof, tof_flags, "field");
    tof->add_option("--crop", tof_crop, "broccoli or greenbean")->capture_default_str();
    tof->footer(ToolFooter("simulate", OptionsHelp<TofSimOptions>()));

    ScanFlags rgbd_flags;
    RgbdOptions rgbd_options;
    CLI::App* rgbd = app.add_subcommand("rgbd", "greenhouse paprika RGB-D frames with per-leaf ground truth (docs/leaves.md)");
    rgbd->add_option("--seed", rgbd_flags.seed, "scene seed; the same seed gives the same bytes")->capture_default_str();
    rgbd->add_option("--out", rgbd_flags.out, "output scan folder")->required();
    rgbd->add_option("--plot", rgbd_flags.identity.plot, "plot id written into scan.json")->capture_default_str();
    rgbd->add_option("--frames", rgbd_options.frames, "frames, each a new arrangement of plants")->check(CLI::PositiveNumber)->capture_default_str();
    StemVideoParams video;
    uint64_t video_seed = 1;
    std::string video_out, video_plot = "SIM", video_date = "2026-07-15";
    CLI::App* stem_video = app.add_subcommand("stem-video", "a row robot's side-camera video, encoder and LIDAR pass along one plot");
    stem_video->add_option("--out", video_out, "output scan folder")->required();
    stem_video->add_option("--seed", video_seed, "scene seed; the same seed gives the same bytes")->capture_default_str();
    stem_video->add_option("--plot", video_plot, "plot id written into scan.json")->capture_default_str();
    stem_video->add_option("--date", video_date, "acquisition date written into scan.json")->capture_default_str();
    stem_video->add_option("--length-m", video.plot_length_m, "plot length (the paper's plots are 3 m)")->capture_default_str();
    stem_video->add_option("--width-mean-mm", video.width_mean_m, "plot mean stem width")->transform([](std::string s) { return std::to_string(std::stod(s) / 1000); });
    stem_video->add_option("--encoder-slip", video.encoder_slip_bias, "mean wheel slip (fraction)")->capture_default_str();
    stem_video->add_option("--encoder-noise", video.encoder_noise, "encoder noise per reading (fraction)")->capture_default_str();
    stem_video->add_option("--front-leaves-per-m", video.front_leaves_per_m, "leaves crossing in front of the row")->capture_default_str();

    app.parse(argc, argv);
    SetupLogging("simulate", ParseLogLevel(common.log_level));

    auto options_for = [&](const ScanFlags& f) { return LoadSimulateOptions(f.preset, common.config_file, common.sets); };
    auto identity_for = [](ScanFlags f, const std::string& kind) {
      f.identity.preset = f.preset;
      f.identity.scan_id = f.identity.plot + "-" + kind + "-s" + std::to_string(f.seed);
      return f.identity;
    };
    if (stem_video->parsed()) {
      const std::string id = video_plot + "-stem_video-s" + std::to_string(video_seed);
      const auto s = WriteStemVideoScan(video, video_seed, id, video_plot, video_date, video_out, common.force);
      std::printf("%s: %d frames, %d stems (%d visible), plot mean width %.2f mm, rendered in %.1f s\n",
                  s.folder.string().c_str(), s.frames, s.stems, s.visible_stems, s.plot_mean_width_mm, s.render_seconds);
    } else if (pod->parsed()) {
      Print(WritePodScan(options_for(pod_flags), pod_flags.seed, heights, identity_for(pod_flags, "pod"),
                         pod_flags.out, common.force));
    } else if (turntable->parsed()) {
      Print(WriteTurntableScan(options_for(turntable_flags), turntable_flags.seed,
                               identity_for(turntable_flags, "turntable"), turntable_flags.out, common.force));
    } else if (tof->parsed()) {
      const TofCrop crop = ParseTofCrop(tof_crop);
      ScanIdentity id = identity_for(tof_flags, std::string("tof-") + TofCropName(crop));
      Print(WriteTofScan(LoadTofSimOptions(common.config_file, common.sets), crop, tof_flags.seed, id, tof_flags.out, common.force));
    } else if (rgbd->parsed()) {
      Print(WriteRgbdScan(rgbd_options, rgbd_flags.seed, identity_for(rgbd_flags, "rgbd"), rgbd_flags.out, common.force));
    } else if (campaign->parsed()) {
      const SimulateOptions options = options_for(campaign_flags);
      for (int k = 1; k <= plots; ++k) {
        for (int p = 1; p <= plants; ++p) {
          char plot[64];
          std::snprintf(plot, sizeof plot, "%s%03d", campaign_flags.identity.plot.c_str(), k);
          ScanIdentity id = campaign_flags.identity;
          id.plot = plot;
          id.plant = std::to_string(p);
          id.preset = campaign_flags.preset;
          id.scan_id = id.plot + "-p" + (p < 10 ? "0" : "") + std::to_string(p) + "-" + id.date;
          const uint64_t seed = CampaignSeed(campaign_flags.seed, k, p);
          const auto folder = std::filesystem::path(campaign_flags.out) / id.scan_id;
          Print(campaign_kind == "pod" ? WritePodScan(options, seed, campaign_heights, id, folder, common.force)
                                       : WriteTurntableScan(options, seed, id, folder, common.force));
        }
      }
    }
    return 0;
  });
}
