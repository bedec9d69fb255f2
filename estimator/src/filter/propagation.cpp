// IMU propagation: Gamma functions, closed-form mean, error-state transition and noise (propagation.hpp).
#include "tagvio/filter/propagation.hpp"

#include <algorithm>
#include <cmath>

namespace tagvio::ekf {

Mat3 gamma1(const Vec3& phi) { return leftJacobianSO3(phi); }

Mat3 gamma2(const Vec3& phi) {
  // Gamma2 = 1/2 I + b K + c K^2, b = (theta - sin)/theta^3, c = (theta^2 + 2 cos - 2) / (2 theta^4)
  const double t = phi.norm();
  const double t2 = t * t;
  double b, c;
  if (t < 0.05) {
    // series (cancellation in the closed form below 0.05 rad); next terms ~ theta^6 / 9! < 1e-14
    b = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0;
    c = 1.0 / 24.0 - t2 / 720.0 + t2 * t2 / 40320.0;
  } else {
    b = (t - std::sin(t)) / (t2 * t);
    c = (t2 + 2.0 * std::cos(t) - 2.0) / (2.0 * t2 * t2);
  }
  const Mat3 K = hat(phi);
  return 0.5 * Mat3::Identity() + b * K + c * K * K;
}

Vec3 gravityRef(const Quat& R_g, double g) { return R_g * Vec3(0.0, 0.0, -g); }

Eigen::Matrix<double, 3, 2> gravityJacobian(const Quat& R_g, double g) {
  // R_g Exp([d; 0]) g0 ~ R_g g0 - R_g hat(g0) [d; 0]
  const Mat3 J = -(R_g.toRotationMatrix() * hat(Vec3(0.0, 0.0, -g)));
  return J.leftCols<2>();
}

ImuNominal boxplus(const ImuNominal& x, const Vec17& d) {
  ImuNominal y;
  y.T_ref_imu = tagvio::boxplus(x.T_ref_imu, Vec6(d.head<6>()));
  y.v = x.v + d.segment<3>(6);
  y.ba = x.ba + d.segment<3>(9);
  y.bg = x.bg + d.segment<3>(12);
  y.R_g = tagvio::boxplus(x.R_g, Vec3(d(15), d(16), 0.0));
  return y;
}

Vec17 boxminus(const ImuNominal& x2, const ImuNominal& x1) {
  Vec17 d;
  d.head<6>() = tagvio::boxminus(x2.T_ref_imu, x1.T_ref_imu);
  d.segment<3>(6) = x2.v - x1.v;
  d.segment<3>(9) = x2.ba - x1.ba;
  d.segment<3>(12) = x2.bg - x1.bg;
  d.segment<2>(15) = tagvio::boxminus(x2.R_g, x1.R_g).head<2>();
  return d;
}

ImuSample interpolateImu(const ImuSample& a, const ImuSample& b, int64_t t) {
  ImuSample s;
  s.t_ns = t;
  const double span = static_cast<double>(b.t_ns - a.t_ns);
  const double f = span > 0 ? static_cast<double>(t - a.t_ns) / span : 1.0;
  s.gyro = a.gyro + f * (b.gyro - a.gyro);
  s.accel = a.accel + f * (b.accel - a.accel);
  return s;
}

ImuNominal propagateMean(const ImuNominal& x, const Vec3& gyro, const Vec3& accel, double dt, double g) {
  const Vec3 w = gyro - x.bg;
  const Vec3 a = accel - x.ba;
  const Vec3 phi = w * dt;
  const Mat3 R = x.T_ref_imu.R();
  const Vec3 gr = gravityRef(x.R_g, g);
  ImuNominal y = x;
  // closed form for constant body-frame rate and specific force (docs/filter.md)
  y.T_ref_imu.q = (x.T_ref_imu.q * expQuat(phi)).normalized();
  y.v = x.v + gr * dt + R * (gamma1(phi) * a) * dt;
  y.T_ref_imu.p = x.T_ref_imu.p + x.v * dt + 0.5 * gr * dt * dt + R * (gamma2(phi) * a) * dt * dt;
  return y;
}

Mat17 propagationJacobian(const ImuNominal& x, const Vec3& gyro, const Vec3& accel, double dt, double g,
                          const ImuNoise& noise, Mat17* Qd) {
  const Vec3 w = gyro - x.bg;
  const Vec3 a = accel - x.ba;
  // A at the interval midpoint: second-order exact Phi for the time-varying system
  const Mat3 Rm = x.T_ref_imu.R() * expSO3(0.5 * w * dt);
  Mat17 A = Mat17::Zero();
  A.block<3, 3>(0, 6) = Mat3::Identity();
  A.block<3, 3>(3, 3) = -hat(w);
  A.block<3, 3>(3, 12) = -Mat3::Identity();
  A.block<3, 3>(6, 3) = -Rm * hat(a);
  A.block<3, 3>(6, 9) = -Rm;
  A.block<3, 2>(6, 15) = gravityJacobian(x.R_g, g);
  const Mat17 Adt = A * dt;
  const Mat17 Phi = Mat17::Identity() + Adt + 0.5 * Adt * Adt;
  if (Qd) {
    // Kalibr densities: white noise sigma^2 dt on dth and dv, random walks sigma_b^2 dt on the biases
    Qd->setZero();
    Qd->block<3, 3>(3, 3).diagonal().setConstant(noise.gyro_noise * noise.gyro_noise * dt);
    Qd->block<3, 3>(6, 6).diagonal().setConstant(noise.accel_noise * noise.accel_noise * dt);
    Qd->block<3, 3>(9, 9).diagonal().setConstant(noise.accel_walk * noise.accel_walk * dt);
    Qd->block<3, 3>(12, 12).diagonal().setConstant(noise.gyro_walk * noise.gyro_walk * dt);
  }
  return Phi;
}

Eigen::Matrix<double, kImuDim, 3> rotationNullspace(const ImuNominal& x, double g) {
  Eigen::Matrix<double, kImuDim, 3> N = Eigen::Matrix<double, kImuDim, 3>::Zero();
  N.block<3, 3>(0, 0) = -hat(x.T_ref_imu.p);
  N.block<3, 3>(3, 0) = x.T_ref_imu.R().transpose();
  N.block<3, 3>(6, 0) = -hat(x.v);
  N.block<2, 3>(15, 0) = -(gravityJacobian(x.R_g, g).transpose() * hat(gravityRef(x.R_g, g))) / (g * g);
  return N;
}

int Propagator::steps(double total) const {
  const double max_dt = 1.0 / std::max(noise_.rate_hz, 1.0);
  return std::max(1, static_cast<int>(std::ceil(total / max_dt - 1e-9)));
}

void Propagator::propagate(ImuNominal& x, int64_t& t_ns, int64_t t_end, const Vec3& gyro, const Vec3& accel) {
  const double total = static_cast<double>(t_end - t_ns) * 1e-9;
  if (!(total > 0.0)) return;
  const int n = steps(total);
  const double dt = total / n;
  for (int k = 0; k < n; ++k) {
    Mat17 Qd;
    const Mat17 Phi = propagationJacobian(x, gyro, accel, dt, g_, noise_, &Qd);
    x = propagateMean(x, gyro, accel, dt, g_);
    Phi_ = Phi * Phi_;
    Q_ = Phi * Q_ * Phi.transpose() + Qd;
  }
  t_ns = t_end;
}

ImuNominal Propagator::propagateMeanOnly(ImuNominal x, int64_t t_ns, int64_t t_end, const Vec3& gyro,
                                         const Vec3& accel) const {
  const double total = static_cast<double>(t_end - t_ns) * 1e-9;
  if (!(total > 0.0)) return x;
  const int n = steps(total);
  const double dt = total / n;
  for (int k = 0; k < n; ++k) x = propagateMean(x, gyro, accel, dt, g_);
  return x;
}

}  // namespace tagvio::ekf
