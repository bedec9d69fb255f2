#pragma once
/// @file sensor.hpp
/// The one sensor interface. Every source — in-process simulation, EuRoC/ASL folders, per-frame corner CSVs,
/// ROS bags, live VI-Sensor streams — produces one time-ordered stream of SensorEvents plus a Calibration.
/// The estimator consumes only this; it cannot tell what feeds it.
///
/// Time: int64 nanoseconds on the IMU clock. Camera stamps are given on the camera clock as recorded; with
/// Kalibr's `timeshift_cam_imu` = t_imu - t_cam, the IMU-clock time of a frame is t_cam + timeshift_cam_imu.
#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include <opencv2/core.hpp>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/geometry.hpp"

namespace tagvio {

/// One IMU sample in the IMU frame ("imu", the body frame).
struct ImuSample {
  int64_t t_ns = 0;          ///< IMU clock [ns]
  Vec3 gyro = Vec3::Zero();  ///< angular rate of imu w.r.t. world, in imu [rad/s]
  Vec3 accel = Vec3::Zero(); ///< specific force (a - g) in imu [m/s^2]; at rest reads +9.81 up
};

/// Four detected corners of one tag. Corner i corresponds to AprilTag's p[i]:
/// 0 bottom-left, 1 bottom-right, 2 top-right, 3 top-left of the tag as printed.
struct TagDetection {
  int id = -1;
  std::array<Vec2, 4> corners_px;  ///< raw (distorted) image pixels, OpenCV convention (pixel centre at integers)
  double decision_margin = 0.0;    ///< AprilTag decision margin (0 when unknown)
  int hamming = 0;                 ///< corrected bits
  int camera = 0;                  ///< the camera that saw it (Calibration::numCameras(); 0 = cam0)
};

/// One camera frame: an image to detect on, or detections already made (replayed corner CSVs).
struct CameraFrame {
  int64_t t_ns = 0;                        ///< camera clock [ns]
  cv::Mat image;                           ///< CV_8UC1 raw image; empty when only detections are given
  std::optional<std::vector<TagDetection>> detections;  ///< precomputed detections, if any
  std::string source_name;                 ///< e.g. the PNG path, for error messages
  int camera = 0;                          ///< which camera of the rig (0 = cam0, k = Calibration::extra_cameras[k-1])
};

using SensorEvent = std::variant<ImuSample, CameraFrame>;

/// IMU noise, Kalibr continuous-time convention.
struct ImuNoise {
  double gyro_noise = 1.6968e-4;  ///< gyroscope white noise density [rad/s/sqrt(Hz)]
  double gyro_walk = 1.9393e-5;   ///< gyroscope bias random walk [rad/s^2/sqrt(Hz)]
  double accel_noise = 2.0e-3;    ///< accelerometer white noise density [m/s^2/sqrt(Hz)]
  double accel_walk = 3.0e-3;     ///< accelerometer bias random walk [m/s^3/sqrt(Hz)]
  double rate_hz = 200.0;         ///< nominal sample rate [Hz]
};

/// One camera of a rig: intrinsics, pose in the IMU frame, clock shift.
struct CameraCalibration {
  CameraModel camera;              ///< intrinsics and distortion
  Pose T_imu_cam;                  ///< camera pose in the IMU frame (EuRoC T_BS)
  double timeshift_cam_imu = 0.0;  ///< t_imu = t_cam + shift [s] (Kalibr)
};

/// Camera + IMU calibration of a rig: cam0 (the primary camera, which the filter starts from and calibrates online)
/// and any further cameras, cam1, cam2, ...
struct Calibration {
  CameraModel camera;              ///< intrinsics and distortion of cam0
  Pose T_imu_cam;                  ///< camera pose in the IMU frame (EuRoC T_BS of cam0)
  double timeshift_cam_imu = 0.0;  ///< t_imu = t_cam + shift [s] (Kalibr), cam0
  double camera_rate_hz = 20.0;    ///< nominal frame rate [Hz]
  ImuNoise imu;                    ///< IMU noise densities
  double gravity = 9.81007;        ///< magnitude of gravity [m/s^2]
  std::vector<CameraCalibration> extra_cameras;  ///< cam1, cam2, ... (empty: a monocular rig)

  int numCameras() const { return 1 + static_cast<int>(extra_cameras.size()); }
  /// Camera k (0 = cam0); throws ConfigError for k outside [0, numCameras()).
  CameraCalibration cameraCalibration(int k) const;
};

/// A source of sensor events in non-decreasing time order (IMU clock, frames shifted by timeshift_cam_imu).
class SensorSource {
 public:
  virtual ~SensorSource() = default;
  virtual const Calibration& calibration() const = 0;
  /// Next event, or std::nullopt at the end. Throws InputError on malformed input.
  virtual std::optional<SensorEvent> next() = 0;
  /// Human-readable description ("EuRoC folder D", "simulation table/handheld seed 1").
  virtual std::string describe() const = 0;
  /// Total number of events if known (for progress), else -1.
  virtual long sizeHint() const { return -1; }
};

/// Event time on the IMU clock [ns] (a frame's stamp shifted by its camera's timeshift_cam_imu).
int64_t eventTimeNs(const SensorEvent& e, const Calibration& calib);

}  // namespace tagvio
