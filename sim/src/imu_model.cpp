#include "tagvio/sim/imu_model.hpp"

#include <algorithm>
#include <cmath>

#include "tagvio/core/errors.hpp"

namespace tagvio::sim {

ImuMeasurement exactImu(const TrajectorySample& s, double gravity) {
  ImuMeasurement m;
  const Vec3 g_world(0.0, 0.0, -gravity);
  m.accel = s.T_world_imu.q.conjugate() * (s.a_world - g_world);
  m.gyro = s.omega_imu;
  return m;
}

ImuNoiseGenerator::ImuNoiseGenerator(const ImuNoise& noise, uint64_t gyro_seed, uint64_t accel_seed,
                                     const ImuBiasInit& init)
    : gyro_rng_(gyro_seed), accel_rng_(accel_seed) {
  if (!(noise.rate_hz > 0) || !std::isfinite(noise.rate_hz)) throw ConfigError("IMU rate_hz must be > 0");
  for (double v : {noise.gyro_noise, noise.gyro_walk, noise.accel_noise, noise.accel_walk, init.gyro_sigma,
                   init.accel_sigma})
    if (!(v >= 0) || !std::isfinite(v)) throw ConfigError("IMU noise densities must be finite and >= 0");
  dt_ = 1.0 / noise.rate_hz;
  // kalibr discretisation (ANCHORS section 3)
  gyro_sd_ = noise.gyro_noise / std::sqrt(dt_);
  accel_sd_ = noise.accel_noise / std::sqrt(dt_);
  gyro_walk_sd_ = noise.gyro_walk * std::sqrt(dt_);
  accel_walk_sd_ = noise.accel_walk * std::sqrt(dt_);
  // initial biases: fixed part plus a draw from their own stream
  gyro_bias_ = init.gyro;
  accel_bias_ = init.accel;
  if (init.gyro_sigma > 0 || init.accel_sigma > 0) {
    std::mt19937_64 rng(init.seed);
    std::normal_distribution<double> nd(0.0, 1.0);
    const Vec3 g = draw(rng, nd);
    const Vec3 a = draw(rng, nd);
    gyro_bias_ += init.gyro_sigma * g;
    accel_bias_ += init.accel_sigma * a;
  }
}

Vec3 ImuNoiseGenerator::draw(std::mt19937_64& rng, std::normal_distribution<double>& nd) {
  // explicit sequencing: x, y, z
  const double x = nd(rng);
  const double y = nd(rng);
  const double z = nd(rng);
  return Vec3(x, y, z);
}

ImuMeasurement ImuNoiseGenerator::next(const ImuMeasurement& exact) {
  // per stream and sample: white noise first, then the walk step (drawn even on sample 0, unused there,
  // so that every sample consumes the same count of numbers)
  const Vec3 gw = draw(gyro_rng_, gyro_nd_);
  const Vec3 gb = draw(gyro_rng_, gyro_nd_);
  const Vec3 aw = draw(accel_rng_, accel_nd_);
  const Vec3 ab = draw(accel_rng_, accel_nd_);
  if (started_) {
    gyro_bias_ += gyro_walk_sd_ * gb;
    accel_bias_ += accel_walk_sd_ * ab;
  }
  started_ = true;
  ImuMeasurement out;
  out.gyro = exact.gyro + gyro_bias_ + gyro_sd_ * gw;
  out.accel = exact.accel + accel_bias_ + accel_sd_ * aw;
  return out;
}

std::vector<int64_t> sampleTimesNs(double rate_hz, double duration_s) {
  if (!(rate_hz > 0) || !std::isfinite(rate_hz)) throw ConfigError("sample rate must be > 0 [Hz]");
  if (!(duration_s >= 0) || !std::isfinite(duration_s)) throw ConfigError("duration must be >= 0 [s]");
  // count k with k < duration * rate, tolerant to rounding of the product
  const double x = duration_s * rate_hz;
  const auto n = static_cast<int64_t>(std::ceil(x - 1e-9 * std::max(1.0, x)));
  std::vector<int64_t> out;
  out.reserve(static_cast<size_t>(std::max<int64_t>(n, 0)));
  for (int64_t k = 0; k < n; ++k)
    out.push_back(static_cast<int64_t>(std::llround(static_cast<double>(k) * 1e9 / rate_hz)));
  return out;
}

}  // namespace tagvio::sim
