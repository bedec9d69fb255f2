#pragma once
/// @file imu_model.hpp
/// Exact IMU readings of a prescribed motion, additive noise and bias random walks (Kalibr discretisation),
/// and the sample clocks of a simulated run.
#include <cstdint>
#include <random>
#include <vector>

#include "tagvio/core/geometry.hpp"
#include "tagvio/core/sensor.hpp"
#include "tagvio/sim/trajectory.hpp"

namespace tagvio::sim {

/// One ideal or corrupted IMU reading in the IMU frame.
struct ImuMeasurement {
  Vec3 gyro = Vec3::Zero();   ///< angular rate of imu w.r.t. world, in imu [rad/s]
  Vec3 accel = Vec3::Zero();  ///< specific force R_world_imu^T (a_world - g_world) in imu [m/s^2]
};

/// Exact reading for a trajectory sample: accel = R_world_imu^T (a_world - g_world) with g_world = (0, 0, -gravity),
/// gyro = omega_imu. `gravity` [m/s^2].
ImuMeasurement exactImu(const TrajectorySample& s, double gravity);

/// Initial biases of an ImuNoiseGenerator: fixed values plus an optional zero-mean Gaussian draw.
struct ImuBiasInit {
  Vec3 gyro = Vec3::Zero();     ///< fixed initial gyroscope bias [rad/s]
  Vec3 accel = Vec3::Zero();    ///< fixed initial accelerometer bias [m/s^2]
  double gyro_sigma = 0.0;      ///< std dev of a random extra gyroscope bias per axis [rad/s] (0: none)
  double accel_sigma = 0.0;     ///< std dev of a random extra accelerometer bias per axis [m/s^2] (0: none)
  uint64_t seed = 0;            ///< seed of the stream that draws the random initial biases
};

/// Additive IMU noise with bias random walks, discretised at dt = 1 / ImuNoise::rate_hz (ANCHORS section 3):
///   white: n_d = sigma / sqrt(dt) * w[k];   bias: b[k] = b[k-1] + sigma_b * sqrt(dt) * n[k],  w, n ~ N(0, 1).
/// Streams: one std::mt19937_64 for the gyroscope (white then walk, x y z, per sample), one for the
/// accelerometer (same order), and a third (ImuBiasInit::seed) used only for the initial bias draws, so
/// changing one seed never changes the other sensor's sequence. Deterministic: same seeds, same bits.
class ImuNoiseGenerator {
 public:
  ImuNoiseGenerator(const ImuNoise& noise, uint64_t gyro_seed, uint64_t accel_seed, const ImuBiasInit& init = {});

  /// Corrupt the next exact reading. Sample 0 uses the initial biases; every later call first steps the walks.
  ImuMeasurement next(const ImuMeasurement& exact);

  /// True biases contained in the reading last returned by next() (the initial biases before any call).
  const Vec3& gyroBias() const { return gyro_bias_; }    ///< [rad/s]
  const Vec3& accelBias() const { return accel_bias_; }  ///< [m/s^2]
  /// Discrete per-sample standard deviations.
  double gyroSigmaDiscrete() const { return gyro_sd_; }          ///< white gyro noise per sample [rad/s]
  double accelSigmaDiscrete() const { return accel_sd_; }        ///< white accel noise per sample [m/s^2]
  double gyroWalkStepDiscrete() const { return gyro_walk_sd_; }  ///< gyro bias step per sample [rad/s]
  double accelWalkStepDiscrete() const { return accel_walk_sd_; }///< accel bias step per sample [m/s^2]
  /// sample period [s]
  double dt() const { return dt_; }

 private:
  Vec3 draw(std::mt19937_64& rng, std::normal_distribution<double>& nd);

  double dt_;
  double gyro_sd_, accel_sd_, gyro_walk_sd_, accel_walk_sd_;
  std::mt19937_64 gyro_rng_, accel_rng_;
  std::normal_distribution<double> gyro_nd_, accel_nd_;
  Vec3 gyro_bias_ = Vec3::Zero(), accel_bias_ = Vec3::Zero();
  bool started_ = false;
};

/// Sample times of a clock at `rate_hz` [Hz] over [0, duration_s) [s]: t_k = round(k * 1e9 / rate_hz) ns for
/// every k with k < duration_s * rate_hz. 10 s gives 2000 IMU stamps at 200 Hz and 200 frame stamps at 20 Hz,
/// each frame on every 10th IMU stamp. Throws ConfigError for non-positive rates or negative durations.
std::vector<int64_t> sampleTimesNs(double rate_hz, double duration_s);

}  // namespace tagvio::sim
