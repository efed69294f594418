// `reconstruct`: thin command line over the reconstruct library.
#include <iostream>

#include "phenopod/core/cli.h"
#include "phenopod/core/logging.h"
#include "phenopod/reconstruct/evaluate.h"
#include "phenopod/reconstruct/reconstruct.h"

int main(int argc, char** argv) {
  using namespace phenopod;
  return RunTool("reconstruct", [&](CLI::App& app) {
    app.description("Scan folder -> metric plant point cloud in WORK/reconstruct/ (FORMATS.md).");
    CommonOptions common;
    ReconstructRequest request;
    std::string scan, work;
    app.add_option("--scan", scan, "scan folder (with scan.json), or the scan.json itself");
    app.add_option("--out", work, "work folder; the stage writes WORK/reconstruct/");
    AddCommonOptions(app, common);
    app.footer(ConfigFooter<ReconstructOptions>());

    std::vector<std::string> validate_scans;
    CLI::App* validate = app.add_subcommand("validate", "check scan folders against FORMATS.md and print a summary of each");
    validate->add_option("scans", validate_scans, "scan folders or scan.json files")->required();

    std::string eval_work, eval_gt;
    CLI::App* evaluate = app.add_subcommand("evaluate", "accuracy and completeness of WORK/reconstruct against SCAN/gt (ETH3D-style)");
    evaluate->add_option("--in", eval_work, "work folder with a completed reconstruct stage")->required();
    evaluate->add_option("--gt", eval_gt, "the scan's gt/ folder")->required();

    CLI::App* sgbm = app.add_subcommand("sgbm-baseline", "benchmark baseline: OpenCV StereoSGBM on the centre camera pair of each pod height, into WORK/reconstruct");
    std::string sgbm_scan, sgbm_work;
    sgbm->fallthrough();  // --set, --config, --force and --log-level after the subcommand too
    sgbm->add_option("--scan", sgbm_scan, "pod scan folder")->required();
    sgbm->add_option("--out", sgbm_work, "work folder")->required();

    app.parse(argc, argv);
    SetupLogging("reconstruct", ParseLogLevel(common.log_level));
    if (validate->parsed()) {
      for (const auto& s : validate_scans) std::cout << DescribeScan(LoadScan(s)) << "\n";
      return 0;
    }
    if (evaluate->parsed()) {
      std::cout << EvaluateReconstruction(eval_work, eval_gt).dump(2) << "\n";
      return 0;
    }
    request.scan = sgbm->parsed() ? sgbm_scan : scan;
    request.work = sgbm->parsed() ? sgbm_work : work;
    request.options = LoadOptions<ReconstructOptions>(common.config_file, common.sets);
    request.command_line = CommandLine(argc, argv);
    request.force = common.force;
    if (sgbm->parsed()) RunSgbmBaseline(request);
    else RunReconstruct(request);
    return 0;
  });
}
