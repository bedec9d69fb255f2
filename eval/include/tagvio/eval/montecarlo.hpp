#pragma once
/// @file montecarlo.hpp
/// The Monte Carlo consistency study behind `tagvio montecarlo`: N seeded simulation runs in parallel, each through
/// the estimator, their NEES/NIS summed per time step (consistency.hpp), ANEES with exact chi-square bands and a
/// verdict per quantity against a target.
///
/// Runs: run i (0 <= i < runs) simulates with master seed `seed + i`; every run has its own simulator (and renderer
/// and detector at image level), so runs are independent of the thread schedule and sums are added in run order.
/// Measurement level: corners projected from ground truth plus white Gaussian noise of `noise_px`; image level:
/// rendered, stressed images through the AprilTag detector.
///
/// The filter's corner sigma: `sigma_px` when > 0; else at measurement level `noise_px` (the noise added); at
/// image level calibrated from rendered frames (corner_noise.hpp, `calibration`) unless calibration.frames is 0,
/// then the config's update.sigma_px.
///
/// Outputs in `out_dir` (nothing is written when it is empty):
///   consistency.csv  per-step sums and counts of every quantity (the mergeable shard; ConsistencyAccumulator)
///   anees.csv        `#quantity,dim,t_s,anees,count,band_lo,band_hi` per step
///   runs.csv         `#run,seed,steps,frames,gated,reinitialisations,reference_tag,ate_pos_m,ate_rot_deg,
///                    frames_detected,detection_rate,fx_error,time_offset_error_s,time_offset_sigma_s,failure` one
///                    row per run (the online calibration's final errors and sigma, empty where not estimated)
///   run_nees.csv     `#run,seed,quantity,dim,steps,mean_nees,max_nees,max_at_s` per run and quantity
///   summary.json     description, runs, target, every quantity's report and verdict, filter sigma and its source,
///                    detection rates, mean ATE, the corner-noise calibration (image level)
///   command.txt      run range, seeds, the equivalent `sim:` spec of run 0, the filter sigma
///   corner_noise.json (image level, calibrated) the calibration (cornerNoiseJson)
///   runs/run_<i>.csv (write_runs) each run's own per-step NEES in the consistency.csv format
#include <array>
#include <cstdint>
#include <iosfwd>
#include <optional>
#include <limits>
#include <string>
#include <vector>

#include "tagvio/eval/consistency.hpp"
#include "tagvio/eval/corner_noise.hpp"
#include "tagvio/filter/filter_config.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/sim/simulator.hpp"

namespace tagvio::eval {

/// How a run's corners are made.
enum class SimulationLevel {
  Measurement,  ///< projected ground truth + white Gaussian noise, no rendering
  Image,        ///< rendered, stressed images through the detector
};

/// The filter's corner model made from a calibration.
enum class CornerSigmaModel {
  White,        ///< white, sigma_px = the pooled RMS (CornerNoiseStats::filter_sigma_px)
  GaussMarkov,  ///< the Gauss-Markov corner model fitted to the tags' image modes (fitCornerNoiseModel)
};

/// Corner-noise calibration on rendered frames of the study's settings, before image-level runs.
struct CalibrationOptions {
  /// Delivered frames per sequence. runMonteCarlo: 0 = no calibration (the config's update.sigma_px);
  /// calibrateCornerNoise: 0 = the whole duration. The sequence is extended to cover the frames.
  long frames = 200;
  /// Sequences (rendered in parallel on up to `jobs` threads); 0: 2 when the images differ between seeds (read or
  /// shot noise, occluders, drops, vary_offset_s), else 1 (noise-free images of one motion segment are the same for
  /// every seed). Never taken from `jobs`, so a study's figures do not depend on the machine's cores.
  int sequences = 0;
  uint64_t seed = 1000001;  ///< seed of sequence 0 (sequence j: seed + j), apart from the runs' seeds
  CornerSigmaModel sigma_model = CornerSigmaModel::GaussMarkov;
  /// Subtract the calibrated mean error of each corner index (0..3) from every image-level detection; the sigma
  /// is then calibrated on what remains (a diagnostic: the bias belongs to this renderer and view geometry).
  bool corner_bias_correction = false;
};

/// The target of a study: per quantity, ANEES inside its exact 95 % band at >= min_fraction of the steps with
/// t >= skip_s, and |time mean / d - 1| <= max_mean_deviation.
struct TargetOptions {
  double skip_s = 0.0;
  double min_fraction = 0.9;
  double max_mean_deviation = 0.15;
  bool anees_only = false;  ///< judge the ANEES quantities only; the NIS is reported, not judged
};

/// Every setting of a study.
struct MonteCarloOptions {
  // the simulated world
  std::string scene = "table";   ///< MJCF file, or a name resolved to scenes/<name>.xml from the current folder
  std::string motion = "handheld";  ///< motion preset (sim::presetTrajectoryNames())
  double duration_s = 30.0;      ///< simulated time per run [s]
  SimulationLevel level = SimulationLevel::Measurement;
  double noise_px = 0.5;         ///< measurement level: white corner noise sigma [px]
  /// Image stress. With exposure_s > 0, blur_subframes renders are averaged over the exposure (8 when it is 1).
  sim::StressConfig stress;
  sim::RenderOptions render;     ///< supersample, optics_blur_px, ...
  double fovy_deg = 0.0;         ///< > 0: a centred pinhole with this vertical field of view instead of EuRoC cam0
  bool radtan_distortion = false;  ///< EuRoC cam0 with its radial-tangential distortion (not with fovy_deg)
  /// A wrong calibration (sim::SimConfig): fx, fy handed to the estimator (1 + focal_error) times the true ones [-];
  /// images taken time_offset_s after their stamps [s].
  double focal_error = 0.0;
  double time_offset_s = 0.0;
  /// The tag sizes handed to the estimator are (1 + size_error) times the true ones (when the filter settings name
  /// no sizes of their own) [-].
  double size_error = 0.0;
  /// > 0: every run's calibration is wrong by a Kalibr-typical error times this, drawn from its seed
  /// (sim::SimConfig::calib_error_scale).
  double calib_error_scale = 0.0;
  /// Run i starts U[0, vary_offset_s) seconds into the motion, drawn from its seed (sim::SeedStream::MotionOffset).
  double vary_offset_s = 0.0;

  // the runs
  int runs = 50;
  int run_begin = 0, run_end = -1;  ///< only runs [run_begin, run_end) of `runs` (a shard); run_end < 0: all
  int jobs = 2;                     ///< threads
  uint64_t seed = 1;                ///< seed of run 0

  // the estimator
  FilterConfig filter;            ///< filter settings (replaced by config_path's when that is set)
  DetectorConfig detector;        ///< detector settings (replaced by config_path's when that is set)
  std::string config_path;        ///< YAML with `filter:` and `detector:` sections; empty: the two fields above
  double sigma_px = -1.0;         ///< > 0: the filter's corner sigma, no calibration of it
  CalibrationOptions calibration;

  // verdict and outputs
  TargetOptions target;
  std::string out_dir;            ///< output folder; empty: nothing written
  bool write_runs = false;        ///< also OUT/runs/run_<i>.csv
  bool progress = true;           ///< progress bars on a terminal (stderr)
  std::ostream* log = nullptr;    ///< calibration tables and the chosen filter sigma as they happen; null: quiet

  /// Throws ConfigError naming the first bad setting (runs, jobs, run range, duration, noise, fovy with
  /// distortion, negative calibration frames, bias correction without calibration, a bad simulator setting).
  void validate() const;
};

/// Resolve a scene argument: an existing file as is, else scenes/<name>.xml. Throws InputError if neither exists.
std::string resolveScene(const std::string& scene);
/// The simulator configuration of one run of the study (image level when `image`, whatever opts.level says).
sim::SimConfig simulationConfig(const MonteCarloOptions& opts, uint64_t seed, bool image);
sim::SimConfig simulationConfig(const MonteCarloOptions& opts, uint64_t seed);
/// The same as a `sim:key=value,...` spec for `tagvio run` (to reproduce one run; written to command.txt).
std::string simulationSpec(const MonteCarloOptions& opts, uint64_t seed);

/// What one run did.
struct RunSummary {
  int index = 0;
  uint64_t seed = 0;
  long steps = 0, frames = 0, gated = 0, reinitialisations = 0;
  long frames_delivered = 0, frames_detected = 0;  ///< delivered frames, and those with >= 1 detection
  int reference_tag = -1;
  double ate_pos_m = 0, ate_rot_deg = 0;  ///< absolute trajectory error against ground truth (no alignment)
  /// online calibration at the end (NaN when not estimated): (fx - true fx) / true fx [-], and the time shift's
  /// estimate minus the true one [s]
  double fx_error = std::numeric_limits<double>::quiet_NaN();
  double time_offset_error_s = std::numeric_limits<double>::quiet_NaN();
  double time_offset_sigma_s = std::numeric_limits<double>::quiet_NaN();  ///< the filter's own sigma of it [s]
  /// the estimated tag size scale against the true one (NaN when not estimated): its relative error [-] and that
  /// error over the estimate's sigma [-]
  double tag_scale_error = std::numeric_limits<double>::quiet_NaN();
  double tag_scale_z = std::numeric_limits<double>::quiet_NaN();
  std::string failure;                    ///< non-empty if the filter failed
};

/// One quantity's report and verdict.
struct QuantityVerdict {
  QuantityReport report;
  Band band_all_runs;         ///< the band of a step with every run counted (not for the NIS)
  bool meets_target = false;
  /// false for the NIS under TargetOptions::anees_only, and for a quantity present at fewer than
  /// kMinJudgedSteps steps (a tag that enters in the last frames): reported, not judged
  bool judged = true;
};

/// The fewest time steps a quantity is judged on. A tag's first views are those that passed the new-tag tests
/// (unambiguous, well fitted), which favours small errors: on the dense Monte Carlo the tags that enter in most
/// runs at once have a mean NEES of 0.83-0.89 d at their first step and 0.91-0.99 d over their life. A tag present
/// at a handful of steps is judged on that selection, not on the filter's consistency.
constexpr long kMinJudgedSteps = 10;

/// The corner-noise calibration of a study.
struct CornerCalibration {
  CornerNoiseStats stats;                 ///< of the corners the filter sees (after the corner bias correction)
  std::optional<CornerNoiseStats> before_correction;  ///< with corner_bias_correction: the raw corners
  std::array<Vec2, 4> corner_bias_px{{Vec2::Zero(), Vec2::Zero(), Vec2::Zero(), Vec2::Zero()}};  ///< subtracted
  std::vector<CornerNoiseRun> sequences;  ///< every sequence's corners (after the correction)
  uint64_t first_seed = 0;                ///< sequence j used seed first_seed + j
};

/// The outcome of a study (or of merged shards).
struct MonteCarloResult {
  std::string description;               ///< one line: level, scene, motion, runs, noise or filter sigma, stress
  ConsistencyAccumulator consistency;    ///< per-step sums of every run
  std::vector<QuantityVerdict> quantities;  ///< pose, position, orientation, velocity, tags, nis (those present)
  bool all_meet_target = false;          ///< every judged quantity meets the target (false without quantities)
  TargetOptions target;
  std::vector<RunSummary> runs;          ///< per run (empty after a merge)
  double filter_sigma_px = 0;            ///< the filter's corner sigma (not known after a merge: 0)
  std::string sigma_source;              ///< where it came from
  double detection_rate = 0;             ///< delivered frames with >= 1 detection, over all runs
  double detection_rate_min_run = 1;     ///< the lowest run's
  double mean_ate_pos_m = 0;             ///< mean over runs
  std::optional<CornerCalibration> calibration;  ///< image level, calibrated
};

/// Render and detect the study's calibration sequences (image level whatever opts.level says), with
/// opts.calibration. Writes corner_noise.json and corner_errors.csv to opts.out_dir if set; logs the statistics.
CornerCalibration calibrateCornerNoise(const MonteCarloOptions& opts);

/// Run the study: validate, calibrate if needed, run [run_begin, run_end) in parallel, write the outputs.
/// Throws ConfigError / InputError for bad settings; a run whose filter fails is recorded (RunSummary::failure,
/// ConsistencyAccumulator::failed_runs), not thrown.
MonteCarloResult runMonteCarlo(const MonteCarloOptions& opts);

/// Combine the output folders of shards (each with consistency.csv and runs.csv) into one report in out_dir
/// (consistency.csv, anees.csv, runs.csv, summary.json). Sums are exact: merged shards give the figures of one
/// run over the same seeds. Throws InputError for a missing or malformed shard file, ConfigError without shards.
MonteCarloResult mergeShards(const std::vector<std::string>& shard_dirs, const std::string& out_dir,
                             const TargetOptions& target);

/// Reports and verdicts of an accumulator against a target (quantities in the fixed order above).
MonteCarloResult judge(const ConsistencyAccumulator& acc, const TargetOptions& target);

/// The text a terminal gets: ATE and detection rate (when runs are known), description, bands, the table, the
/// verdict line.
std::string formatMonteCarloResult(const MonteCarloResult& r);

/// anees.png from anees.csv (chart.hpp): panels pose, position / orientation, velocity, tag poses, NIS, each ANEES
/// over time with its exact 95 % band and the dimension as a dashed level; a log axis for a panel whose ANEES
/// exceeds 20 times its dimension. Throws InputError naming the file and line for a malformed anees.csv.
void plotAnees(const std::string& anees_csv, const std::string& png, const std::string& title);

}  // namespace tagvio::eval
