// `phenotype`: thin command line over the phenotype library.
#include <iostream>

#include "phenopod/core/cli.h"
#include "phenopod/phenotype/evaluate.h"
#include "phenopod/phenotype/phenotype.h"
#include "phenopod/phenotype/stem_width.h"

#include <cstring>

int main(int argc, char** argv) {
  using namespace phenopod;
  // Stem width from video is its own command (issue #10), dispatched before the stage's parser.
  if (argc > 1 && std::strcmp(argv[1], "stem-width") == 0) return StemWidthMain(argc - 1, argv + 1);
  if (argc > 1 && std::strcmp(argv[1], "stem-width-evaluate") == 0)
    return StemWidthEvaluateMain(argc - 1, argv + 1);
  std::string eval_work, eval_gt, gt_folder, gt_work;
  double gate = 0.03;
  GtLabelsOptions gt_options;
  auto subcommands = [&](CLI::App& app, const CommonOptions& common) -> SubcommandRunner {
    CLI::App* evaluate = app.add_subcommand("evaluate", "WORK/phenotype against SCAN/gt/plant.json: node matching, trait errors (JSON on stdout)");
    evaluate->add_option("--in", eval_work, "work folder with a completed phenotype stage")->required();
    evaluate->add_option("--gt", eval_gt, "the scan's gt/ folder")->required();
    evaluate->add_option("--gate-m", gate, "largest node height difference a match may have")->capture_default_str();

    // Development helper (docs/phenotype.md): a segment stage made of ground-truth labels.
    CLI::App* from_gt = app.add_subcommand("labels-from-gt", "write WORK/segment/labels.ply from SCAN/gt/points.ply (development and evaluation only)");
    from_gt->add_option("--gt", gt_folder, "the scan's gt/ folder")->required();
    from_gt->add_option("--out", gt_work, "work folder; writes WORK/segment/")->required();
    from_gt->add_option("--noise-m", gt_options.noise_m, "Gaussian position noise, sd in metres")->capture_default_str();
    from_gt->add_option("--flip-fraction", gt_options.flip_fraction, "fraction of stem/leaf labels swapped")->capture_default_str();
    from_gt->add_option("--drop-fraction", gt_options.drop_fraction, "fraction of points removed")->capture_default_str();
    from_gt->add_option("--seed", gt_options.seed, "seed of the noise")->capture_default_str();

    return [&, evaluate, from_gt]() -> std::optional<int> {
      if (evaluate->parsed()) {
        std::cout << EvaluatePhenotype(eval_work, eval_gt, gate).dump(2) << "\n";
        return 0;
      }
      if (from_gt->parsed()) {
        WriteLabelsFromGt(gt_folder, gt_work, gt_options, CommandLine(argc, argv), common.force);
        return 0;
      }
      return std::nullopt;
    };
  };
  return RunWorkStage<PhenotypeOptions, PhenotypeRequest>(
      "phenotype", "WORK/segment/labels.ply -> phytomers, traits and tables in WORK/phenotype/ (FORMATS.md).",
      argc, argv, RunPhenotype, subcommands);
}
