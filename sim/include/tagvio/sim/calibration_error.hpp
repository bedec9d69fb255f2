#pragma once
/// @file calibration_error.hpp
/// A calibration that is wrong the way a real one is. The simulator renders and integrates with the true camera and
/// IMU; the calibration it writes (and hands to an estimator) differs from the truth by a CalibrationError:
///  - camera: fx, fy scaled by (1 + focal), cx, cy shifted, distortion coefficients shifted;
///  - camera-IMU extrinsics: written R_imu_cam = R_true Exp(extrinsic_rotation) (camera side), written p_imu_cam =
///    p_true + extrinsic_translation;
///  - time: each image is taken time_offset_s after the instant its stamp says (a camera-IMU time offset the written
///    timeshift_cam_imu misses);
///  - IMU intrinsics: the true sensor reads (I + diag(scale) + N) x, N strictly lower triangular (axis
///    non-orthogonality, the lower-triangular convention of Kalibr's `scale-misalignment` IMU model), while the
///    calibration assumes an ideal IMU (I).
/// Only cam0 is perturbed; a rig's further cameras are written with their true calibration.
#include <array>
#include <random>

#include "tagvio/core/geometry.hpp"

namespace tagvio::sim {

struct CalibrationError {
  double focal = 0.0;                          ///< written fx, fy = (1 + focal) x true [-]
  Vec2 principal_point_px = Vec2::Zero();      ///< written cx, cy - true [px]
  std::array<double, 4> distortion{};          ///< written - true coefficients (radtan k1 k2 p1 p2, equidistant k1..k4)
  Vec3 extrinsic_rotation = Vec3::Zero();      ///< written R_imu_cam = true R_imu_cam Exp(e) [rad]
  Vec3 extrinsic_translation = Vec3::Zero();   ///< written p_imu_cam - true [m]
  double time_offset_s = 0.0;                  ///< image taken this long after its stamp says [s]
  Vec3 gyro_scale = Vec3::Zero();              ///< true gyro scale factor error per axis [-]
  Vec3 gyro_misalignment = Vec3::Zero();       ///< N(1,0), N(2,0), N(2,1) of the gyro [rad]
  Vec3 accel_scale = Vec3::Zero();             ///< true accelerometer scale factor error per axis [-]
  Vec3 accel_misalignment = Vec3::Zero();      ///< N(1,0), N(2,0), N(2,1) of the accelerometer [rad]

  /// One standard deviation of each component for a good Kalibr calibration of a VI-Sensor-class rig (values and
  /// their sources in docs/architecture.md, "Calibration error").
  static CalibrationError kalibrTypical();
  /// Every component drawn from N(0, (scale x kalibrTypical())^2), independently.
  static CalibrationError draw(double scale, std::mt19937_64& rng);
  /// Component-wise sum.
  CalibrationError operator+(const CalibrationError& o) const;
  /// The true IMU's reading matrix (I + diag(scale) + N) of the gyro or the accelerometer.
  static Mat3 imuMatrix(const Vec3& scale, const Vec3& misalignment);
  /// Throws ConfigError naming the first component beyond a sane range (|focal| <= 0.5, |time_offset| <= 0.1 s,
  /// rotation <= 0.5 rad, translation <= 0.1 m, principal point <= 50 px, IMU terms <= 0.1).
  void validate() const;
};

}  // namespace tagvio::sim
