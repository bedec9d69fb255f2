#pragma once
/// @file propagation.hpp
/// IMU propagation of the filter's IMU state: the mean in closed form, the error-state transition and the
/// discrete process noise, accumulated between two frames (derivation: docs/filter.md, "Propagation").
#include <cstdint>

#include <Eigen/Core>

#include "tagvio/core/geometry.hpp"
#include "tagvio/core/sensor.hpp"

namespace tagvio::ekf {

/// Dimension of the IMU error state [dp dθ dv dba dbg dg].
constexpr int kImuDim = 17;
using Mat17 = Eigen::Matrix<double, kImuDim, kImuDim>;
using Vec17 = Eigen::Matrix<double, kImuDim, 1>;

/// Options of the IMU model (YAML `filter: imu:`).
struct ImuOptions {
  /// Multiplies the Kalibr noise densities of the calibration (1 = as calibrated) [-].
  double noise_scale = 1.0;
};

/// IMU part of the mean.
struct ImuNominal {
  Pose T_ref_imu;              ///< IMU pose in ref [m]
  Vec3 v = Vec3::Zero();       ///< velocity of imu in ref [m/s]
  Vec3 ba = Vec3::Zero();      ///< accelerometer bias [m/s^2]
  Vec3 bg = Vec3::Zero();      ///< gyroscope bias [rad/s]
  Quat R_g = Quat::Identity(); ///< gravity direction: g_ref = R_g (0, 0, -g)
};

/// Gamma1(phi) = Jl(phi), Gamma2(phi) = sum_n phi^n / (n+2)! (phi^n: powers of hat(phi)).
Mat3 gamma1(const Vec3& phi);
Mat3 gamma2(const Vec3& phi);
/// g_ref = R_g (0, 0, -g) and its 3x2 Jacobian w.r.t. dg (R_g Exp([dg; 0])).
Vec3 gravityRef(const Quat& R_g, double g);
Eigen::Matrix<double, 3, 2> gravityJacobian(const Quat& R_g, double g);
/// x [+] d and x2 [-] x1 for the 17-dim IMU error state.
ImuNominal boxplus(const ImuNominal& x, const Vec17& d);
Vec17 boxminus(const ImuNominal& x2, const ImuNominal& x1);

/// IMU sample at time t by linear interpolation between a and b (b's values if they share a time stamp).
ImuSample interpolateImu(const ImuSample& a, const ImuSample& b, int64_t t);
/// Closed-form mean propagation over dt [s] with measured gyro [rad/s] and accel [m/s^2] (biases not yet removed).
ImuNominal propagateMean(const ImuNominal& x, const Vec3& gyro, const Vec3& accel, double dt, double g);
/// Error-state transition Phi (17x17) of that step, and the discrete noise Qd (may be null).
Mat17 propagationJacobian(const ImuNominal& x, const Vec3& gyro, const Vec3& accel, double dt, double g,
                          const ImuNoise& noise, Mat17* Qd = nullptr);

/// Error-state directions (17x3) of a small rotation phi of the whole estimate about the reference origin
/// (R -> Exp(phi) R, p -> Exp(phi) p, v -> Exp(phi) v, g -> Exp(phi) g): dp = -hat(p), dθ = R^T, dv = -hat(v),
/// dg = -Jg^T hat(g_ref) / |g|^2, biases 0. The IMU cannot see it; only the reference tag's views can.
Eigen::Matrix<double, kImuDim, 3> rotationNullspace(const ImuNominal& x, double g);

/// Propagates the IMU mean sample by sample and accumulates the transition Phi and noise Q since the last
/// reset(), so the covariance is touched once per frame (same result as per sample, cheaper).
class Propagator {
 public:
  Propagator(const ImuNoise& noise, double gravity) : noise_(noise), g_(gravity) {}

  /// Advance x from t_ns to t_end with constant gyro / accel, in steps of at most one nominal IMU period.
  void propagate(ImuNominal& x, int64_t& t_ns, int64_t t_end, const Vec3& gyro, const Vec3& accel);
  /// Propagate the mean only (no Phi / Q), as propagate() does.
  ImuNominal propagateMeanOnly(ImuNominal x, int64_t t_ns, int64_t t_end, const Vec3& gyro, const Vec3& accel) const;

  const Mat17& Phi() const { return Phi_; }
  /// The accumulated transition, for the observability constraint's change of its attitude columns.
  Mat17& Phi() { return Phi_; }
  const Mat17& Q() const { return Q_; }
  /// The IMU covariance block carried from the last reset: Phi P Phi^T + Q.
  Mat17 carry(const Mat17& P_imu) const { return Phi_ * P_imu * Phi_.transpose() + Q_; }
  void reset() {
    Phi_.setIdentity();
    Q_.setZero();
  }
  double gravity() const { return g_; }
  const ImuNoise& noise() const { return noise_; }

 private:
  int steps(double total) const;
  ImuNoise noise_;
  double g_;
  Mat17 Phi_ = Mat17::Identity();
  Mat17 Q_ = Mat17::Zero();
};

}  // namespace tagvio::ekf
