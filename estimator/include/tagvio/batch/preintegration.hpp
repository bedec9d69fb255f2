#pragma once
/// @file preintegration.hpp
/// IMU preintegration between two keyframes (Forster et al., "On-Manifold Preintegration", TRO 2017), the IMU
/// factor of the batch refinement (refine.hpp).
///
/// Each interval between samples integrates the mean of its two end samples in closed form (exact for a constant rate
/// and specific force, as the filter's propagation). Model (the filter's, sensor.hpp): gyro = w + b_g + n_g, accel = R_ref_imu^T (a_ref - g_ref) + b_a + n_a. Between
/// keyframes i and j (dt apart) the measurements integrate, with the biases held at the linearisation point
/// (b_g0, b_a0), to
///   dR = prod Exp((gyro_k - b_g0) dt_k),  dv = sum dR_k (accel_k - b_a0) dt_k,  dp = sum dv_k dt_k + dR_k a_k dt_k^2 / 2
/// which predict the keyframes' states as
///   R_j = R_i dR,  v_j = v_i + g dt + R_i dv,  p_j = p_i + v_i dt + g dt^2 / 2 + R_i dp.
/// A bias b = b0 + db changes them to first order: dR Exp(J_R_bg db_g), dv + J_v_bg db_g + J_v_ba db_a, and the same
/// for dp. `covariance` is that of [dθ; dv; dp] (dθ the right perturbation of dR) from the white noise densities.
#include <vector>

#include <Eigen/Core>

#include "tagvio/core/geometry.hpp"
#include "tagvio/core/sensor.hpp"

namespace tagvio::batch {

using Mat9 = Eigen::Matrix<double, 9, 9>;

class ImuPreintegration {
 public:
  /// Biases of the linearisation point [rad/s], [m/s^2].
  ImuPreintegration(const Vec3& bg0, const Vec3& ba0, const ImuNoise& noise);

  /// Integrate the measurement held constant over dt [s] (> 0).
  void integrate(const Vec3& gyro, const Vec3& accel, double dt);
  /// Integrate the samples over [t0_ns, t1_ns] (sorted by time, linearly interpolated at both ends, held at the
  /// nearest sample outside their span). Returns false if no sample lies within 0.1 s of the interval.
  bool integrateSamples(const std::vector<ImuSample>& samples, int64_t t0_ns, int64_t t1_ns);

  double dt() const { return dt_; }
  const Mat3& dR() const { return dR_; }
  const Vec3& dv() const { return dv_; }
  const Vec3& dp() const { return dp_; }
  const Mat3& J_R_bg() const { return J_R_bg_; }
  const Mat3& J_v_bg() const { return J_v_bg_; }
  const Mat3& J_v_ba() const { return J_v_ba_; }
  const Mat3& J_p_bg() const { return J_p_bg_; }
  const Mat3& J_p_ba() const { return J_p_ba_; }
  const Vec3& bg0() const { return bg0_; }
  const Vec3& ba0() const { return ba0_; }
  const ImuNoise& noise() const { return noise_; }
  /// Covariance of [dθ; dv; dp] from the white noise [rad, m/s, m].
  const Mat9& covariance() const { return cov_; }

  /// The deltas at other biases, to first order (the bias correction the factor applies).
  Mat3 correctedR(const Vec3& bg) const;
  Vec3 correctedV(const Vec3& bg, const Vec3& ba) const;
  Vec3 correctedP(const Vec3& bg, const Vec3& ba) const;

 private:
  Vec3 bg0_, ba0_;
  ImuNoise noise_;
  double dt_ = 0.0;
  Mat3 dR_ = Mat3::Identity();
  Vec3 dv_ = Vec3::Zero(), dp_ = Vec3::Zero();
  Mat3 J_R_bg_ = Mat3::Zero(), J_v_bg_ = Mat3::Zero(), J_v_ba_ = Mat3::Zero(), J_p_bg_ = Mat3::Zero(),
       J_p_ba_ = Mat3::Zero();
  Mat9 cov_ = Mat9::Zero();
};

}  // namespace tagvio::batch
