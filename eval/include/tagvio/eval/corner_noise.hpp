#pragma once
/// @file corner_noise.hpp
/// Calibration of the detector's corner noise from rendered data, for the filter's white corner model
/// (R = sigma_px^2 I8).
///
/// Method: render frames along a simulated motion (with the same image stress the study uses), run the AprilTag
/// detector on every delivered frame, and compare every detected corner with the analytic projection of the
/// ground-truth corner (Simulator::projectTags at the frame's mid-exposure pose: camera model and distortion
/// included, tags fully in view and facing the camera). Detections are matched by tag id; a detected id with no
/// projection (tag partly outside the image, or a false decode) is counted, not used.
///
/// Error of corner c of tag i in frame k: e = detected - projected [px], per image axis (u right, v down).
/// Statistics, per axis:
///  - plain:  mean (bias), standard deviation about the mean, RMS about zero (bias included);
///  - robust: median, 1.4826 * median absolute deviation from the median (the normal-consistent MAD);
///  - temporal: lag-1 correlation of the error of the same (tag, corner, axis) in frames k and k + 1 of one
///    sequence (Pearson, over all such pairs; 0 = white, as the EKF assumes), and the integrated autocorrelation
///    time (below);
///  - within a tag: correlation of the errors of two different corners of the same tag in the same frame (Pearson
///    over all 6 corner pairs of every matched tag; 0 = independent corners, as the EKF assumes), and the radial
///    bias, the mean of e . r (r: unit vector from the projected tag centre to the corner; > 0: the detected quad is
///    larger than the true one, which the filter reads as the tag being closer);
///  - per corner index: the mean error of corners 0..3 (what `--bias-correction corner` subtracts);
///  - across seeds: for the same (frame, tag, corner) detected in two sequences of different seeds (same motion,
///    different image noise), the seed-dependent part sqrt(var(e_a - e_b) / 2) and the part shared by every seed
///    sqrt(max(0, rms^2 - random^2)). A Monte Carlo over seeds samples only the first: the shared part is one
///    realisation common to all runs (noise-free images of a deterministic motion are identical for every seed).
/// The filter's sigma_px (FilterConfig::update) is the pooled RMS sqrt((rms_u^2 + rms_v^2) / 2): the EKF models
/// corner errors as zero-mean white noise, so the bias must be in the variance it is told (a smaller, robust value
/// would make it overconfident wherever the tails or the bias show up).
///
/// For the filter's Gauss-Markov corner model (filter/corner_noise_model.hpp) each matched tag view's 8 errors
/// (less the bias) are split along the tag's mode basis Q at the true pose (cornerModeBasis): a = Q^T e gives the
/// shift u, shift v, scale and three rotation coordinates, e - Q a the non-rigid rest (CornerModeFit):
///  - per group (shift/scale, rotation, non-rigid) and per shift/scale axis: the autocovariance over frame lags of
///    one tag's coordinate, fitted by a Gauss-Markov process A phi^k (the lag-1 value A phi and the sum over the
///    lags up to the first non-positive one, A phi / (1 - phi), both matched; phi within [0.1, 0.99]): offset
///    sigma sqrt(A) and time -1 / ln(phi) frames; what the lag-0 variance has beyond A is white;
///  - shared by the tags of a frame, per shift/scale axis: the same fit on the cross-covariance of two different
///    tags' coordinates (same frame, then the second tag k frames later);
///  - the 99.9 % point of each view's 8-row chi-square under the per-group variances (the update gate).
#include <array>
#include <cstdint>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "tagvio/core/geometry.hpp"
#include "tagvio/filter/corner_noise_model.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/sim/simulator.hpp"

namespace tagvio::eval {

/// One detected corner against its analytic projection.
struct CornerErrorSample {
  int sequence = 0;         ///< which simulated sequence (lag pairs never cross sequences)
  int64_t frame = 0;        ///< frame index within the sequence (Simulator frame numbering, drops included)
  int tag_id = -1;          ///< tag id
  int corner = 0;           ///< corner index 0..3 (AprilTag order)
  Vec2 error_px = Vec2::Zero();      ///< detected - projected [px]
  Vec2 radial = Vec2::Zero();        ///< unit vector from the projected tag centre (mean of 4 corners) to the corner
  Vec2 projected_px = Vec2::Zero();  ///< the projected ground-truth corner [px]
  /// This corner's two rows of the tag's mode basis at the true pose (cornerModeBasis); zero if unknown.
  Eigen::Matrix<double, 2, 6> mode_rows = Eigen::Matrix<double, 2, 6>::Zero();
};

/// The Gauss-Markov fit of the corner errors in the tags' image modes (see the file comment).
struct CornerModeFit {
  long views = 0;  ///< tag views with 4 matched corners and a mode basis
  /// Per group (shift/scale, rotation, non-rigid): lag-1 correlation, white sigma, Gauss-Markov offset sigma [px]
  /// and its time [frames].
  Vec3 lag1 = Vec3::Zero();
  Vec3 white_px = Vec3::Zero();
  Vec3 offset_px = Vec3::Zero();
  Vec3 offset_frames = Vec3::Zero();
  /// Per shift/scale axis (u, v, scale): the offset sigma [px] and time [frames] of one tag.
  Vec3 axis_offset_px = Vec3::Zero();
  Vec3 axis_offset_frames = Vec3::Zero();
  /// Per shift/scale axis: the part shared by the tags of a frame, sigma [px] and time [frames], from this many
  /// same-frame pairs of different tags.
  long shared_pairs = 0;
  Vec3 shared_px = Vec3::Zero();
  Vec3 shared_frames = Vec3::Zero();
  /// 99.9 % point of the views' 8-row chi-square under the per-group variances.
  double chi2_999 = 0.0;
};

/// Statistics of a set of corner errors (see the file comment for the definitions).
struct CornerNoiseStats {
  long frames = 0;                 ///< delivered frames examined
  long frames_with_detection = 0;  ///< of those, frames with >= 1 detection (any id)
  long projected_tags = 0;         ///< tags fully in view by projection, summed over frames
  long matched_tags = 0;           ///< of those, detected (matched by id)
  long unmatched_detections = 0;   ///< detections whose id has no full projection in that frame
  long corners = 0;                ///< corner samples (4 per matched tag)
  Vec2 bias_px = Vec2::Zero();     ///< mean error per axis [px]
  Vec2 sigma_px = Vec2::Zero();    ///< standard deviation about the mean per axis [px]
  Vec2 rms_px = Vec2::Zero();      ///< RMS about zero per axis [px]
  Vec2 median_px = Vec2::Zero();   ///< median error per axis [px]
  Vec2 robust_sigma_px = Vec2::Zero();  ///< 1.4826 * MAD per axis [px]
  double max_abs_px = 0;           ///< largest |error| component [px]
  Vec2 lag1_corr = Vec2::Zero();   ///< frame-to-frame correlation per axis [1] (NaN without pairs)
  long lag1_pairs = 0;             ///< consecutive-frame pairs
  Vec2 within_tag_corr = Vec2::Zero();  ///< corner-to-corner correlation within one tag and frame, per axis [1]
  double radial_bias_px = 0;       ///< mean radial error e . r [px]
  double radial_sigma_px = 0;      ///< standard deviation of e . r [px]
  /// Mean error of each corner index 0..3 [px] (zero for an index without samples).
  std::array<Vec2, 4> corner_bias_px{{Vec2::Zero(), Vec2::Zero(), Vec2::Zero(), Vec2::Zero()}};
  Vec2 random_sigma_px = Vec2::Constant(std::numeric_limits<double>::quiet_NaN());  ///< seed-dependent part [px]
  Vec2 shared_rms_px = Vec2::Constant(std::numeric_limits<double>::quiet_NaN());    ///< part common to seeds [px]
  long seed_pairs = 0;             ///< (frame, tag, corner) pairs seen in two sequences
  double filter_sigma_px = 0;      ///< sqrt((rms_u^2 + rms_v^2) / 2) [px]: the filter's update.sigma_px
  /// Integrated autocorrelation time per axis [frames]: tau = 1 + 2 sum_k rho_k over the frame lags k = 1, 2, ...
  /// up to the first rho_k <= 0 (at most 60, each lag from >= 30 pairs), rho_k the correlation of one corner's
  /// error (about the mean) in frames j and j + k. The mean of n >> tau consecutive errors has variance
  /// sigma^2 tau / n, not sigma^2 / n.
  Vec2 autocorr_time = Vec2::Ones();
  /// The white-noise sigma a filter that uses every frame must assume to average these errors correctly:
  /// sqrt(mean over axes of (bias^2 + sigma^2 tau)) [px] (the bias, fully correlated, is not inflated: remove it)
  double correlated_sigma_px = 0;
  /// The image-mode fit (views == 0 without mode bases).
  CornerModeFit modes;

  /// Detection rate: frames_with_detection / frames (NaN without frames).
  double detectionRate() const;
};

/// Statistics of samples (counts of frames and tags are left at zero; combineCornerRuns fills them).
/// Throws ConfigError if `samples` is empty.
CornerNoiseStats summariseCornerErrors(const std::vector<CornerErrorSample>& samples);

/// Match one frame's detections with its projected tags by id and append the corner errors to `out`.
/// Returns the number of matched tags; `unmatched` (if given) is increased by the detections without projection.
int matchCorners(int sequence, int64_t frame, const std::vector<TagDetection>& detected,
                 const std::vector<TagDetection>& projected, std::vector<CornerErrorSample>& out,
                 long* unmatched = nullptr);

/// Options of a calibration over rendered frames.
struct CornerNoiseOptions {
  long max_frames = 200;          ///< delivered frames to examine per sequence (<= 0: all of the duration)
  DetectorConfig detector;        ///< the detector the filter will run
};

/// Per-sequence counts and samples of one rendered sequence.
struct CornerNoiseRun {
  CornerNoiseStats counts;                  ///< frame and tag counts only (statistics not filled)
  std::vector<CornerErrorSample> samples;   ///< every matched corner
};

/// Render and detect along one sequence (the simulator must render images: SimConfig::render_images), stop
/// after opts.max_frames delivered frames. `progress` (optional) gets the delivered frames done.
/// Throws ConfigError for a measurement-level simulator; what Simulator/TagDetector throw otherwise.
CornerNoiseRun collectCornerErrors(sim::Simulator& sim, int sequence, const CornerNoiseOptions& opts,
                                   const std::function<void(long)>& progress = {});

/// Counts of several runs summed, statistics of all their samples together.
CornerNoiseStats combineCornerRuns(const std::vector<CornerNoiseRun>& runs);

/// Subtract `bias[c]` from the error of every sample of corner index c.
void removeCornerBias(std::vector<CornerNoiseRun>& runs, const std::array<Vec2, 4>& bias);

/// The filter's Gauss-Markov corner model from the mode fit of `s` (camera at rate_hz): white per group; each tag's
/// own shift/scale offsets per axis less the part the tags share, its rotation offsets from the rotation group;
/// the shared offsets per axis (at least 1e-5 px, 0.1 frame). Throws ConfigError without a mode fit.
ekf::CornerNoiseOptions fitCornerNoiseModel(const CornerNoiseStats& s, double rate_hz);

/// A config file (`filter:` section) with that model and the update gate chi2_threshold, loadable by --config.
std::string cornerNoiseModelYaml(const ekf::CornerNoiseOptions& model, double chi2_threshold);

/// The statistics as one JSON object (the `corner_noise.json` format; NaN as null).
std::string cornerNoiseJson(const CornerNoiseStats& s);
/// The statistics as a few lines of text for a terminal.
std::string formatCornerNoise(const CornerNoiseStats& s);
/// Write every sample as CSV: `#sequence,frame,tag_id,corner,error_u_px,error_v_px,radial_u,radial_v,u_px,v_px`.
/// Throws InputError if the file cannot be written.
void writeCornerErrorsCsv(const std::vector<CornerNoiseRun>& runs, const std::string& path);

}  // namespace tagvio::eval
