#pragma once
/// @file pipeline.hpp
/// The estimator pipeline behind `tagvio run`: SensorSource -> TagDetector (images only) -> TagEkf -> outputs.
/// It never knows what feeds it: simulation, EuRoC folders and replayed corner CSVs all come in through
/// SensorSource.
///
/// Output files (in RunOptions::out_dir):
///   trajectory.tum  `t[s] tx ty tz qx qy qz qw` — IMU pose in ref at every frame after its update (TUM: evo,
///                   rpg_trajectory_evaluation).
///   states.csv      `#t_ns,p_x,p_y,p_z,q_w,q_x,q_y,q_z,v_x,v_y,v_z,w_x,w_y,w_z,bg_x,bg_y,bg_z,ba_x,ba_y,ba_z,
///                   g_x,g_y,g_z,Ppose_00..Ppose_55 (36, row-major, tangent [dp; dtheta]),Pvel_00..Pvel_22 (9)`
///                   one row per frame after its update; p [m], q Hamilton wxyz (R_ref_imu), v [m/s] in ref,
///                   w body rate [rad/s] in imu, biases [rad/s], [m/s^2], g gravity in ref [m/s^2]. With online
///                   extrinsics (filter.extrinsics.estimate) then `ic_p_x,ic_p_y,ic_p_z,ic_q_w,ic_q_x,ic_q_y,ic_q_z`
///                   (T_imu_cam [m], Hamilton wxyz) and `Pext_00..Pext_55` (its 6x6 covariance, row-major, tangent
///                   [dp; dtheta] of R^3 x SO(3), the rotation right-perturbed, as the pose's); with online
///                   intrinsics (filter.intrinsics.estimate) then `fx,fy,cx,cy,dist_0..` and their sigmas
///                   `sigma_fx,..` [px, -]; with the online time offset (filter.time_offset.estimate) then
///                   `timeshift_cam_imu,sigma_timeshift_cam_imu` [s] (t_imu = t_cam + shift, calibration + estimate).
///   imu_rate.csv    (optional, low latency) `#t_ns,p_x,p_y,p_z,q_w,q_x,q_y,q_z,v_x,v_y,v_z,w_x,w_y,w_z` every IMU
///                   sample, the mean propagated from the last update.
///   updates.csv     `#t_ns,tag_id,nis,accepted,reinitialised` one row per tag update attempt.
///   frames.csv      `#t_ns,detections,updates_accepted,tag_ids` one row per frame (detection timeline); tag_ids:
///                   the detected ids separated by spaces.
///   tags_over_time.csv `#t_ns,id,p_x,p_y,p_z,q_w,q_x,q_y,q_z,sigma_p,sigma_theta` every estimated tag (T_ref_tag)
///                   after every frame; sigma_p [m], sigma_theta [rad] = sqrt of the trace of its position / rotation
///                   covariance block.
///   tags.yaml       the estimated map (tag_map.hpp format).
///   summary.json    counts (frames, detections, tags, gated outliers, re-initialisations), `disabled_tags` (taken
///                   out of the map at some time), `tags_out` (of those, still out at the end) and
///                   `duplicated_ids` (inconsistent input, see RunResult::warnings), `extrinsic_rotation_check`
///                   (RunOptions::check_extrinsics: `{deg, sigma_deg, settled_s}`, settled_s null when it ran to the
///                   end; null without it), mean NIS, time per
///                   stage [s], the source description; with an online calibration its final values and sigmas
///                   (`extrinsics: {T_imu_cam: {p, q_wxyz}, sigma_p_m, sigma_theta_rad, cov}`,
///                   `intrinsics: {names, values, sigma}`, `timeshift_cam_imu: {value_s, sigma_s}`).
#include <atomic>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "tagvio/frontend/detector.hpp"
#include "tagvio/core/states.hpp"
#include "tagvio/filter/tag_ekf.hpp"
#include "tagvio/health.hpp"
#include "tagvio/filter/filter_config.hpp"
#include "tagvio/core/sensor.hpp"
#include "tagvio/core/tag_map.hpp"

namespace tagvio {

struct RunOptions {
  FilterConfig filter;            ///< EKF parameters (config file `filter:` section)
  DetectorConfig detector;        ///< AprilTag parameters (config file `detector:` section)
  std::string out_dir;            ///< where outputs go; empty = write nothing (in-process use)
  bool imu_rate_output = false;   ///< also write imu_rate.csv
  std::optional<TagMap> map_prior;           ///< known map to localise against
  MapPriorMode map_mode = MapPriorMode::WithCovariance;
  bool progress = true;           ///< progress bar on a terminal
  /// Read and detect only, the filter never runs: frames.csv and summary.json (detections, time per stage) are
  /// written, the estimate files stay empty. The throughput a run can reach at most (`tagvio run --detect-only`).
  bool detect_only = false;
  /// Keep every state, update and frame in RunResult (states, updates, frames) for in-process consumers. Off, a run
  /// of any length holds only the filter and its counters: the outputs still stream to out_dir, and on_state gives
  /// every estimate as it is made (`tagvio run` evaluates that way, so its memory stays flat over hours).
  bool keep_history = true;
  /// Called after every frame's update with the filter (its lastUpdates(), state and covariances are that frame's)
  /// and the frame's IMU-clock time, for in-process consumers such as Monte Carlo recording.
  std::function<void(const TagEkf&, int64_t t_imu_ns)> on_frame;
  /// Called with every estimate (the row of states.csv) and the reference tag it is expressed in.
  std::function<void(const EstState&, int reference_tag)> on_state;
  /// Called after every IMU sample once the filter has started (ekf.state() is the low-latency estimate).
  std::function<void(const TagEkf&)> on_imu;
  /// Check the calibration's camera-IMU rotation: a second filter that estimates the extrinsics runs beside the
  /// first on the same data (its estimate is not used) and RunResult::extrinsic_check says how far from the
  /// calibration the data put them. It runs until its sigma is 0.05 deg (a 1 deg error then 20 sigma out; 2-6 s on
  /// renders and on the real EuRoC recording), at the filter's cost again until then.
  bool check_extrinsics = false;
  /// When set and it becomes true (e.g. from a SIGINT handler), the run stops after the current event and writes
  /// its outputs so far, marked incomplete.
  const std::atomic<bool>* stop = nullptr;
};

/// What a run produced, in memory.
struct RunResult {
  std::vector<EstState> states;  ///< one per frame after its update (once initialised); with keep_history
  std::vector<UpdateRecord> updates;   ///< every tag update attempt; with keep_history
  std::vector<std::pair<int64_t, int>> frames;  ///< (t_ns, detections) for every frame; with keep_history
  long n_states = 0;                   ///< estimates made (rows of states.csv), kept or not
  double nis_sum = 0;                  ///< sum and count of the NIS of accepted updates
  long nis_count = 0;
  int64_t first_frame_t_ns = -1, first_detection_t_ns = -1;  ///< IMU-clock times; -1: none
  double frame_period_s = 0;           ///< median interval of the first frames [s]
  TagMap map;
  FilterCounters counters;
  int reference_tag = -1;
  /// The camera-IMU rotation the data prefer against the calibration's (RunOptions::check_extrinsics): the angle of
  /// R_calib^T R_estimated and its 1-sigma [deg]; negative when not checked (or the checking filter failed).
  double extrinsic_rotation_deg = -1.0, extrinsic_rotation_sigma_deg = -1.0;
  /// When that check settled (its sigma at 0.05 deg; the result is then kept and its filter dropped), from the
  /// first frame [s]; negative: it ran to the end of the data.
  double extrinsic_check_settled_s = -1.0;
  /// The lag of the images behind their stamps from vision vs gyro rotation rates (RateLagMeter; invalid without
  /// enough rotation in the first minute).
  RateLagMeter::Result time_lag;
  /// The tag sizes' scale against the IMU (SizeScaleMeter; invalid without enough motion in the first minute).
  SizeScaleMeter::Result size_scale;
  /// The IMU's white noise densities read from its samples (ImuNoiseMeter; invalid with too few samples).
  ImuNoiseMeter::Result imu_noise;
  /// What the evidence says about the settings (health.hpp): summary.json's `health`; warnings() has the failed.
  std::vector<HealthCheck> health;
  std::vector<int> disabled_tags;      ///< taken out of the state as inconsistent (TagEkf::disabledTags)
  std::vector<int> tags_out;           ///< of those, still out at the end (TagEkf::tagsOut)
  std::vector<int> duplicated_ids;     ///< detected twice in one frame (TagEkf::duplicatedIds)
  /// Warnings on the input and the settings the run found (tags disabled, duplicated ids, failed health checks),
  /// one line each, empty if none.
  std::vector<std::string> warnings() const;
  /// Time [s]: detecting (on the detection thread, which runs one frame ahead of the filter); on the calling
  /// thread filtering, waiting for a frame's detections, reading the source (a decoding source: waiting for its
  /// decoder thread); the whole run. The rest of the total is mostly writing the outputs.
  double time_detect_s = 0, time_filter_s = 0, time_wait_detection_s = 0, time_read_s = 0, time_total_s = 0;
  std::string source;
  std::string failure;                 ///< non-empty if the filter failed (covariance lost) mid-run
  bool complete = true;                ///< false when the run ended before the source did (summary.json)
  std::string end_reason;              ///< why it ended early: "interrupted", "input error: ...", "estimator failed: ..."
  /// the estimate after the last frame, when the filter estimated extrinsics, intrinsics or the time offset
  /// (summary.json)
  std::optional<FilterState> final_state;
  double meanNis() const;              ///< mean NIS of accepted updates
  /// One line on the start-up: when (seconds after the first frame) and from what the filter started, or why it
  /// never did (no eligible anchor view, or none below init_anchor_max_rot_sigma; the knobs to change).
  std::string startupReport(const FilterConfig& cfg) const;
};

/// Parse the `detector:` section of a YAML config (unknown keys are InputErrors); other sections ignored.
DetectorConfig parseDetectorConfig(const std::string& yaml_text, const std::string& source_name);
/// Read a config file into RunOptions' filter and detector parts. Throws InputError naming the file.
void loadRunConfig(const std::string& path, RunOptions& opts);

/// Run the estimator over a source. Writes outputs if opts.out_dir is set. Throws InputError from the source;
/// a filter failure (RuntimeFailure) ends the run, is recorded in RunResult::failure and rethrown after the
/// outputs so far are written.
RunResult runEstimator(SensorSource& source, const RunOptions& opts);

/// Read states.csv back (evaluation). Throws InputError naming file and line.
std::vector<EstState> readStatesCsv(const std::string& path);

}  // namespace tagvio
