#pragma once
/// @file real_eval.hpp
/// Validation on real data with a known board but no trajectory ground truth: the estimator runs
/// with the tag map UNKNOWN at the start, and its result is compared with the board afterwards.
///
///  (a) Map: ONE rigid SE(3) alignment T_board_ref of the whole estimated map, fitted on the tag centres
///      (alignSE3, Horn/Umeyama, no scale): b_i ~ T_board_ref * p_ref_tag_i. Tag-position error of tag i =
///      |T_board_ref * p_ref_tag_i - p_board_tag_i|; tag-rotation error = angle of
///      R_board_tag_i^T (R_board_ref R_ref_tag_i). Both as RMS over the tags (and max).
///  (b) Consistency: mean NIS of the accepted 8-row tag updates (chi2_8 has mean 8). The mean over accepted updates
///      is truncated by the gate; the mean over all attempts and the gated fraction are reported with it.
///  (c) Trajectory: per frame, a PnP over every visible corner of the known board (solvePointsPnp) gives
///      T_board_cam_pnp; the estimate gives T_board_cam_est = T_board_ref * T_ref_imu * T_imu_cam (calibrated
///      extrinsics). Reported: RMS of |p_est - p_pnp| [m] over the frames with both, and the rotation RMS.
///  The board-PnP residuals also measure the corner noise of the data: for N points and 6 pose parameters the
///  unbiased per-coordinate estimate is sigma^2 = sum |r|^2 / (2N - 6), pooled over frames. This is the honest value
///  of the filter's update.sigma_px for a filter that trusts the calibration (it contains the calibration's own
///  residual model error, as the filter sees it).
#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "tagvio/eval/evaluation.hpp"
#include "tagvio/filter/tag_ekf.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/eval/pnp_baseline.hpp"
#include "tagvio/io/sources.hpp"
#include "tagvio/core/tag_map.hpp"

namespace tagvio {

/// Error of one tag after the map alignment.
struct TagAlignmentError {
  int id = -1;
  double pos_error_m = 0;     ///< [m]
  double rot_error_deg = 0;   ///< [deg]
};

/// (a) the estimated map against the board.
struct MapAlignment {
  int n_tags = 0;               ///< tags in both the estimate and the board [-]
  Pose T_board_ref;             ///< the one rigid alignment (ref -> board)
  double pos_rms_m = 0, pos_max_m = 0;        ///< tag-centre errors [m]
  double rot_rms_deg = 0, rot_max_deg = 0;    ///< tag-rotation errors [deg]
  /// Diagnostic only (the errors above use no scale): least-squares scale of the aligned estimated centres about
  /// their mean against the board's, sum (e_i . b_i) / sum |b_i|^2 with both centred [-]. 1 = same size.
  double scale = 1.0;
  std::vector<TagAlignmentError> tags;
};

/// Align `est` (T_ref_tag) to the board's tag poses (T_board_tag) with one SE(3) fitted on the centres of the tags
/// both contain. Throws InputError with fewer than 3 common tags.
MapAlignment alignMapToBoard(const TagMap& est, const std::map<int, Pose>& board_tags);

/// (b) NIS of tag updates.
struct NisSummary {
  long attempts = 0, accepted = 0, gated = 0;  ///< update attempts, accepted, rejected by the gate [-]
  double mean_accepted = 0;     ///< mean NIS of accepted updates [-]
  double mean_all = 0;          ///< mean NIS of all attempts [-]
  double median_accepted = 0;   ///< [-]
  double frac_in_band = 0;      ///< fraction of accepted updates inside the single-shot 95 % band [2.18, 17.53] [-]
};
/// Updates at or after t_from_ns only.
NisSummary summariseNis(const std::vector<UpdateRecord>& updates, int64_t t_from_ns = INT64_MIN);

/// Options of the per-frame board PnP.
struct BoardPnpOptions {
  int min_tags = 4;           ///< frames with fewer board tags in view are skipped [-]
  double max_rms_px = 3.0;    ///< solutions with a larger reprojection RMS are dropped [px]
  double sigma_px = 1.0;      ///< only scales the PnP covariance [px]
};

/// One frame's board PnP.
struct BoardPnpFrame {
  int64_t t_ns = 0;        ///< IMU clock [ns]
  Pose T_board_cam;        ///< camera in board [m]
  int n_points = 0;        ///< corners used [-]
  double rms_px = 0;       ///< reprojection RMS per point (2-D) [px]
  double sum_sq_px = 0;    ///< sum of squared residual components [px^2]
  /// covariance of T_board_cam.p [m^2]: the PnP's (J^T J)^-1 scaled by the frame's own residual variance
  /// sum_sq_px / (2 n_points - 6), i.e. how well this frame's corners alone fix the camera position
  Mat3 cov_p = Mat3::Zero();
};

/// Board PnP of every frame that passes the options' filters.
std::vector<BoardPnpFrame> boardPnp(const std::vector<RecordedFrame>& frames,
                                    const std::map<int, std::array<Vec3, 4>>& board_corners, const CameraModel& cam,
                                    const BoardPnpOptions& opts);

/// Corner noise measured by the board PnP.
struct PnpResidualStats {
  int frames = 0;
  long points = 0;
  double sigma_px = 0;        ///< pooled per-coordinate sigma, sqrt(sum r^2 / sum (2N - 6)) [px]
  double mean_rms_px = 0;     ///< mean over frames of the per-point RMS [px]
  double median_rms_px = 0, p90_rms_px = 0, max_rms_px = 0;  ///< the same per-frame RMS: median, 90 %, max [px]
  /// The noise against the body rate |w| at the frame (motion blur): the per-frame sigma^2 = sum r^2 / (2N - 6)
  /// fitted as sigma0^2 + (per_radps |w|)^2 (least squares weighted by 2N - 6; both terms >= 0). These are
  /// update.sigma_px and update.sigma_px_per_radps for this camera. rate_frames: frames with a rate (0: no fit).
  int rate_frames = 0;
  double sigma0_px = 0;       ///< [px]
  double per_radps_px = 0;    ///< [px / (rad/s)]
};
/// The pooled statistics; with `states` (frame-time estimates) also the fit against their body rate.
PnpResidualStats pnpResidualStats(const std::vector<BoardPnpFrame>& pnp, const std::vector<EstState>& states = {});

/// The board's pitch as its images measure it, from the board PnP alone (no IMU, no filter): every tag's centre moved
/// to `pitch_scale` times its place on the board (about the board origin), its own size unchanged, and the scale
/// that minimises the pooled PnP residual found by golden-section search in [0.95, 1.05]. Two things give a scale
/// other than 1 and look alike here: a print whose spacing differs from the target file's, and corners that sit
/// off along each tag's diagonals (a detector's inward or outward bias), since both change the tags' size against
/// their spacing in the image.
struct BoardPitch {
  int frames = 0;               ///< frames used (every `stride`-th board PnP frame) [-]
  double pitch_scale = 1.0;     ///< the best scale of the tag centres' positions [-]
  double sigma_nominal_px = 0;  ///< pooled per-coordinate PnP residual with the board as given [px]
  double sigma_fitted_px = 0;   ///< the same at pitch_scale [px]
};
BoardPitch measureBoardPitch(const std::vector<RecordedFrame>& frames,
                             const std::map<int, std::array<Vec3, 4>>& board_corners, const CameraModel& cam,
                             const BoardPnpOptions& opts, int stride = 4);

/// (c) estimated camera trajectory against the board PnP.
struct TrajectoryAgreement {
  int n = 0;                    ///< frames compared [-]
  double pos_rms_m = 0, pos_max_m = 0;  ///< camera position differences [m]
  double rot_rms_deg = 0;       ///< camera rotation differences [deg]
  /// The same over the frames whose board PnP fixes the camera position to kSureReferenceSigmaM or better (1 sigma of
  /// its own covariance, BoardPnpFrame::cov_p): the board PnP of a blurred frame, or of a few tags in a corner of the
  /// image, is itself uncertain by centimetres, and a difference there does not tell which of the two is off.
  int n_sure = 0;
  double sure_pos_rms_m = 0, sure_pos_max_m = 0;
};
/// Board-PnP position sigma below which the reference counts as sure: a tenth of the 30 mm excursion bound [m].
constexpr double kSureReferenceSigmaM = 0.003;
/// Frames are matched by time (the estimator's states are stamped at frame times); states before t_from_ns are
/// skipped. `time_offset_ns` is added to the PnP times before matching by interpolation of the estimate (0: exact
/// match; non-zero: linear/slerp interpolation between states, for time-offset diagnosis).
TrajectoryAgreement compareTrajectory(const std::vector<EstState>& states, const Pose& T_board_ref,
                                      const Pose& T_imu_cam, const std::vector<BoardPnpFrame>& pnp,
                                      int64_t t_from_ns = INT64_MIN, int64_t time_offset_ns = 0);

/// Targets of the real-data validation (`tagvio validate`).
struct RealTargets {
  double tag_pos_rms_m = 0.002;   ///< [m]
  double tag_rot_rms_deg = 0.3;   ///< [deg]
  double nis_min = 4.0, nis_max = 16.0;  ///< mean NIS band (8 rows) [-]
  double traj_rms_m = 0.01;       ///< [m]
};

/// All figures of one validation run.
struct RealValidation {
  std::string failure;          ///< non-empty if the run diverged (filter failure, NaN, covariance not PD)
  int n_states = 0;             ///< frames with an estimate [-]
  long frames = 0;              ///< frames in the recording [-]
  int tags_estimated = 0;       ///< tags in the final map (reference included) [-]
  MapAlignment map;
  NisSummary nis;
  PnpResidualStats residuals;   ///< corner noise from the board PnP
  std::vector<BoardPnpFrame> pnp_frames;  ///< the board PnP of every frame it was made for
  BoardPitch pitch;             ///< the board's pitch as the images measure it (diagnostic)
  long reinitialisations = 0;   ///< tag re-initialisations of the run (FilterCounters) [-]
  TrajectoryAgreement trajectory;
  Vec3 final_gyro_bias = Vec3::Zero();   ///< [rad/s]
  Vec3 final_accel_bias = Vec3::Zero();  ///< [m/s^2]
  bool diverged() const { return !failure.empty(); }
  /// Targets missed, as readable lines (empty = all met).
  std::vector<std::string> misses(const RealTargets& t = {}) const;
};

/// Evaluate a finished run against the board. `frames` are the frames the run saw (RecordingSource); `calib` the
/// source's calibration. Checks every state for NaN and a positive-definite pose covariance.
RealValidation validateAgainstBoard(const RunResult& run, const std::vector<RecordedFrame>& frames,
                                    const std::map<int, Pose>& board_tags,
                                    const std::map<int, std::array<Vec3, 4>>& board_corners, const Calibration& calib,
                                    const BoardPnpOptions& pnp_opts = {});

/// Run the estimator on a corner-CSV recording with the map unknown and validate it (a filter failure is caught and
/// reported in RealValidation::failure). `run_out`, if given, receives the run.
RealValidation runRealValidation(CornerCsvSource& source, const RunOptions& opts,
                                 const BoardPnpOptions& pnp_opts = {}, RunResult* run_out = nullptr);

/// A readable report of the figures against the targets.
std::string formatRealValidation(const RealValidation& v, const RealTargets& t = {});

}  // namespace tagvio
