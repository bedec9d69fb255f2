#include "tagvio/sim/calibration_error.hpp"

#include <cmath>

#include "tagvio/core/errors.hpp"

namespace tagvio::sim {

CalibrationError CalibrationError::kalibrTypical() {
  constexpr double kDeg = M_PI / 180.0;
  CalibrationError e;
  e.focal = 1e-3;                         // ~0.5 px of 458 px
  e.principal_point_px = Vec2(0.5, 0.5);  // [px]
  e.distortion = {1e-3, 1e-3, 1e-4, 1e-4};
  e.extrinsic_rotation = Vec3::Constant(0.1 * kDeg);
  e.extrinsic_translation = Vec3::Constant(1e-3);  // [m]
  e.time_offset_s = 2e-4;
  e.gyro_scale = Vec3::Constant(2e-3);
  e.gyro_misalignment = Vec3::Constant(0.05 * kDeg);
  e.accel_scale = Vec3::Constant(2e-3);
  e.accel_misalignment = Vec3::Constant(0.05 * kDeg);
  return e;
}

CalibrationError CalibrationError::draw(double scale, std::mt19937_64& rng) {
  if (!(scale >= 0 && std::isfinite(scale))) throw ConfigError("calibration error scale must be >= 0");
  const CalibrationError s = kalibrTypical();
  std::normal_distribution<double> n01(0.0, 1.0);
  auto g = [&](double sigma) { return scale * sigma * n01(rng); };
  auto g3 = [&](const Vec3& sigma) { return Vec3(g(sigma.x()), g(sigma.y()), g(sigma.z())); };
  CalibrationError e;
  // fixed draw order (files depend on it): camera, extrinsics, time, gyro, accel
  e.focal = g(s.focal);
  e.principal_point_px = Vec2(g(s.principal_point_px.x()), g(s.principal_point_px.y()));
  for (int i = 0; i < 4; ++i) e.distortion[size_t(i)] = g(s.distortion[size_t(i)]);
  e.extrinsic_rotation = g3(s.extrinsic_rotation);
  e.extrinsic_translation = g3(s.extrinsic_translation);
  e.time_offset_s = g(s.time_offset_s);
  e.gyro_scale = g3(s.gyro_scale);
  e.gyro_misalignment = g3(s.gyro_misalignment);
  e.accel_scale = g3(s.accel_scale);
  e.accel_misalignment = g3(s.accel_misalignment);
  return e;
}

CalibrationError CalibrationError::operator+(const CalibrationError& o) const {
  CalibrationError e;
  e.focal = focal + o.focal;
  e.principal_point_px = principal_point_px + o.principal_point_px;
  for (size_t i = 0; i < 4; ++i) e.distortion[i] = distortion[i] + o.distortion[i];
  e.extrinsic_rotation = extrinsic_rotation + o.extrinsic_rotation;
  e.extrinsic_translation = extrinsic_translation + o.extrinsic_translation;
  e.time_offset_s = time_offset_s + o.time_offset_s;
  e.gyro_scale = gyro_scale + o.gyro_scale;
  e.gyro_misalignment = gyro_misalignment + o.gyro_misalignment;
  e.accel_scale = accel_scale + o.accel_scale;
  e.accel_misalignment = accel_misalignment + o.accel_misalignment;
  return e;
}

Mat3 CalibrationError::imuMatrix(const Vec3& scale, const Vec3& misalignment) {
  Mat3 M = Mat3::Identity();
  M.diagonal() += scale;
  M(1, 0) = misalignment.x();
  M(2, 0) = misalignment.y();
  M(2, 1) = misalignment.z();
  return M;
}

void CalibrationError::validate() const {
  auto fin = [](double x) { return std::isfinite(x); };
  if (!fin(focal) || std::abs(focal) > 0.5) throw ConfigError("calibration error: focal must be within +-0.5");
  if (!principal_point_px.allFinite() || principal_point_px.cwiseAbs().maxCoeff() > 50)
    throw ConfigError("calibration error: principal point must be within +-50 px");
  for (double d : distortion)
    if (!fin(d) || std::abs(d) > 0.5) throw ConfigError("calibration error: distortion must be within +-0.5");
  if (!extrinsic_rotation.allFinite() || extrinsic_rotation.norm() > 0.5)
    throw ConfigError("calibration error: extrinsic rotation must be at most 0.5 rad");
  if (!extrinsic_translation.allFinite() || extrinsic_translation.norm() > 0.1)
    throw ConfigError("calibration error: extrinsic translation must be at most 0.1 m");
  if (!fin(time_offset_s) || std::abs(time_offset_s) > 0.1)
    throw ConfigError("calibration error: camera time offset must be within +-0.1 s");
  for (const Vec3* v : {&gyro_scale, &gyro_misalignment, &accel_scale, &accel_misalignment})
    if (!v->allFinite() || v->cwiseAbs().maxCoeff() > 0.1)
      throw ConfigError("calibration error: IMU scale and misalignment terms must be within +-0.1");
}

}  // namespace tagvio::sim
