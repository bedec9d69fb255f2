#pragma once
/// @file calibrate.hpp
/// Camera + IMU calibration from a recording of an AprilGrid board (`tagvio calibrate`), with no camera calibration
/// to start from. Three stages:
///  1. Intrinsics: the board's corners in up to CalibrateOptions::intrinsics_frames frames spread over the recording
///     (each with at least min_board_tags board tags) through OpenCV's planar calibration, pinhole-radtan
///     (k1 k2 p1 p2) and pinhole-equidistant (k1..k4); `model` picks one, or `auto` the equidistant fit only when its
///     RMS is below 0.95 times the radtan one.
///  2. Camera-IMU rotation and time offset from rotation rates: the board's PnP attitude in every such frame against
///     the gyro (RateLagMeter: the lag scan and the Kabsch fit of the rates). The translation starts at zero.
///  3. Joint refinement: the filter over the whole recording against the board as a fixed map, with the intrinsics,
///     the camera-IMU pose and the time offset in its state (filter intrinsics/extrinsics/time_offset.estimate, a
///     lever-arm prior of sigma_translation_m). Its final values and covariances are the calibration.
/// Throws CalibrationUndetermined when the data cannot determine something (too few board frames, too little
/// rotation, rotation about fewer than two axes), InputError / ConfigError for bad input.
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "tagvio/core/sensor.hpp"
#include "tagvio/core/tag_map.hpp"
#include "tagvio/health.hpp"
#include "tagvio/pipeline.hpp"

namespace tagvio {

/// The recording cannot determine a part of the calibration; what() says which and why.
class CalibrationUndetermined : public std::runtime_error {
 public:
  explicit CalibrationUndetermined(const std::string& what) : std::runtime_error(what) {}
};

struct CalibrateOptions {
  AprilGridBoard board;
  std::string model = "auto";       ///< radtan | equidistant | auto
  int intrinsics_frames = 60;       ///< frames for the intrinsics fit, evenly spread [-]
  int min_board_tags = 6;           ///< a board frame shows at least this many of its tags [-]
  double sigma_translation_m = 0.1; ///< the filter's prior sigma on the camera-IMU translation (started at 0) [m]
  /// Filter and detector settings (the library defaults unless given); calibrate switches the online calibration on.
  RunOptions run;
  std::function<void(const std::string&)> log;  ///< a line per stage; may be empty
};

/// One board frame's fit with the final calibration.
struct BoardFrameResidual {
  int64_t t_ns = 0;
  int tags = 0;
  double rms_px = 0.0;          ///< board PnP reprojection RMS per coordinate [px]
  std::vector<Vec2> corners_px, residuals_px;  ///< detected corners and detected - reprojected [px]
};

/// How far two calibrations of one camera are apart: where one direction in the IMU frame lands in the two
/// cameras' images (the ray of each pixel of a 16 px grid through `a`'s intrinsics and camera-IMU rotation, projected
/// through `b`'s), and the differences of their camera-IMU poses and time shifts.
struct CalibrationDifference {
  double ray_rms_px = 0, ray_max_px = 0;  ///< over the grid [px]
  double lever_arm_m = 0;                 ///< |p_imu_cam of a - of b| [m]
  double rotation_deg = 0;                ///< angle between their R_imu_cam [deg]
  double timeshift_s = 0;                 ///< a - b [s]
};
CalibrationDifference compareCalibrations(const Calibration& a, const Calibration& b);

struct CalibrationReport {
  Calibration calib;                 ///< the result (IMU noise as given)
  Eigen::VectorXd intrinsics_sigma;  ///< of calib.camera.intrinsics() [fx fy cx cy coeffs]
  Mat6 extrinsics_cov = Mat6::Zero();  ///< of T_imu_cam, tangent [dp [m]; dθ [rad]]
  double timeshift_sigma_s = 0.0;
  // stage 1
  int intrinsics_frames = 0;
  double rms_radtan_px = -1.0, rms_equidistant_px = -1.0;  ///< OpenCV fits' RMS (-1: failed)
  CameraModel initial_camera;        ///< the chosen fit
  // stage 2
  RateLagMeter::Result rates;
  double initial_timeshift_s = 0.0;
  // stage 3
  long frames = 0, board_frames = 0;
  double mean_nis = 0.0;
  std::vector<BoardFrameResidual> residuals;
  /// The result against the recording's own calibration, when it has one (set by the caller; calibration.json
  /// `against_recording`).
  std::optional<CalibrationDifference> against_recording;
};

/// Calibrate from a recording read to its end (`source`'s calibration gives the IMU noise, the image size and, for
/// the frame times, its timeshift_cam_imu; its camera intrinsics and T_imu_cam are not used).
CalibrationReport calibrateRig(SensorSource& source, const CalibrateOptions& options);

/// Writes DIR/camchain-imucam.yaml (Kalibr), DIR/cam0_sensor.yaml and DIR/imu0_sensor.yaml (EuRoC),
/// DIR/calibration.json (values, sigmas, each stage's figures), DIR/residuals.csv (per board frame) and
/// DIR/residuals.png (every corner's residual, magnified, where it lies in the image).
void writeCalibrationReport(const CalibrationReport& report, const std::string& dir);

}  // namespace tagvio
