#pragma once
/// @file tag_measurement.hpp
/// The measurement model of one detected tag: its 4 corners (8 rows) predicted from a state, with the Jacobian
/// blocks and the corner covariance. A pure function of the state: it never changes the filter, so an update may
/// evaluate it anywhere (docs/filter.md, "Tag measurement").
#include <Eigen/Core>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/sensor.hpp"
#include "tagvio/filter/corner_noise_model.hpp"
#include "tagvio/filter/state.hpp"
#include "tagvio/filter/update.hpp"
#include "tagvio/frontend/corner_prediction.hpp"

namespace tagvio::ekf {

using Mat8 = Eigen::Matrix<double, 8, 8>;

/// Prediction and linearisation of one tag's corners.
struct TagMeasurement {
  bool valid = false;   ///< false if a corner is predicted behind the camera
  Vec8 z = Vec8::Zero();  ///< predicted corners [px]
  Vec8 r = Vec8::Zero();  ///< measured - predicted [px]
  Mat8x6 H_imu = Mat8x6::Zero();   ///< w.r.t. the IMU pose [dp; dθ] (error-state columns 0..5)
  Mat8x6 H_tag = Mat8x6::Zero();   ///< w.r.t. the tag pose, at column tag_col (unused when the tag is fixed)
  Mat8x6 H_extr = Mat8x6::Zero();  ///< w.r.t. T_imu_cam, at column extr_col (unused when not estimated)
  int tag_col = -1;
  int extr_col = -1;
  /// w.r.t. the intrinsics [fx fy cx cy distortion...] at intr_col (-1 when not estimated)
  Eigen::Matrix<double, 8, Eigen::Dynamic> H_intr;
  int intr_col = -1;
  /// With an estimated time offset dt (td_col >= 0): the corners are those of the IMU pose extrapolated to the
  /// frame's true time t + dt, so they also depend on the velocity, the gyro bias and dt
  Eigen::Matrix<double, 8, 3> H_vel = Eigen::Matrix<double, 8, 3>::Zero();
  Eigen::Matrix<double, 8, 3> H_gyro_bias = Eigen::Matrix<double, 8, 3>::Zero();
  Vec8 H_td = Vec8::Zero();
  int td_col = -1;
  /// With an estimated tag size scale s (scale_col >= 0): the corners w.r.t. s, the tag's corner points moving
  /// along R_ref_tag times their configured position in the tag
  Vec8 H_scale = Vec8::Zero();
  int scale_col = -1;
  /// Gauss-Markov corner model: the tag's mode basis Q = d z / d c_tag (at column offset_col, -1 without the
  /// tag's offsets) and its first three columns d z / d g (at shared_col, -1 without shared offsets)
  Eigen::Matrix<double, 8, 6> Q = Eigen::Matrix<double, 8, 6>::Zero();
  int offset_col = -1;
  int shared_col = -1;
  Mat8 R = Mat8::Identity();  ///< white corner covariance [px^2]

  /// The Jacobian by its nonzero column blocks, in the state's layout (the update's input).
  BlockJacobian jacobian() const;
};

/// Options of the tag measurement and its update (YAML `filter: update:`).
struct TagUpdateOptions {
  /// Corner noise, white, per coordinate in the raw image: R = sigma_px^2 I8 [px].
  double sigma_px = 1.0;
  /// Growth of the corner noise with the body rate (motion blur): sigma_px^2 + (sigma_px_per_radps |w|)^2 per
  /// coordinate, w the bias-corrected gyro at the frame [px / (rad/s)]; 0 = none. `tagvio validate` measures it on
  /// a board recording.
  double sigma_px_per_radps = 0.0;
  /// Chi-square gate on the NIS of one 8-row tag update [-]: the 99.9 % point of the calibrated views of the default
  /// corner model (heavier-tailed than chi2_8, whose 99.9 % point, 26.12, fits white Gaussian corners).
  double chi2_threshold = 42.32;
  /// Gated updates of one tag in a row after which it is re-initialised (or the pose re-seeded) [-]: at least this
  /// many, and for an estimated tag rejections_per_view times its accepted updates.
  int max_consecutive_rejections = 3;
  /// [-] (0: the fixed limit alone)
  double rejections_per_view = 0.1;
  /// Re-initialisations of one estimated tag after which it is taken out of the state and its detections no
  /// longer update [-]: a tag the other tags keep outvoting is inconsistent with them (its configured size is
  /// wrong, it is loose, its id is printed twice), or its detections are bad for a while; it comes back once its
  /// views agree again (TagEkf::disabledTags). A tag bumped once is re-initialised once and stays.
  int max_tag_reinitialisations = 3;
  /// Corners must lie at least this far inside the image to be used [px].
  double image_margin_px = 2.0;
  /// Systematic inward bias of the detector's corners [px], within [-5, 5]: every corner is moved this far
  /// outward from its detection's corner centroid before any use (docs/filter.md, "Tag measurement"). 0 = trust
  /// the detector.
  double corner_bias_px = 0.0;
};

/// The IMU pose at the frame's true time t + dt (dt = x.timeOffset()), extrapolated from the mean's pose at t with
/// the velocity and the body rate w = gyro - b_g (`gyro`: the measured rate at the frame): (p + v dt, R Exp(w dt)).
/// J: its tangent w.r.t. the error state's pose (6x6), velocity (6x3), gyro bias (6x3) and dt (6x1) blocks (each
/// may be null).
Pose poseAtFrame(const StateMean& x, const Vec3& gyro, Mat6* J_pose = nullptr,
                 Eigen::Matrix<double, 6, 3>* J_vel = nullptr, Eigen::Matrix<double, 6, 3>* J_gyro_bias = nullptr,
                 Vec6* J_td = nullptr);

/// A further camera of the rig (cam1, cam2, ...): its calibrated model and its pose in cam0, T_cam0_cam. Its
/// extrinsics follow cam0's (estimated or calibrated) as T_imu_cam = T_imu_cam0 * T_cam0_cam, so an online
/// extrinsics estimate moves every camera of the rig together; its intrinsics are the calibration's; it shares the
/// time offset (the cameras of a rig are triggered together). With the Gauss-Markov model its views take
/// CornerNoiseOptions::camera_offset_correlation (rho) times cam0's offset states, and (1 - rho^2) of the offsets'
/// stationary covariance as white noise (all of it for a tag without offset states).
struct SecondaryCamera {
  CameraModel camera;
  Pose T_cam0_cam;
};

/// Predict the corners of `det` from the mean x: the projection plus, with the Gauss-Markov corner model, the
/// offsets in x (Q c_tag + Q_s g). The tag's pose is x's if it is estimated, else `fixed_pose` (a tag of a fixed
/// map or the reference tag). `size`: the tag's edge [m], the estimated scale x.tagScale() included. The camera is x.camera() when x estimates the intrinsics,
/// else `cam`; with an estimated time offset the IMU pose is poseAtFrame().
/// `gyro`: the measured rate at the frame [rad/s]; the body rate gyro - b_g drives the time offset's extrapolation
/// and, at its norm, the blur term of the noise model. `other`: the view is of that camera instead of cam0.
TagMeasurement measureTag(const StateMean& x, const CameraModel& cam, const TagDetection& det, const Pose& fixed_pose,
                          double size, const CornerNoiseModel& noise, const Vec3& gyro = Vec3::Zero(),
                          const SecondaryCamera* other = nullptr);

}  // namespace tagvio::ekf
