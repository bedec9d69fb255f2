#pragma once
/// @file refine.hpp
/// Batch visual-inertial refinement of a whole recording (`tagvio refine`): the best tag map and trajectory the data
/// can give, started from a `tagvio run` output. The filter is causal and never revisits a frame; this optimises
/// every keyframe together with the map (Ceres, factors.hpp).
///
/// Two solves:
///  1. Keyframes and map. Keyframes are chosen by motion along the initial trajectory (a frame with detections
///     becomes one once the IMU has moved KeyframeOptions::min_translation_m since the
///     last, or max_interval_s has passed). Unknowns: each keyframe's T_ref_imu, velocity and biases, every tag's
///     T_ref_tag except the reference tag's (it defines `ref`: the gauge), the direction of gravity in ref, and on
///     request each camera's T_imu_cam and intrinsics. Factors: every tag view of a keyframe (8 corner residuals,
///     Huber-robust), the IMU preintegrated between consecutive keyframes with the bias random walk. The corner
///     sigma is measured: a first solve with the configured model (RefineOptions::sigma_px, sigma_px_per_radps),
///     then that model scaled to the robust per-coordinate spread of its residuals (1.4826 x median |r|) is the
///     sigma of the second solve, and of the covariances. Between the two, a tag most of whose views the first
///     solution leaves beyond the Huber threshold (a planar-ambiguity flip, a tag the filter took out) is re-seeded
///     from its views' single-tag PnP solutions placed with their keyframe poses, and the first solve repeated. Tags
///     the initial map lacks but the options give a size are seeded the same way before the first solve. The marginal
///     covariance of every tag (6x6, tangent [dp; dθ] of T_ref_tag) comes from that solution (ceres::Covariance).
///  2. Trajectory. Every frame with an initial state, the map, gravity and calibration held at solve 1's values:
///     each frame's views and the IMU between consecutive frames, started from the initial states moved by their
///     last keyframe's correction.
#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "tagvio/core/sensor.hpp"
#include "tagvio/core/states.hpp"
#include "tagvio/core/tag_map.hpp"
#include "tagvio/filter/filter_config.hpp"
#include "tagvio/frontend/detector.hpp"

namespace tagvio::batch {

/// Keyframe selection along the initial trajectory. By translation, not rotation: the map needs parallax, and on the
/// real recording a rotation trigger (5 or 10 deg) adds the fast, blurred turns, whose corners shrink the tags (map
/// 1.07-1.33 mm from the board against 0.86-0.94 mm by translation alone at 2 to 8 cm, config/euroc_aprilgrid.yaml).
/// 2 cm: with white corners every view is independent information, and at 5 cm the map of a 60 s measurement-level
/// run on the dense scene came out worse than the filter's, which uses every frame.
struct KeyframeOptions {
  double min_translation_m = 0.02;  ///< [m]
  double max_interval_s = 0.5;      ///< a keyframe at least this often while tags are seen [s]
};

struct RefineOptions {
  KeyframeOptions keyframes;
  /// Corner noise of a view, per coordinate: sigma_px^2 + (sigma_px_per_radps |w|)^2 with |w| the body rate at the
  /// frame (motion blur; the filter's update.sigma_px and sigma_px_per_radps). The first solve uses it as given, the
  /// second scaled by the robust spread its residuals show.
  double sigma_px = 1.0;             ///< [px]
  double sigma_px_per_radps = 0.0;   ///< [px / (rad/s)]
  /// Each tag's own corner offsets (shift u, shift v, scale, rotation along its image modes, factors.hpp), constant
  /// over the recording, with this zero-mean prior at the scale of sigma_px (both scaled by the measured factor):
  /// the errors a detector makes the same way in every view of a tag, which no number of views averages away. Zero:
  /// none (white corners) [px].
  std::array<double, 4> tag_offset_sigma_px{};
  /// Huber threshold on the whitened norm of a tag's 8 corner residuals [-] (chi2_8's 99 % point is 4.49^2).
  double huber_threshold = 4.5;
  /// Multiplies the calibration's IMU noise densities (filter `imu.noise_scale`) [-].
  double imu_noise_scale = 1.0;
  /// The detector's inward corner bias: every corner moved this far outward from its tag's corner centroid before
  /// use, as the filter does (filter `update.corner_bias_px`) [px].
  double corner_bias_px = 0.0;
  bool estimate_intrinsics = false;  ///< also refine each camera's intrinsics and distortion
  bool estimate_extrinsics = false;  ///< also refine each camera's T_imu_cam
  /// Sizes of tags the initial map lacks (the filter never mapped them, or took them out): such a tag seen in at least
  /// 10 frames is seeded from its views and kept if it then explains most of them. Per id, else the default; 0:
  /// none [m].
  std::map<int, double> tag_sizes;
  double default_tag_size = 0.0;
  int max_iterations = 50;           ///< per solve
  int threads = 2;
  /// Called with a line of progress (solve, iteration, cost); may be empty.
  std::function<void(const std::string&)> progress;
};

/// The options that match a filter configured by `filter`: its corner model (white: update.sigma_px; Gauss-Markov:
/// the single-tag PnP residual and the per-tag offsets of corner_noise, times its scale), its blur term, corner bias
/// and IMU noise scale.
RefineOptions refineOptionsFor(const FilterConfig& filter);

/// One camera frame's detections, on the IMU clock.
struct RefineFrame {
  int64_t t_ns = 0;
  std::vector<TagDetection> detections;  ///< raw distorted pixels, each with its camera
};

struct RefineInput {
  Calibration calib;
  std::vector<ImuSample> imu;        ///< sorted by time
  std::vector<RefineFrame> frames;   ///< sorted by time; frames of several cameras at one time may be merged or not
  std::vector<EstState> initial;     ///< the initial estimate at frame times (states.csv), with g_ref
  TagMap initial_map;                ///< the initial map (tags.yaml); its sizes are the tags' sizes
};

/// Corner residuals (predicted - measured) over the tag views of a solve.
struct ResidualStats {
  long views = 0;                ///< tag views [-]
  double rms_px = 0;             ///< per coordinate [px]
  double median_px = 0, p90_px = 0, max_px = 0;  ///< per corner, |r| [px]
  long downweighted = 0;         ///< views beyond the Huber threshold [-]
};

struct RefineResult {
  TagMap map;                        ///< refined tag poses with marginal covariances; times_seen = keyframe views
  std::vector<EstState> trajectory;  ///< every frame of solve 2 (P_pose, P_vel zero: no marginals for frames)
  Calibration calib;                 ///< the calibration, refined where asked
  Vec3 g_ref = Vec3::Zero();         ///< gravity in ref [m/s^2]
  int keyframes = 0;
  int frames = 0;                    ///< frames of solve 2
  int tags_fixed = 0;                ///< tags not seen in any keyframe: kept at their initial pose and covariance
  std::vector<int> tags_reseeded;    ///< tags whose start most of their views contradicted, re-seeded (solve 1)
  std::vector<int> tags_added;       ///< tags the initial map lacked, seeded from their views and refined
  double sigma_px = 0;               ///< the measured corner sigma at rest [px]
  double sigma_px_per_radps = 0;     ///< and its growth with the body rate [px / (rad/s)]
  double cost_initial = 0, cost_final = 0;  ///< solve 1 (keyframes and map), at the measured sigma [-]
  double trajectory_cost_initial = 0, trajectory_cost_final = 0;  ///< solve 2 [-]
  int iterations = 0;                ///< of both solves of step 1
  std::string termination;           ///< Ceres' report of the last keyframe solve
  ResidualStats initial_residuals, final_residuals;  ///< keyframe views before and after
  ResidualStats trajectory_residuals;  ///< every frame's views after solve 2
  double imu_chi2_per_factor = 0;    ///< mean whitened squared IMU residual per keyframe factor (15 dof) [-]
  double time_keyframes_s = 0, time_covariance_s = 0, time_trajectory_s = 0;
};

/// The IMU samples and every frame's detections of a source, read to its end; frames with an image go through a
/// detector of `detector`. `progress`, if set, is called with the events read so far.
RefineInput readRecording(SensorSource& source, const DetectorConfig& detector,
                          const std::function<void(long)>& progress = {});

/// Refine. Throws InputError when the input cannot start a solve (no initial states, no reference tag in the map,
/// fewer than two keyframes) and RuntimeFailure when Ceres fails.
RefineResult refine(const RefineInput& input, const RefineOptions& options = {});

/// The keyframes the options choose from `initial` (indices into it) among the times in `frame_times_ns` that have
/// detections (sorted), exposed for tests.
std::vector<size_t> selectKeyframes(const std::vector<EstState>& initial, const std::vector<int64_t>& frame_times_ns,
                                    const KeyframeOptions& options);

}  // namespace tagvio::batch
