// tagvio validate: run the estimator with the map unknown and check it against what is known about the data.
//  - corner-CSV recording of a Kalibr AprilGrid (real data): map vs board, NIS, camera vs per-frame board PnP
//    (real_eval.hpp), and the filter against the batch refinement of the same data (the yardstick), exit 3 if the run diverges, 1 with --strict if a real-data target (real_eval.hpp) is missed;
//  - measurement-level simulation ("sim:...,measurement=1"): the filter against a per-frame PnP over the true tag map
//    (pnp_baseline.hpp), position RMSE and finite-difference velocity RMSE.
#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>

#include "commands.hpp"
#include "refine_report.hpp"
#include "run_common.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/out_file.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/eval/pnp_baseline.hpp"
#include "tagvio/eval/real_eval.hpp"
#include "tagvio/io/sources.hpp"

namespace tagvio::cli {
namespace {

struct ValidateArgs {
  std::string source;
  std::string config;
  std::string out;
  std::string calib, imu_calib;
  bool strict = false;
  bool no_refine = false;
  double skip_s = 0.0;
};

int validateCorners(const ValidateArgs& a, RunOptions& opts) {
  SourceOptions so;
  so.calibration = commandLineCalibration(a.calib, a.imu_calib, a.source);
  CornerCsvSource src(a.source, so);
  if (a.config.empty()) {
    // no config: the board's tag size is known from the files, the rest stays at the defaults
    opts.filter.tags.default_size = src.grid().tag_size;
    std::cerr << "tagvio validate: no --config, using default_tag_size " << src.grid().tag_size
              << " m from the recording and default filter parameters (see config/euroc_aprilgrid.yaml)\n";
  }
  std::cerr << "tagvio validate: " << src.describe() << "\n";
  RunResult run;
  const RealValidation v = runRealValidation(src, opts, {}, &run);
  std::cout << formatRealValidation(v);
  if (!v.diverged() && !a.no_refine) {
    // the yardstick: the best map the data give (batch refinement from this run), and the filter against it
    CornerCsvSource again(a.source, so);
    batch::RefineInput in = batch::readRecording(again, opts.detector);
    in.initial = run.states;
    in.initial_map = run.map;
    const batch::RefineResult r = batch::refine(in, refineOptions(opts, false));
    const auto pnp = boardPnpOfRecording(in, again);
    const BoardFigures b = boardFigures(r.map, r.trajectory, again, pnp, in.calib.T_imu_cam);
    std::printf("against the batch refinement of the same data (tagvio refine, %d keyframes, %.1f s):\n"
                "  refined map vs board  %.3f mm, %.3f deg RMS; camera vs board PnP %.2f mm RMS\n"
                "  filter / refined      tag position %.2f, tag rotation %.2f, camera vs board PnP %.2f\n",
                r.keyframes, r.time_keyframes_s + r.time_covariance_s + r.time_trajectory_s, b.map.pos_rms_m * 1e3,
                b.map.rot_rms_deg, b.trajectory.pos_rms_m * 1e3, v.map.pos_rms_m / b.map.pos_rms_m,
                v.map.rot_rms_deg / b.map.rot_rms_deg, v.trajectory.pos_rms_m / b.trajectory.pos_rms_m);
  }
  if (!a.out.empty()) {
    // the board PnP per frame, for plots and the twin comparison (tools/twin_study.sh)
    OutFile f(a.out + "/board_pnp.csv");
    std::fprintf(f.f, "#t_ns,corners,rms_px,p_board_cam_x,p_board_cam_y,p_board_cam_z,sigma_x,sigma_y,sigma_z\n");
    for (const BoardPnpFrame& p : v.pnp_frames)
      std::fprintf(f.f, "%lld,%d,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f\n", static_cast<long long>(p.t_ns), p.n_points,
                   p.rms_px, p.T_board_cam.p.x(), p.T_board_cam.p.y(), p.T_board_cam.p.z(), std::sqrt(p.cov_p(0, 0)),
                   std::sqrt(p.cov_p(1, 1)), std::sqrt(p.cov_p(2, 2)));
    f.close();
    std::cout << "outputs in " << a.out << " (and board_pnp.csv: the board PnP per frame)\n";
  }
  if (v.diverged()) return 3;
  return (a.strict && !v.misses().empty()) ? 1 : 0;
}

int validateSim(const ValidateArgs& a, RunOptions& opts) {
  OpenedSource src = openSource(a.source);
  if (opts.filter.tags.sizes.empty())
    for (const auto& t : src.gt_tags) opts.filter.tags.sizes[t.id] = t.size;
  std::cerr << "tagvio validate: " << src.source->describe() << "\n";
  RecordingSource rec(*src.source);
  const RunResult r = runEstimator(rec, opts);
  std::cout << "frames " << r.counters.frames << ", tags " << r.map.tags.size() << ", mean NIS " << r.meanNis()
            << " (8 rows)\n";
  printAccuracy(src, r, std::cout);
  // the PnP baseline needs the detections of each frame: measurement-level simulation only
  bool have_dets = false;
  for (const auto& f : rec.frames()) have_dets = have_dets || !f.detections.empty();
  if (!have_dets || r.reference_tag < 0) {
    std::cout << "no PnP baseline: frames carry images (use measurement=1) or the filter never started\n";
    return 0;
  }
  const TagPose* ref = nullptr;
  for (const auto& t : src.gt_tags)
    if (t.id == r.reference_tag) ref = &t;
  if (!ref) throw InputError("validate: the reference tag is not in the scene's ground truth");
  std::map<int, Pose> T_ref_tag;
  PnpBaselineOptions po;
  po.default_tag_size = opts.filter.tags.default_size;
  po.tag_sizes = opts.filter.tags.sizes;
  for (const auto& t : src.gt_tags) T_ref_tag[t.id] = ref->T.inverse() * t.T;
  const auto gt_ref = eval::toReferenceFrame(src.truth->samples(), ref->T);
  const int64_t t_from = r.states.empty() ? 0 : r.states.front().t_ns + static_cast<int64_t>(a.skip_s * 1e9);
  for (auto mode : {PnpBaselineMode::AllCorners, PnpBaselineMode::PerTagMean}) {
    po.mode = mode;
    const auto pnp = pnpBaselineTrajectory(rec.frames(), T_ref_tag, src.source->calibration(), po);
    const PnpComparison c = comparePnpWithFilter(pnp, r.states, gt_ref, t_from);
    std::printf("PnP baseline (%s, true map), %d frames from %.1f s after start-up:\n"
                "  position RMSE   PnP %.2f mm, filter %.2f mm  (filter/PnP %.3f, target <= 0.5)\n"
                "  rotation RMSE   PnP %.3f deg, filter %.3f deg\n"
                "  velocity RMSE   PnP central differences %.2f cm/s (%d), filter %.2f cm/s  (ratio %.1f, "
                "target >= 5)\n",
                mode == PnpBaselineMode::AllCorners ? "all corners" : "per-tag mean", c.n_pnp, a.skip_s,
                c.pnp_pos_rmse * 1e3, c.filter_pos_rmse * 1e3, c.posRatio(), c.pnp_rot_rmse_deg,
                c.filter_rot_rmse_deg, c.pnp_fd_vel_rmse * 1e2, c.n_fd, c.filter_vel_rmse * 1e2, c.velRatio());
  }
  return 0;
}

int validateMain(const ValidateArgs& a) {
  RunOptions opts;
  if (!a.config.empty()) loadRunConfig(a.config, opts);
  opts.out_dir = a.out;
  if (a.source.rfind("sim:", 0) == 0) {
    if (!a.calib.empty()) throw ConfigError("--calib is for a recording; a simulation brings its own calibration");
    return validateSim(a, opts);
  }
  namespace fs = std::filesystem;
  if (fs::exists(a.source + "/imu0.csv") && fs::is_directory(a.source + "/cam0")) return validateCorners(a, opts);
  throw InputError(a.source, 0, "validate needs a corner-CSV recording (imu0.csv + cam0/) or a 'sim:...' source");
}

}  // namespace

void addValidateCommand(CLI::App& app, Action& action) {
  auto args = std::make_shared<ValidateArgs>();
  auto* sub = app.add_subcommand(
      "validate",
      "Run the estimator with the map unknown and validate it: on a corner-CSV AprilGrid recording against the "
      "board (map, NIS, camera vs board PnP); on a measurement-level simulation against per-frame PnP");
  sub->add_option("source", args->source,
                  "corner-CSV folder (imu0.csv + cam0/<ts>.csv, e.g. shared/data/euroc_imu_april) or "
                  "'sim:scene=scenes/table.xml,motion=handheld,duration=30,seed=1,measurement=1'")
      ->required();
  sub->add_option("--config", args->config, "YAML config (config/euroc_aprilgrid.yaml for the EuRoC AprilGrid)");
  sub->add_option("--out", args->out, "also write the run's outputs (trajectory.tum, states.csv, tags.yaml, ...)");
  sub->add_option("--calib", args->calib,
                  "recording: Kalibr camchain-imucam.yaml instead of the recording's cam0_sensor.yaml (e.g. the one "
                  "`tagvio calibrate` writes)")
      ->check(CLI::ExistingFile);
  sub->add_option("--imu", args->imu_calib, "Kalibr imu.yaml, with --calib (default: the recording's IMU noise)")
      ->check(CLI::ExistingFile);
  sub->add_flag("--strict", args->strict, "exit 1 if a real-data target (map, NIS, trajectory vs board PnP) is missed");
  sub->add_flag("--no-refine", args->no_refine,
                "board recording: skip the batch refinement the filter's map is compared with (tagvio refine)");
  sub->add_option("--skip", args->skip_s, "simulation: ignore the first SKIP seconds after start-up [s]");
  sub->callback([&action, args] { action = [args] { return validateMain(*args); }; });
}

}  // namespace tagvio::cli
