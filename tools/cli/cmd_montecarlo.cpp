// tagvio montecarlo: options into eval::MonteCarloOptions, one library call per subcommand (run, calibrate-noise,
// merge), then the table and the ANEES plot.
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "commands.hpp"
#include "run_common.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/eval/montecarlo.hpp"
#include "tagvio/sim/camera_profile.hpp"

namespace tagvio::cli {
namespace {
namespace fs = std::filesystem;

// what the options fill: the library's struct, plus the strings converted when the command runs
struct McArgs {
  eval::MonteCarloOptions o;
  std::string mode = "measurement";
  std::string distortion = "none";
  std::string noise_model = "gauss-markov";
  std::string bias_correction = "none";
  std::string run_range;
  std::string camera_profile = "vi_sensor";
  std::string out;         // the study's (and merge's) output folder
  std::string calib_out;   // calibrate-noise: optional output folder
  bool no_plot = false;
  std::vector<std::string> merge_dirs;
};

void plotAnees(const std::string& out, const std::string& title) {
  eval::plotAnees(out + "/anees.csv", out + "/anees.png", title);
}

// the string options into the struct
eval::MonteCarloOptions options(const McArgs& a) {
  eval::MonteCarloOptions o = a.o;
  if (a.mode == "measurement") o.level = eval::SimulationLevel::Measurement;
  else if (a.mode == "image") o.level = eval::SimulationLevel::Image;
  else throw ConfigError("--mode must be measurement or image");
  if (a.distortion != "none" && a.distortion != "radtan") throw ConfigError("--distortion must be none or radtan");
  o.radtan_distortion = a.distortion == "radtan";
  o.calibration.sigma_model =
      a.noise_model == "white" ? eval::CornerSigmaModel::White : eval::CornerSigmaModel::GaussMarkov;
  if (a.bias_correction != "none" && a.bias_correction != "corner")
    throw ConfigError("--bias-correction must be none or corner");
  o.calibration.corner_bias_correction = a.bias_correction == "corner";
  if (!a.run_range.empty()) {
    const auto c = a.run_range.find(':');
    if (c == std::string::npos) throw ConfigError("--run-range: expected a:b, got '" + a.run_range + "'");
    try {
      o.run_begin = std::stoi(a.run_range.substr(0, c));
      o.run_end = std::stoi(a.run_range.substr(c + 1));
    } catch (const std::logic_error&) {
      throw ConfigError("--run-range: expected integers a:b, got '" + a.run_range + "'");
    }
  }
  o.out_dir = a.out;
  o.log = &std::cout;
  return o;
}

int runStudy(const McArgs& a) {
  if (a.out.empty()) throw ConfigError("--out is required");
  const eval::MonteCarloResult r = eval::runMonteCarlo(options(a));
  std::cout << eval::formatMonteCarloResult(r) << std::flush;
  if (!a.no_plot) plotAnees(a.out, r.description);
  return r.all_meet_target ? 0 : 1;
}

int runCalibrate(const McArgs& a) {
  eval::MonteCarloOptions o = options(a);
  o.out_dir = a.calib_out;
  (void)eval::calibrateCornerNoise(o);
  return 0;
}

int runMerge(const McArgs& a) {
  const eval::MonteCarloResult r = eval::mergeShards(a.merge_dirs, a.out, a.o.target);
  std::cout << eval::formatMonteCarloResult(r);
  if (!a.no_plot) plotAnees(a.out, r.description);
  return r.all_meet_target ? 0 : 1;
}

}  // namespace

void addMonteCarloCommand(CLI::App& app, Action& action) {
  auto a = std::make_shared<McArgs>();
  eval::MonteCarloOptions& o = a->o;
  auto* sub = app.add_subcommand(
      "montecarlo",
      "Seeded simulation runs in parallel; per-step NEES of pose (6), position (3), orientation (3), velocity (3), "
      "each tag's pose relative to the reference tag (6), and NIS of tag updates (8); ANEES with exact chi-square 95 % "
      "bands. Writes consistency.csv (mergeable sums), anees.csv, runs.csv, run_nees.csv, summary.json, command.txt, "
      "anees.png. Exit code 1 if the target is not met.");
  sub->add_option("--scene", o.scene, "scene file or name under scenes/ (table, dense, room, aprilgrid)")
      ->capture_default_str();
  sub->add_option("--motion", o.motion, "motion preset (handheld, fast, orbit)")->capture_default_str();
  sub->add_option("--runs", o.runs, "number of runs N (run i uses seed --seed + i)")->capture_default_str();
  sub->add_option("--jobs,-j", o.jobs, "parallel runs (threads; each owns its simulator and renderer)")
      ->capture_default_str();
  sub->add_option("--duration", o.duration_s, "simulated time per run [s]")->capture_default_str();
  sub->add_option("--seed", o.seed, "seed of run 0")->capture_default_str();
  sub->add_option("--mode", a->mode,
                  "measurement: corners projected from ground truth + Gaussian noise, no rendering; image: render, "
                  "detect, filter")
      ->capture_default_str();
  sub->add_option("--noise-px", o.noise_px, "measurement-level corner noise sigma [px]")->capture_default_str();
  sub->add_option("--sigma-px", o.sigma_px,
                  "filter corner noise sigma [px] (default: --noise-px in measurement mode, calibrated in image mode)");
  sub->add_option("--exposure", o.stress.exposure_s, "exposure time, motion blur [s] (image mode)")
      ->capture_default_str();
  sub->add_option("--subframes", o.stress.blur_subframes,
                  "renders averaged over the exposure (8 when --exposure > 0 and this is 1; vi_sensor: 4)")->capture_default_str();
  sub->add_option("--occluded", o.stress.occluded_fraction, "fraction of frames with an occluder over one tag [0..1]")
      ->capture_default_str();
  sub->add_option("--dropped", o.stress.dropped_fraction, "fraction of frames dropped [0..1]")->capture_default_str();
  sub->add_option("--read-noise", o.stress.read_noise_dn, "image read noise sigma [DN] (image mode)")
      ->capture_default_str();
  sub->add_option("--shot-gain", o.stress.shot_noise_gain, "image shot-noise gain [DN^2/DN] (image mode)")
      ->capture_default_str();
  sub->add_option("--distortion", a->distortion, "none or radtan (EuRoC cam0 coefficients)")->capture_default_str();
  sub->add_option("--camera-profile", a->camera_profile,
                  "image mode: the image formation (sim/camera_profile.hpp): vi_sensor (the real VI-Sensor) or ideal "
                  "(sharp, noise-free); --exposure, --subframes, --read-noise, --shot-gain, --supersample, "
                  "--optics-blur given explicitly override its values")
      ->check(CLI::IsMember(sim::cameraProfileNames()))
      ->capture_default_str();
  sub->add_option("--calib-error", o.calib_error_scale,
                  "every run's calibration wrong by a Kalibr-typical error times this, drawn from its seed "
                  "(intrinsics, distortion, extrinsics, time offset, IMU scale/misalignment)")
      ->check(CLI::Range(0.0, 100.0))->capture_default_str();
  sub->add_option("--focal-error", a->o.focal_error,
                  "the calibration handed to the filter has fx, fy (1 + this) times the true ones (online intrinsics)")
      ->capture_default_str();
  sub->add_option("--time-offset", a->o.time_offset_s,
                  "images are taken this long after their stamps say [s] (online time offset)")
      ->capture_default_str();
  sub->add_option("--size-error", a->o.size_error,
                  "the filter is given tag sizes (1 + this) times the true ones (online tag size: filter tag_size)")
      ->check(CLI::Range(-0.5, 1.0))->capture_default_str();
  sub->add_option("--supersample", o.render.supersample,
                  "render supersampling factor: S times larger, pixel footprint and optics blur applied there (image "
                  "mode)")
      ->capture_default_str();
  sub->add_option("--optics-blur", o.render.optics_blur_px, "Gaussian optics blur sigma [px] (image mode)")
      ->capture_default_str();
  sub->add_option("--fovy", o.fovy_deg,
                  "centred pinhole camera with this vertical field of view [deg] instead of the EuRoC cam0 intrinsics "
                  "(MuJoCo renders it directly, no resampling)")->capture_default_str();
  sub->add_option("--noise-model", a->noise_model,
                  "image mode, the filter's corner model from the calibration: gauss-markov = the Gauss-Markov "
                  "model of the tags' image modes (filter: corner_noise:), white = white noise at the pooled rms")
      ->check(CLI::IsMember({"white", "gauss-markov"}))
      ->capture_default_str();
  sub->add_option("--vary-offset", o.vary_offset_s,
                  "run i starts U[0, S) seconds into the motion, drawn from its seed: runs see different geometry "
                  "(without it every image-level run renders the same clean images) [s]")->capture_default_str();
  sub->add_option("--config", o.config_path, "YAML config with `filter:` and `detector:` sections");
  sub->add_flag("--write-runs", o.write_runs,
                "also write each run's per-step NEES to OUT/runs/run_<i>.csv (consistency.csv format): which run "
                "is off, and when");
  sub->add_option("--run-range", a->run_range,
                  "only runs a..b-1 of --runs, as a:b (a shard; combine the output folders with `montecarlo merge`)");
  sub->add_option("--skip", o.target.skip_s, "ignore time steps before this time [s] in the verdicts")
      ->capture_default_str();
  sub->add_option("--min-fraction", o.target.min_fraction, "target: fraction of steps inside the band")
      ->capture_default_str();
  sub->add_flag("--anees-target-only", o.target.anees_only,
                "judge the target on the ANEES quantities only; the NIS is still reported");
  sub->add_option("--max-mean-deviation", o.target.max_mean_deviation, "target: |time mean of ANEES / d - 1|")
      ->capture_default_str();
  sub->add_option("--out", a->out, "output folder (required)");
  sub->add_flag("--no-plot", a->no_plot, "do not write anees.png");
  sub->add_option("--calibrate-frames", o.calibration.frames,
                  "image mode: render and detect this many frames per calibration sequence first and use the "
                  "calibrated corner sigma as the filter's sigma_px unless --sigma-px is given (0: no calibration, "
                  "the config's update.sigma_px)")
      ->capture_default_str();
  sub->add_option("--calibrate-sequences", o.calibration.sequences,
                  "calibration sequences, run in parallel (0: 2 with read/shot noise, occluders, drops or "
                  "--vary-offset, else 1: noise-free images of one motion segment are the same for every seed)")
      ->capture_default_str();
  sub->add_option("--calibrate-seed", o.calibration.seed,
                  "seed of calibration sequence 0 (sequence j: + j); apart from the runs' seeds")
      ->capture_default_str();
  sub->add_option("--bias-correction", a->bias_correction,
                  "none, or corner: subtract the calibrated mean error of each corner index (0..3) from every "
                  "detection (image mode with a calibration; a diagnostic: the bias is a property of this renderer "
                  "and view geometry)")
      ->capture_default_str();

  auto* cal = sub->add_subcommand(
      "calibrate-noise",
      "Corner noise of the detector on rendered frames: every detected corner against the analytic projection of "
      "its ground-truth corner; prints per-axis bias, sigma, RMS, median, MAD sigma, lag-1 (frame-to-frame) "
      "correlation, autocorrelation time, per-corner bias and the filter sigma_px (pooled RMS). Same scene, motion "
      "and stress flags as the runs.");
  cal->add_option("--scene", o.scene, "scene file or name under scenes/")->capture_default_str();
  cal->add_option("--motion", o.motion, "motion preset")->capture_default_str();
  cal->add_option("--frames", o.calibration.frames, "frames per sequence (0: the whole --duration)")
      ->capture_default_str();
  cal->add_option("--sequences", o.calibration.sequences,
                  "sequences (seeds --seed + j; 0: 2 with random image stress or --vary-offset, else 1)")
      ->capture_default_str();
  cal->add_option("--seed", o.calibration.seed, "seed of sequence 0")->capture_default_str();
  cal->add_option("--jobs,-j", o.jobs, "parallel sequences")->capture_default_str();
  cal->add_option("--duration", o.duration_s, "simulated time [s] (extended to cover --frames)")->capture_default_str();
  cal->add_option("--exposure", o.stress.exposure_s, "exposure time, motion blur [s]")->capture_default_str();
  cal->add_option("--subframes", o.stress.blur_subframes,
                  "renders averaged over the exposure (8 when --exposure > 0 and this is 1; vi_sensor: 4)")->capture_default_str();
  cal->add_option("--occluded", o.stress.occluded_fraction, "fraction of frames with an occluder [0..1]")
      ->capture_default_str();
  cal->add_option("--dropped", o.stress.dropped_fraction, "fraction of frames dropped [0..1]")->capture_default_str();
  cal->add_option("--read-noise", o.stress.read_noise_dn, "image read noise sigma [DN]")->capture_default_str();
  cal->add_option("--shot-gain", o.stress.shot_noise_gain, "image shot-noise gain [DN^2/DN]")->capture_default_str();
  cal->add_option("--distortion", a->distortion, "none or radtan")->capture_default_str();
  cal->add_option("--camera-profile", a->camera_profile, "the image formation: vi_sensor or ideal (as montecarlo)")
      ->check(CLI::IsMember(sim::cameraProfileNames()))
      ->capture_default_str();
  cal->add_option("--supersample", o.render.supersample, "render supersampling factor")->capture_default_str();
  cal->add_option("--optics-blur", o.render.optics_blur_px, "Gaussian optics blur sigma [px]")->capture_default_str();
  cal->add_option("--fovy", o.fovy_deg, "centred pinhole camera with this vertical field of view [deg]")
      ->capture_default_str();
  cal->add_option("--vary-offset", o.vary_offset_s,
                  "sequence i starts U[0, S) seconds into the motion, drawn from its seed (as montecarlo's runs) [s]")
      ->capture_default_str();
  cal->add_option("--config", o.config_path, "YAML config (its `detector:` section is used)");
  cal->add_option("--out", a->calib_out, "folder for corner_noise.json and corner_errors.csv (optional)");

  auto* merge = sub->add_subcommand("merge", "Combine shard folders (--run-range outputs) into one report");
  merge->add_option("dirs", a->merge_dirs, "shard output folders (each with consistency.csv, runs.csv)")->required();
  merge->add_option("--out", a->out, "output folder of the merged report")->required();
  merge->add_option("--skip", o.target.skip_s, "ignore time steps before this time [s]")->capture_default_str();
  merge->add_option("--min-fraction", o.target.min_fraction, "target: fraction of steps inside the band")
      ->capture_default_str();
  merge->add_option("--max-mean-deviation", o.target.max_mean_deviation, "target: |time mean of ANEES / d - 1|")
      ->capture_default_str();
  merge->add_flag("--anees-target-only", o.target.anees_only, "judge the target on the ANEES quantities only");
  merge->add_flag("--no-plot", a->no_plot, "do not write anees.png");
  sub->require_subcommand(0, 1);
  sub->callback([&action, a, sub, merge, cal] {
    if (!merge->parsed())
      applyCameraProfileUnderOptions(cal->parsed() ? *cal : *sub, a->camera_profile, a->o.stress, a->o.render);
    if (merge->parsed()) action = [a] { return runMerge(*a); };
    else if (cal->parsed()) action = [a] { return runCalibrate(*a); };
    else action = [a] { return runStudy(*a); };
  });
}

}  // namespace tagvio::cli
