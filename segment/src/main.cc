// `segment`: thin command line over the segment library.
#include <iostream>

#include "phenopod/core/cli.h"
#include "phenopod/core/logging.h"
#include "phenopod/core/stage.h"
#include "phenopod/segment/crop.h"
#include "phenopod/segment/evaluate.h"
#include "phenopod/segment/leaves.h"
#include "phenopod/segment/segment.h"
#include "phenopod/segment/train.h"

int main(int argc, char** argv) {
  using namespace phenopod;
  // `segment crop|crop-evaluate|crop-bench ...`: ToF crop/weed recognition (issue #8).
  if (argc > 1 && (std::string(argv[1]) == "crop" || std::string(argv[1]) == "crop-evaluate" ||
                   std::string(argv[1]) == "crop-bench"))
    return crop::RunCropCommand(argc, argv);
  // `segment leaves|leaves-evaluate ...`: individual leaves in RGB-D frames (issue #9).
  if (argc > 1 && std::string(argv[1]) == "leaves") return LeavesMain(argc - 1, argv + 1);
  if (argc > 1 && std::string(argv[1]) == "leaves-evaluate") return LeavesEvaluateMain(argc - 1, argv + 1);
  TrainOptions topt;
  std::vector<std::string> train_works, train_gts, train_labelled;
  std::string model_out, report_out, svg_out, eval_work, eval_gt;
  double eval_tol = 0.006;
  auto subcommands = [&](CLI::App& app, const CommonOptions& common) -> SubcommandRunner {
    CLI::App* train = app.add_subcommand("train", "train the stem/leaf SVM on labelled clouds (docs/segment.md)");
    train->add_option("--in", train_works, "work folder with a completed reconstruct stage (repeatable; pairs with --gt)");
    train->add_option("--gt", train_gts, "the scan's gt/ folder for the --in of the same position (repeatable)");
    train->add_option("--labelled", train_labelled, "a PLY with x y z and a label column (repeatable)");
    train->add_option("--model", model_out, "model file to write")->required();
    train->add_option("--report", report_out, "training report JSON to write");
    train->add_option("--svg", svg_out, "PR-curve plot to write");
    train->add_option("--samples-per-class", topt.samples_per_class, "stem and leaf samples per plant")->capture_default_str();
    train->add_option("--test-fraction", topt.test_fraction, "held-out fraction")->capture_default_str();
    train->add_option("--folds", topt.folds, "cross-validation folds")->capture_default_str();
    train->add_option("--gamma", topt.gammas, "RBF gamma grid")->capture_default_str();
    train->add_option("--cost", topt.costs, "C grid")->capture_default_str();
    train->add_option("--seed", topt.seed, "sampling seed")->capture_default_str();
    train->add_option("--gt-tolerance-m", topt.gt_tolerance_m, "label transfer tolerance from gt/points.ply")->capture_default_str();

    CLI::App* evaluate = app.add_subcommand("evaluate", "accuracy of WORK/segment against SCAN/gt (JSON on stdout)");
    evaluate->add_option("--in", eval_work, "work folder with a completed segment stage")->required();
    evaluate->add_option("--gt", eval_gt, "the scan's gt/ folder")->required();
    evaluate->add_option("--tolerance-m", eval_tol, "nearest-neighbour label transfer tolerance")->capture_default_str();

    return [&, train, evaluate]() -> std::optional<int> {
      if (evaluate->parsed()) {
        std::cout << EvaluateSegmentation(eval_work, eval_gt, eval_tol).dump(2) << "\n";
        return 0;
      }
      if (train->parsed()) {
        if (train_works.size() != train_gts.size())
          throw UsageError("segment train: each --in needs its --gt (" + std::to_string(train_works.size()) +
                           " --in, " + std::to_string(train_gts.size()) + " --gt)");
        TrainRequest req;
        for (size_t i = 0; i < train_works.size(); ++i) {
          RequireCompleteStage(train_works[i], "reconstruct");
          req.sources.push_back({std::filesystem::path(train_works[i]) / "reconstruct" / "cloud.ply", train_gts[i]});
        }
        for (const auto& l : train_labelled) req.sources.push_back({l, ""});
        req.segment = LoadOptions<SegmentOptions>(common.config_file, common.sets);
        req.train = topt;
        req.model_out = model_out;
        req.report_out = report_out;
        req.svg_out = svg_out;
        const Json report = RunTrain(req);
        std::cout << report["best"].dump() << " test " << report["test"]["accuracy"] << " PR-AUC "
                  << report["test"]["pr_auc"] << "\n";
        return 0;
      }
      return std::nullopt;
    };
  };
  return RunWorkStage<SegmentOptions, SegmentRequest>(
      "segment", "WORK/reconstruct/cloud.ply -> stem/leaf labels in WORK/segment/ (FORMATS.md).",
      argc, argv, RunSegment, subcommands);
}
