#pragma once
/// @file pnp_baseline.hpp
/// The "no IMU" baseline: what a user does without an IMU is a PnP per frame against the tags'
/// known poses. This file gives that baseline and compares it with the filter on ground truth:
///  - per frame, the IMU pose in ref from the frame's detections and a KNOWN tag map (T_ref_tag of each tag);
///  - its position RMSE against ground truth;
///  - the velocity of central finite differences of the PnP positions against the true velocity, and the same RMS
///    for the filter's velocity estimate.
///
/// Two PnP variants (PnpBaselineMode):
///  - AllCorners: one general PnP (solvePointsPnp) over every corner of every detected tag of the map, the corners
///    placed in ref with the known tag poses. With a single tag in view the planar ambiguity of 4 coplanar points is
///    resolved by taking solveTagPnp's best solution instead. This is the strongest per-frame baseline (it uses the
///    whole map at once) and the one the tests assert against.
///  - PerTagMean: each tag's own IPPE PnP (solveTagPnp, lower-error solution) composed with its true pose gives one
///    IMU pose per tag; the frame's pose is their mean (arithmetic mean of positions, chordal mean of rotations).
///
/// Frames: T_ref_imu = (T_cam_ref)^-1 * T_imu_cam^-1, T_cam_ref from the PnP. Times on the IMU clock.
/// Finite differences: v_k = (p_{k+1} - p_{k-1}) / (t_{k+1} - t_{k-1}) for three consecutive PnP poses whose two
/// gaps are each at most max_gap_s; v_k is compared with the true velocity at t_k. Central differences are the less
/// noisy choice (noise sigma_p / (sqrt(2) dt) instead of sqrt(2) sigma_p / dt for forward ones), which makes the
/// baseline as favourable as it reasonably gets.
#include <cstdint>
#include <map>
#include <optional>
#include <vector>

#include "tagvio/eval/evaluation.hpp"
#include "tagvio/core/sensor.hpp"

namespace tagvio {

/// The detections of one camera frame, IMU-clock time.
struct RecordedFrame {
  int64_t t_ns = 0;                      ///< IMU clock [ns] (camera stamp + timeshift_cam_imu)
  std::vector<TagDetection> detections;  ///< raw distorted pixels (empty for frames with images)
};

/// A SensorSource wrapper that passes every event through unchanged and records the precomputed detections of each
/// camera frame (frames carrying only an image are recorded with no detections). Lets a baseline or a validation
/// use the very frames the estimator saw, in one pass.
class RecordingSource : public SensorSource {
 public:
  /// `inner` must outlive this wrapper.
  explicit RecordingSource(SensorSource& inner) : inner_(inner) {}
  const Calibration& calibration() const override { return inner_.calibration(); }
  std::optional<SensorEvent> next() override;
  std::string describe() const override { return inner_.describe(); }
  long sizeHint() const override { return inner_.sizeHint(); }
  /// Every frame seen so far, in order.
  const std::vector<RecordedFrame>& frames() const { return frames_; }

 private:
  SensorSource& inner_;
  std::vector<RecordedFrame> frames_;
};

enum class PnpBaselineMode { AllCorners, PerTagMean };

struct PnpBaselineOptions {
  PnpBaselineMode mode = PnpBaselineMode::AllCorners;
  double sigma_px = 1.0;            ///< corner noise for the PnP covariance (does not change the solution) [px]
  double max_rms_px = 5.0;          ///< frames whose PnP reprojection RMS exceeds this are dropped [px]
  int min_tags = 1;                 ///< frames with fewer known tags in view are skipped [-]
  double default_tag_size = 0.088;  ///< size of a tag not in tag_sizes [m]
  std::map<int, double> tag_sizes;  ///< per-id tag sizes [m]
};

/// One per-frame PnP estimate of the IMU pose.
struct PnpBaselinePose {
  int64_t t_ns = 0;        ///< IMU clock [ns]
  Pose T_ref_imu;          ///< IMU pose in ref [m]
  int n_tags = 0;          ///< tags used
  double rms_px = 0.0;     ///< reprojection RMS of the solution [px] (AllCorners; mean over tags for PerTagMean)
};

/// PnP of one frame against the known map `T_ref_tag` (tags not in the map are ignored). std::nullopt if fewer
/// than min_tags known tags are in view, the solver fails or the RMS exceeds max_rms_px.
/// Throws ConfigError for sigma_px <= 0 or a non-positive tag size.
std::optional<PnpBaselinePose> pnpImuPose(const RecordedFrame& frame, const std::map<int, Pose>& T_ref_tag,
                                          const Calibration& calib, const PnpBaselineOptions& opts);

/// pnpImuPose over every frame; frames without a solution are left out.
std::vector<PnpBaselinePose> pnpBaselineTrajectory(const std::vector<RecordedFrame>& frames,
                                                   const std::map<int, Pose>& T_ref_tag, const Calibration& calib,
                                                   const PnpBaselineOptions& opts);

/// Baseline against filter, both against ground truth in ref.
struct PnpComparison {
  int n_pnp = 0;                  ///< PnP poses compared with ground truth [-]
  int n_fd = 0;                   ///< finite-difference velocities compared [-]
  int n_filter = 0;               ///< filter states compared [-]
  double pnp_pos_rmse = 0;        ///< PnP position RMSE [m]
  double pnp_rot_rmse_deg = 0;    ///< PnP orientation RMSE [deg]
  double pnp_fd_vel_rmse = 0;     ///< RMSE of central finite-difference PnP velocities [m/s]
  double filter_pos_rmse = 0;     ///< filter position RMSE [m]
  double filter_rot_rmse_deg = 0; ///< filter orientation RMSE [deg]
  double filter_vel_rmse = 0;     ///< filter velocity RMSE [m/s]
  double posRatio() const { return filter_pos_rmse / pnp_pos_rmse; }   ///< filter / PnP position RMSE [-]
  double velRatio() const { return pnp_fd_vel_rmse / filter_vel_rmse; }  ///< PnP-FD / filter velocity RMSE [-]
};

/// Compare the baseline and the filter's per-frame states with ground truth already in ref
/// (eval::toReferenceFrame), no alignment. Only instants at or after t_from_ns count, and the filter is evaluated at
/// the same frames as the PnP (states whose time matches a PnP pose), so both see the same frames.
/// `max_gap_s`: largest gap between neighbours of a central difference [s].
/// Throws InputError if nothing can be compared.
PnpComparison comparePnpWithFilter(const std::vector<PnpBaselinePose>& pnp, const std::vector<EstState>& filter,
                                   const std::vector<GtState>& gt_ref, int64_t t_from_ns = INT64_MIN,
                                   double max_gap_s = 0.075);

}  // namespace tagvio
