#pragma once
/// @file startup.hpp
/// How the filter starts (docs/filter.md, "Start-up"): at the first unambiguous, well-determined view of the
/// anchor tag (the future reference tag, or a tag of a loaded map), the IMU pose from its PnP, gravity from the
/// accelerometer; with a batch window, the start state is instead solved over the window's views of known tags
/// and IMU, and the filter starts at the window's last frame.
#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <set>
#include <vector>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/sensor.hpp"
#include "tagvio/core/tag_map.hpp"
#include "tagvio/filter/corner_noise_model.hpp"
#include "tagvio/filter/propagation.hpp"
#include "tagvio/filter/state.hpp"

namespace tagvio::ekf {

/// Options of the start-up and the initial uncertainty (YAML `filter: startup:`).
struct StartupOptions {
  /// Window of accelerometer samples averaged for the initial gravity direction [s].
  double gravity_window_s = 0.2;
  /// Initial velocity sigma per axis [m/s] (also the velocity prior of a re-seeded pose).
  double sigma_velocity = 1.0;
  /// Initial accelerometer bias sigma per axis [m/s^2].
  double sigma_accel_bias = 0.1;
  /// Initial gyroscope bias sigma per axis [rad/s].
  double sigma_gyro_bias = 0.01;
  /// Floor of the initial gravity-direction sigma per tilt axis [rad].
  double sigma_gravity_min = 0.005;
  /// Mean motion acceleration over the gravity window, sigma per horizontal axis [m/s^2] (0: start at rest).
  double sigma_motion_accel = 0.5;
  /// Wait for an anchor view whose PnP attitude sigma (RMS of 3 axes) is below this [rad]; 1 rad sets no limit.
  double anchor_max_rot_sigma = 1.0;
  /// After this long without such a view, accept one within 1.5x (doubling per further period) of the best seen
  /// so far [s]; 0 = wait for ever.
  double anchor_max_wait_s = 0.0;
  /// Batch start-up window [s], within [0, 10]; 0 = start from the single anchor view.
  double window_s = 0.0;
};

/// What the filter knows about tags before it starts: the reference tag, a loaded map.
struct KnownTags {
  int reference_id = -1;              ///< -1: the first tag seen
  bool have_map = false;
  std::map<int, Pose> fixed;          ///< fixed-map tags (and, once chosen, the reference tag as identity)
  std::vector<TagMapEntry> priors;    ///< map tags that enter the state with their covariance
};

/// The start: the state at the start frame and what of that frame's detections is already used.
struct StartResult {
  EkfState state;
  int64_t t_ns = 0;            ///< the start frame
  int reference_id = -1;       ///< the reference tag chosen
  std::set<int> used_ids;      ///< detections of that frame already used by the start (the others are updates or new tags)
  std::map<int, int> views;    ///< views of known tags the start used, per id
  Vec3 body_rate = Vec3::Zero();  ///< gyro - b_g at the start [rad/s]
  bool from_window = false;
};

/// Decides when the filter starts and with what state. Fed every IMU sample and frame until it returns a start.
class StartUp {
 public:
  using SizeOf = std::function<double(int)>;
  using Usable = std::function<bool(const TagDetection&)>;
  /// gravity [m/s^2]; imu_rate_hz: nominal IMU rate (integration steps of at most one period)
  /// extrinsics, intrinsics, time_offset, tag_size: which calibration blocks the started state estimates
  StartUp(const CameraModel& cam, const Pose& T_imu_cam, double gravity, double imu_rate_hz,
          const StartupOptions& options, const ExtrinsicsOptions& extrinsics, const CornerNoiseModel& noise,
          double pnp_ambiguity_px, const IntrinsicsOptions& intrinsics = {}, const TimeOffsetOptions& time_offset = {},
          const TagSizeOptions& tag_size = {})
      : cam_(cam), T_imu_cam_(T_imu_cam), gravity_(gravity), imu_rate_hz_(imu_rate_hz), opt_(options),
        extr_(extrinsics), intr_(intrinsics), td_(time_offset), size_(tag_size), noise_(noise),
        ambiguity_px_(pnp_ambiguity_px) {}

  void addImu(const ImuSample& s);
  /// The corner-noise model in force (its scale is measured online); the views' PnP uses its single-view sigma.
  void setNoise(const CornerNoiseModel& noise) { noise_ = noise; }
  /// A frame before the start. Returns the start when this frame starts the filter. size_of: a tag's edge [m];
  /// usable: whether a detection's corners may be used.
  std::optional<StartResult> addFrame(int64_t t_ns, const std::vector<TagDetection>& dets, KnownTags& known,
                                      SizeOf size_of, Usable usable);

  long anchorViews() const { return anchor_views_; }
  double bestAnchorRotSigma() const { return best_anchor_rot_sigma_; }
  bool anchorWaitExpired() const { return wait_expired_; }

 private:
  struct WindowFrame {
    int64_t t_ns = 0;
    std::vector<TagDetection> dets;
  };
  double anchorLimit(int64_t t_ns) const;
  const TagDetection* chooseAnchor(int64_t t_ns, const std::vector<TagDetection>& dets, const KnownTags& known,
                                   double max_rot_sigma, Pose* T_cam_tag, Mat6* Sigma);
  bool accelWindow(int64_t t_ns, Vec3* a_mean, double* spread2) const;
  double gravitySigma(const Vec3& a_mean, double spread2) const;
  ImuNominal startGuess(const Pose& T_ref_anchor, const Pose& T_cam_anchor, const Vec3& a_mean) const;
  std::optional<StartResult> singleView(int64_t t_ns, const std::vector<TagDetection>& dets, KnownTags& known,
                                        double anchor_limit);
  std::optional<StartResult> window(int64_t t_ns, const std::vector<TagDetection>& dets, KnownTags& known);
  bool solveWindow(const std::map<int, Pose>& known, const ImuNominal& guess, double gravity_sigma, ImuNominal* x_end,
                   Mat17* P_end, double* cost) const;

  CameraModel cam_;
  Pose T_imu_cam_;
  double gravity_;
  double imu_rate_hz_;
  StartupOptions opt_;
  ExtrinsicsOptions extr_;
  IntrinsicsOptions intr_;
  TimeOffsetOptions td_;
  TagSizeOptions size_;
  /// a view's single-view corner sigma [px]
  double sigmaPx(const TagDetection& d) const { return noise_.singleViewSigma(0.0, tagSidePx(d.corners_px)); }

  CornerNoiseModel noise_;
  double ambiguity_px_;
  SizeOf size_of_;  ///< set by each addFrame call
  Usable usable_;

  std::vector<ImuSample> imu_;         ///< recent samples (gravity window, batch window)
  /// solveWindow puts every frame at its stamp plus this [ns]: 0, except for the batch's derivative over the time
  /// offset (a frame stamped t taken at t + dt)
  int64_t frame_shift_ns_ = 0;
  std::vector<WindowFrame> frames_;    ///< the batch window, oldest first
  double window_anchor_limit_ = 0.0;   ///< anchor limit in force when the window opened
  int64_t first_anchor_view_ns_ = -1;  ///< first unambiguous view of an eligible anchor (start of the wait)
  int64_t last_counted_ns_ = -1;       ///< frame last counted in anchor_views_ (the window re-reads frames)
  long anchor_views_ = 0;
  double best_anchor_rot_sigma_ = -1.0;
  bool wait_expired_ = false;
};

}  // namespace tagvio::ekf
