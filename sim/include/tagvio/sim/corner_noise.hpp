#pragma once
/// @file corner_noise.hpp
/// Calibration of the detector's corner noise from rendered data (issue 4 item 3).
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
///    sequence (Pearson, over all such pairs; 0 = white, as the EKF assumes);
///  - within a tag: correlation of the errors of two different corners of the same tag in the same frame (Pearson
///    over all 6 corner pairs of every matched tag; 0 = independent corners, as the EKF assumes), and the radial
///    bias, the mean of e . r (r: unit vector from the projected tag centre to the corner; > 0: the detected quad is
///    larger than the true one, which the filter reads as the tag being closer);
///  - across seeds: for the same (frame, tag, corner) detected in two sequences of different seeds (same motion,
///    different image noise), the seed-dependent part sqrt(var(e_a - e_b) / 2) and the part shared by every seed
///    sqrt(max(0, rms^2 - random^2)). A Monte Carlo over seeds samples only the first: the shared part is one
///    realisation common to all runs (noise-free images of a deterministic motion are identical for every seed).
/// The filter's sigma_px is the pooled RMS sqrt((rms_u^2 + rms_v^2) / 2): the EKF models corner errors as
/// zero-mean white noise, so the bias must be in the variance it is told (a smaller, robust value would make it
/// overconfident wherever the tails or the bias show up).
#include <cstdint>
#include <functional>
#include <limits>
#include <vector>

#include "tagvio/detector.hpp"
#include "tagvio/geometry.hpp"
#include "tagvio/sim/simulator.hpp"

namespace tagvio::sim {

/// One detected corner against its analytic projection.
struct CornerErrorSample {
  int sequence = 0;         ///< which simulated sequence (lag-1 pairs never cross sequences)
  int64_t frame = 0;        ///< frame index within the sequence (Simulator frame numbering, drops included)
  int tag_id = -1;          ///< tag id
  int corner = 0;           ///< corner index 0..3 (AprilTag order)
  Vec2 error_px = Vec2::Zero();  ///< detected - projected [px]
  Vec2 radial = Vec2::Zero();    ///< unit vector from the projected tag centre (mean of its 4 corners) to the corner
  Vec2 projected_px = Vec2::Zero();  ///< the projected ground-truth corner [px]
  /// This corner's two rows of the tag's mode basis ekf::cornerModeBasis at the projected corners (filled by
  /// collectCornerErrors; all zero when unknown, e.g. samples made by matchCorners alone)
  Eigen::Matrix<double, 2, 6> mode_rows = Eigen::Matrix<double, 2, 6>::Zero();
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
  long lag1_pairs = 0;             ///< consecutive-frame pairs per axis
  Vec2 within_tag_corr = Vec2::Zero();  ///< corner-to-corner correlation within one tag and frame, per axis [1]
  double radial_bias_px = 0;       ///< mean radial error e . r [px]
  double radial_sigma_px = 0;      ///< standard deviation of e . r [px]
  Vec2 random_sigma_px = Vec2::Constant(std::numeric_limits<double>::quiet_NaN());  ///< seed-dependent part [px]
  Vec2 shared_rms_px = Vec2::Constant(std::numeric_limits<double>::quiet_NaN());    ///< part common to seeds [px]
  long seed_pairs = 0;             ///< (frame, tag, corner) pairs seen in two sequences
  double filter_sigma_px = 0;      ///< sqrt((rms_u^2 + rms_v^2) / 2) [px]: the value for FilterConfig::sigma_px
  /// Integrated autocorrelation time per axis [frames]: tau = 1 + 2 sum_k rho_k over the frame lags k = 1, 2, ...
  /// up to the first rho_k <= 0 (at most 60), rho_k the correlation of one corner's error (about the mean) in
  /// frames j and j + k. The mean of n >> tau consecutive errors has variance sigma^2 tau / n, not sigma^2 / n.
  Vec2 autocorr_time = Vec2::Ones();
  /// The white-noise sigma a filter that uses every frame must assume to average these errors correctly:
  /// sqrt(mean over axes of (bias^2 + sigma^2 tau)) [px] (the bias, fully correlated, is not inflated: remove it)
  double correlated_sigma_px = 0;
  /// First-order Gauss-Markov fit of the autocorrelation over lags 1..20: rho_k ~ f phi^k, i.e. the error about
  /// the mean is white noise of variance (1 - f) sigma^2 plus a correlated part of variance f sigma^2 and correlation
  /// time -1 / ln(phi) frames (least squares over phi in (0, 1); both axes pooled). For
  /// FilterConfig::corner_offset_sigma_px = sqrt(f) sigma, corner_offset_time_s = frames / rate, and
  /// sigma_px = sqrt(bias^2 + (1 - f) sigma^2) (gm_white_sigma_px).
  double gm_fraction = 0;
  double gm_corr_frames = 0;
  double gm_offset_sigma_px = 0;
  double gm_white_sigma_px = 0;
  /// The same Gauss-Markov fit per group of the tag's image modes (FilterConfig corner_offset_model modes): per
  /// (sequence, frame, tag) with 4 corners, the error e (about the mean) in the orthonormal basis Q of
  /// ekf::cornerModeBasis at the projected corners: group 0 the shift/scale coordinates a = Q[:, 0:3]^T e, group 1
  /// the rotation ones Q[:, 3:6]^T e, group 2 the non-rigid rest e - Q Q^T e. Per group, the autocovariance per
  /// dimension c_k = E[x_j . x_{j+k}] / dim at frame lags k >= 1 (same sequence and tag, up to the first c_k <= 0,
  /// at most 60) is matched by A phi^k with the same lag-1 value (A phi = c_1) and the same sum (A phi / (1 - phi) =
  /// sum c_k, i.e. the same integrated autocorrelation time, which sets how a filter averages many frames):
  /// phi = 1 - c_1 / sum (within [0.1, 0.99]), A = min(c_1 / phi, var). The measured c_k are flat for a few frames
  /// and then fall, which a least-squares exponential overestimates in the tail (its sum was 1.8x the measured one).
  /// mode_offset_sigma_px = sqrt(A), mode_corr_frames = -1 / ln(phi), mode_white_sigma_px = sqrt(b2 + var - A)
  /// (var the lag-0 value, b2 the mean squared bias per axis), mode_lag1 the lag-1 correlation. Index: 0 shift/scale,
  /// 1 rotation, 2 non-rigid. Rendered corners: the shift/scale modes carry most of the correlation.
  Eigen::Vector3d mode_white_sigma_px = Eigen::Vector3d::Zero();
  Eigen::Vector3d mode_offset_sigma_px = Eigen::Vector3d::Zero();
  Eigen::Vector3d mode_corr_frames = Eigen::Vector3d::Zero();
  /// shift/scale part shared by the tags of one frame: sqrt of the mean product of two tags' shift/scale
  /// coordinates in the same frame, per dimension (0 when negative), and the number of tag pairs behind it
  double mode_common_sigma_px = 0.0;
  long mode_common_pairs = 0;
  /// The shared part per dimension (shift u, shift v, scale) with its own time: the cross-covariance of two
  /// different tags' coordinate at frame lags k (k = 0: the same frame; k >= 1 both orders), fitted as the
  /// per-tag groups above (A phi^k with the lag-1 value and the sum up to the first k with c_k <= 0; a dimension
  /// whose lag-1 value is <= 0 gets its lag-0 value as A with a 1-frame time). sigma = sqrt(A) (0 when the same-frame
  /// product is <= 0), frames = -1 / ln(phi).
  Eigen::Vector3d mode_common_sigmas_px = Eigen::Vector3d::Zero();
  /// The shift/scale group's fit per coordinate (u, v, scale) of each tag alone: lag-0 variance [px^2], Gauss-Markov
  /// sigma [px] and time [frames] (same fit as the groups). The coordinates differ: on the table renders the tags'
  /// own u part is larger and longer-lived than v's, which the tags of a frame share.
  Eigen::Vector3d mode_ss_var_px2 = Eigen::Vector3d::Zero();
  Eigen::Vector3d mode_ss_offset_sigmas_px = Eigen::Vector3d::Zero();
  Eigen::Vector3d mode_ss_corr_frames = Eigen::Vector3d::Zero();
  Eigen::Vector3d mode_common_frames = Eigen::Vector3d::Zero();
  Eigen::Vector3d mode_lag1 = Eigen::Vector3d::Zero();
  /// Tails: per quad q = sum over groups |x_g|^2 / (b2 + var_g), the 8-row chi-square of one tag's corners under
  /// that model (what the EKF's NIS is with a well-known state); its 99.9 % point (empirical, linear interpolation)
  /// and the number of quads. chi2_8(0.999) = 26.12 for Gaussian corners; rendered ones give ~44 (kurtosis ~5),
  /// so a Gaussian gate rejects ~4 % of correct detections.
  double mode_chi2_999 = 0;
  long mode_quads = 0;

  /// Detection rate: frames_with_detection / frames (NaN without frames).
  double detectionRate() const;
};

/// Statistics of samples (counts of frames and tags are left at zero; calibrateCornerNoise fills them).
/// Throws ConfigError if `samples` is empty.
CornerNoiseStats summariseCornerErrors(const std::vector<CornerErrorSample>& samples);

/// One tag view's corner error in the orthonormal coordinates of its mode basis (ekf::cornerModeBasis).
struct CornerModeSample {
  int sequence = 0;
  int64_t frame = 0;
  int tag_id = -1;
  Vec3 shift_scale = Vec3::Zero();  ///< shift u, shift v, radial scale [px]
  Vec3 rotation = Vec3::Zero();     ///< the tag's three rotations, shift/scale removed [px]
  Eigen::Matrix<double, 8, 1> rest = Eigen::Matrix<double, 8, 1>::Zero();  ///< non-rigid residual (2-dim subspace)
};

/// The mode coordinates of every complete quad (4 corners, mode rows known) of `samples`, with `bias_px` subtracted
/// from each corner error first; ordered by (sequence, frame, tag_id).
std::vector<CornerModeSample> cornerModeSamples(const std::vector<CornerErrorSample>& samples, const Vec2& bias_px);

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
CornerNoiseRun collectCornerErrors(Simulator& sim, int sequence, const CornerNoiseOptions& opts,
                                   const std::function<void(long)>& progress = {});

/// Counts of several runs summed, statistics of all their samples together.
CornerNoiseStats combineCornerRuns(const std::vector<CornerNoiseRun>& runs);

}  // namespace tagvio::sim
