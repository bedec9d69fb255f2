#pragma once
/// @file calibration_io.hpp
/// Reading and writing tagvio::Calibration in three formats:
///  - the tagvio rig file (one YAML holding everything, see writeCalibrationYaml for its layout);
///  - a pair of EuRoC/ASL `sensor.yaml` files (cam0 + imu0): `T_BS` (sensor in body, row-major 4x4 `data`),
///    `intrinsics` [fu fv cu cv], `distortion_model`, `distortion_coefficients`, `resolution`, `rate_hz`;
///    imu0: `gyroscope_noise_density`, `gyroscope_random_walk`, `accelerometer_noise_density`,
///    `accelerometer_random_walk`, `rate_hz`. The camera pose in the IMU frame is T_imu_cam = T_BS(imu)^-1 T_BS(cam).
///    tagvio extension keys in the camera file: `timeshift_cam_imu` [s] (default 0); in the imu file: `gravity`
///    [m/s^2] (default 9.81007).
///  - Kalibr `camchain-imucam.yaml` (cam0, cam1, ...): `T_cam_imu` (the INVERSE of tagvio's T_imu_cam), `intrinsics`,
///    `distortion_model`, `distortion_coeffs`, `resolution`, `timeshift_cam_imu`; and Kalibr `imu.yaml`
///    (`imu0: accelerometer_noise_density ... update_rate`).
///
/// Every problem with a file (missing, malformed YAML, missing key, wrong type or size) throws InputError naming
/// the file and, when yaml-cpp knows it, the 1-based line. Values out of range throw InputError as well.
#include <string>

#include "tagvio/core/sensor.hpp"

namespace tagvio {

/// tagvio rig file.
Calibration readCalibrationYaml(const std::string& path);
/// Writes a tagvio rig file (full double precision; reading it back gives the same Calibration).
void writeCalibrationYaml(const std::string& path, const Calibration& calib);

/// EuRoC/ASL cam0 + imu0 sensor.yaml pair.
Calibration readEurocCalibration(const std::string& cam_yaml, const std::string& imu_yaml);
/// One more camera of a rig (camN/sensor.yaml), its pose in the IMU frame of imu0's sensor.yaml.
CameraCalibration readEurocCameraYaml(const std::string& cam_yaml, const std::string& imu_yaml);
/// EuRoC camN sensor.yaml of camera `camera` (body = IMU frame, T_BS = T_imu_cam), with the tagvio
/// `timeshift_cam_imu` key.
void writeEurocCameraYaml(const std::string& path, const Calibration& calib, int camera = 0);
/// EuRoC imu0 sensor.yaml (T_BS = identity), with the tagvio `gravity` key.
void writeEurocImuYaml(const std::string& path, const Calibration& calib);

/// Kalibr camchain-imucam.yaml (cameras `cam0`, `cam1`, ..., each with its T_cam_imu); the IMU part of the result is
/// `imu_defaults`.
Calibration readKalibrCamchain(const std::string& camchain_yaml, const ImuNoise& imu_defaults = {});
/// Kalibr imu.yaml (`imu0:` block, or the keys at the top level).
ImuNoise readKalibrImuYaml(const std::string& imu_yaml);
/// Kalibr camchain-imucam.yaml with every camera of the rig (`cam0`, `cam1`, ...).
void writeKalibrCamchain(const std::string& path, const Calibration& calib);

}  // namespace tagvio
