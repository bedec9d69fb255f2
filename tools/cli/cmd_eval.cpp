// tagvio eval: accuracy of a `tagvio run` output against a simulated (or any EuRoC) dataset's ground truth.
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "commands.hpp"
#include "plot.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/eval/evaluation.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/core/tag_map.hpp"

namespace tagvio::cli {
namespace {
namespace fs = std::filesystem;

struct EvalArgs {
  std::string gt, est, out, align = "none";
  std::vector<double> rpe = {0.5, 1.0, 2.0};
  bool no_plot = false;
};

// tools/<name> from the current folder or above the executable (build-*/tools/cli/tagvio)
int runEval(const EvalArgs& a) {
  const eval::Alignment al = eval::parseAlignment(a.align);
  const std::string out = a.out.empty() ? a.est + "/eval" : a.out;
  if (!fs::exists(a.gt + "/mav0/state_groundtruth_estimate0/data.csv"))
    throw InputError(a.gt, 0, "no ground truth (mav0/state_groundtruth_estimate0/data.csv)");
  const auto gt_world = eval::readEurocGroundTruth(a.gt);
  const auto est = readStatesCsv(a.est + "/states.csv");
  const TagMap map = loadTagMap(a.est + "/tags.yaml");
  std::vector<TagPose> gt_tags;
  if (fs::exists(a.gt + "/mav0/tags_groundtruth/data.csv")) gt_tags = eval::readTagsGroundTruth(a.gt);
  // the workspace frame is the reference tag's: move ground truth there with its true pose
  const TagPose* ref = nullptr;
  for (const auto& t : gt_tags)
    if (t.id == map.reference_tag) ref = &t;
  if (!ref)
    throw InputError(a.gt, 0, "reference tag " + std::to_string(map.reference_tag) +
                                  " of the estimate is not in mav0/tags_groundtruth/data.csv");
  const auto gt_ref = eval::toReferenceFrame(gt_world, ref->T);
  eval::Metrics m = eval::evaluate(est, gt_ref, al, a.rpe);
  if (m.n == 0) throw InputError(a.est, 0, "no estimate inside the ground truth's time span");
  const std::vector<TagPose> est_tags = eval::tagPoses(map);
  eval::evaluateTags(est_tags, gt_tags, map.reference_tag, m);

  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) throw InputError(out, 0, "cannot create the output folder: " + ec.message());
  eval::writeMetricsJson(m, out + "/metrics.json",
                         "\"alignment\": \"" + a.align + "\", \"reference_tag\": " + std::to_string(map.reference_tag));
  eval::writeErrorTable(m, gt_ref, out + "/errors.csv");
  eval::writeTagTables(m, out + "/tag_errors.csv", out + "/tag_pairs.csv");
  if (fs::exists(a.est + "/tags_over_time.csv") && !gt_tags.empty())
    eval::writeTagPairsOverTime(a.est + "/tags_over_time.csv", gt_tags, map.reference_tag,
                                out + "/tag_pairs_over_time.csv");
  std::cout << "accuracy of " << a.est << " against " << a.gt << " (reference tag " << map.reference_tag
            << ", alignment " << a.align << "):\n"
            << eval::formatMetrics(m);
  if (!a.no_plot)
    runPlotScript("plot_eval.py", {out, fs::exists(a.est + "/frames.csv") ? a.est + "/frames.csv" : ""});
  std::cout << "metrics.json, errors.csv, tag_errors.csv, tag_pairs.csv and plots in " << out << "\n";
  return 0;
}

}  // namespace

void addEvalCommand(CLI::App& app, Action& action) {
  auto a = std::make_shared<EvalArgs>();
  auto* sub = app.add_subcommand(
      "eval",
      "Errors of a `tagvio run` output against ground truth in the reference-tag frame (no alignment by default): "
      "ATE, RPE by travelled distance, velocity and body-rate errors, NEES, tag-map errors; table on stdout, "
      "metrics.json, errors.csv and PNG plots (Debian /usr/bin/python3 + matplotlib)");
  sub->add_option("--gt", a->gt,
                  "EuRoC dataset with mav0/state_groundtruth_estimate0/data.csv and mav0/tags_groundtruth/data.csv "
                  "(as written by `tagvio simulate`)")
      ->required();
  sub->add_option("--est", a->est, "output folder of `tagvio run` (states.csv, tags.yaml, frames.csv)")->required();
  sub->add_option("--out", a->out, "where metrics and plots go (default: <est>/eval)");
  sub->add_option("--align", a->align, "none (default), se3 or posyaw alignment of the estimated positions")
      ->capture_default_str();
  sub->add_option("--rpe", a->rpe, "travelled distances of the relative pose error [m]")->capture_default_str();
  sub->add_flag("--no-plot", a->no_plot, "only metrics, no PNGs");
  sub->callback([&action, a] { action = [a] { return runEval(*a); }; });
}

}  // namespace tagvio::cli
