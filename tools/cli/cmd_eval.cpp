// tagvio eval: accuracy of a `tagvio run` output (or any TUM trajectory) against ground truth: a simulated dataset's,
// motion capture's or another estimator's.
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "commands.hpp"
#include "plot.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/csv.hpp"
#include "tagvio/eval/evaluation.hpp"
#include "tagvio/eval/trajectory_io.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/core/tag_map.hpp"

namespace tagvio::cli {
namespace {
namespace fs = std::filesystem;

struct EvalArgs {
  std::string gt, est, out, align = "none", time_offset = "0";
  std::vector<double> rpe = {0.5, 1.0, 2.0};
  bool no_plot = false;
};

// the estimate compared at t + dt
std::vector<EstState> shifted(std::vector<EstState> est, int64_t dt_ns) {
  for (auto& e : est) e.t_ns += dt_ns;
  return est;
}

// the time offset of the estimate against the truth that minimises the position RMSE [ns]: a coarse scan of
// +-0.5 s, then finer scans around the best
int64_t estimateTimeOffset(const std::vector<EstState>& est, const std::vector<GtState>& gt, eval::Alignment al) {
  int64_t best = 0;
  double best_rmse = std::numeric_limits<double>::infinity();
  auto scan = [&](int64_t centre, int64_t half, int64_t step) {
    for (int64_t dt = centre - half; dt <= centre + half; dt += step) {
      const eval::Metrics m = eval::evaluate(shifted(est, dt), gt, al, {});
      if (m.n >= static_cast<int>(est.size() / 2) && m.ate_pos_rmse < best_rmse) {
        best_rmse = m.ate_pos_rmse;
        best = dt;
      }
    }
  };
  scan(0, 500'000'000, 10'000'000);
  scan(best, 10'000'000, 500'000);
  scan(best, 500'000, 20'000);
  return best;
}

int runEval(const EvalArgs& a) {
  const eval::Alignment al = eval::parseAlignment(a.align);
  const bool est_is_run = fs::is_directory(a.est);
  const std::string out = a.out.empty() ? (est_is_run ? a.est + "/eval" : a.est + ".eval") : a.out;
  // the truth: an EuRoC folder (with true tag poses: compared in the reference tag's frame), or any trajectory
  const auto gt_world = eval::readTrajectoryGroundTruth(a.gt);
  std::vector<TagPose> gt_tags;
  if (fs::is_directory(a.gt) && fs::exists(a.gt + "/mav0/tags_groundtruth/data.csv")) gt_tags = eval::readTagsGroundTruth(a.gt);
  const std::vector<EstState> est0 = est_is_run ? readStatesCsv(a.est + "/states.csv") : eval::readTumEstimate(a.est);
  std::optional<TagMap> map;
  if (est_is_run) map = loadTagMap(a.est + "/tags.yaml");
  // the workspace frame is the reference tag's: move ground truth there with its true pose, or align
  const TagPose* ref = nullptr;
  for (const auto& t : gt_tags)
    if (map && t.id == map->reference_tag) ref = &t;
  if (!ref && al == eval::Alignment::None)
    throw ConfigError("the ground truth " + a.gt + " has no pose of the estimate's reference tag" +
                      (map ? " (" + std::to_string(map->reference_tag) + ")" : std::string()) +
                      ", so the two frames are unrelated: use --align se3 or --align posyaw");
  const auto gt_ref = ref ? eval::toReferenceFrame(gt_world, ref->T) : gt_world;
  int64_t dt_ns = 0;
  if (a.time_offset == "auto") {
    dt_ns = estimateTimeOffset(est0, gt_ref, al);
    std::cout << "time offset (auto): the estimate is compared at t + " << static_cast<double>(dt_ns) * 1e-6 << " ms\n";
  } else {
    double dt = 0;
    if (!parseFiniteDouble(a.time_offset, dt) || std::abs(dt) > 10.0)
      throw ConfigError("--time-offset must be a number of seconds within +-10, or auto (got '" + a.time_offset + "')");
    dt_ns = std::llround(dt * 1e9);
  }
  const std::vector<EstState> est = shifted(est0, dt_ns);
  eval::Metrics m = eval::evaluate(est, gt_ref, al, a.rpe);
  if (m.n == 0) throw InputError(a.est, 0, "no estimate inside the ground truth's time span");
  if (ref) eval::evaluateTags(eval::tagPoses(*map), gt_tags, map->reference_tag, m);

  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) throw InputError(out, 0, "cannot create the output folder: " + ec.message());
  std::string extra = "\"alignment\": \"" + a.align + "\", \"time_offset_s\": " + std::to_string(static_cast<double>(dt_ns) * 1e-9);
  if (ref) extra += ", \"reference_tag\": " + std::to_string(map->reference_tag);
  eval::writeMetricsJson(m, out + "/metrics.json", extra);
  eval::writeErrorTable(m, gt_ref, out + "/errors.csv");
  if (ref) {
    eval::writeTagTables(m, out + "/tag_errors.csv", out + "/tag_pairs.csv");
    if (fs::exists(a.est + "/tags_over_time.csv"))
      eval::writeTagPairsOverTime(a.est + "/tags_over_time.csv", gt_tags, map->reference_tag,
                                  out + "/tag_pairs_over_time.csv");
  }
  std::cout << "accuracy of " << a.est << " against " << a.gt
            << (ref ? " (reference tag " + std::to_string(map->reference_tag) + ", " : std::string(" (")) << "alignment "
            << a.align << "):\n"
            << eval::formatMetrics(m);
  const std::string frames = est_is_run && fs::exists(a.est + "/frames.csv") ? a.est + "/frames.csv" : "";
  if (!a.no_plot) runPlotScript("plot_eval.py", {out, frames});
  std::cout << "metrics.json, errors.csv" << (ref ? ", tag_errors.csv, tag_pairs.csv" : "") << (a.no_plot ? "" : " and plots")
            << " in " << out << "\n";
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
                  "ground truth: an EuRoC dataset with mav0/state_groundtruth_estimate0/data.csv (and, as `tagvio "
                  "simulate` writes it, mav0/tags_groundtruth/data.csv: then no alignment is needed), a TUM file (t x y "
                  "z qx qy qz qw) or an EuRoC CSV (17 columns, or 8: timestamp, p xyz, q wxyz) from motion capture or "
                  "another estimator")
      ->required();
  sub->add_option("--est", a->est,
                  "output folder of `tagvio run` (states.csv, tags.yaml, frames.csv), or a TUM file (no covariance: no "
                  "NEES)")
      ->required();
  sub->add_option("--time-offset", a->time_offset,
                  "compare the estimate at t + this [s], or `auto`: the offset that minimises the position RMSE "
                  "(searched within +-0.5 s)")
      ->capture_default_str();
  sub->add_option("--out", a->out, "where metrics and plots go (default: <est>/eval)");
  sub->add_option("--align", a->align,
                  "none (default), se3 or posyaw alignment of the estimated positions onto the truth (needed when the "
                  "truth has no tag poses; NEES is not reported after an alignment)")
      ->capture_default_str();
  sub->add_option("--rpe", a->rpe, "travelled distances of the relative pose error [m]")->capture_default_str();
  sub->add_flag("--no-plot", a->no_plot, "only metrics, no PNGs");
  sub->callback([&action, a] { action = [a] { return runEval(*a); }; });
}

}  // namespace tagvio::cli
