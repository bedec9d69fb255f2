#include "tagvio/batch/preintegration.hpp"

#include "tagvio/filter/propagation.hpp"

#include <algorithm>

namespace tagvio::batch {

ImuPreintegration::ImuPreintegration(const Vec3& bg0, const Vec3& ba0, const ImuNoise& noise)
    : bg0_(bg0), ba0_(ba0), noise_(noise) {}

void ImuPreintegration::integrate(const Vec3& gyro, const Vec3& accel, double dt) {
  if (!(dt > 0.0)) return;
  const Vec3 w = gyro - bg0_, a = accel - ba0_;
  const Mat3 dRk = expSO3(w * dt);
  const Mat3 Jr = rightJacobianSO3(w * dt);
  const Mat3 Ra_hat = dR_ * hat(a);
  // closed form for a constant rate and specific force over the step (the filter's, propagation.hpp):
  // the integral of R Exp(w s) a over [0, dt] is R Gamma1(w dt) a dt, its double integral R Gamma2(w dt) a dt^2
  const Mat3 G1 = ekf::gamma1(w * dt), G2 = ekf::gamma2(w * dt);
  // noise propagation of [dθ; dv; dp] (old values on the right-hand sides)
  Mat9 A = Mat9::Identity();
  A.block<3, 3>(0, 0) = dRk.transpose();
  A.block<3, 3>(3, 0) = -Ra_hat * dt;
  A.block<3, 3>(6, 0) = -0.5 * Ra_hat * dt * dt;
  A.block<3, 3>(6, 3) = Mat3::Identity() * dt;
  Eigen::Matrix<double, 9, 3> Bg = Eigen::Matrix<double, 9, 3>::Zero(), Ba = Eigen::Matrix<double, 9, 3>::Zero();
  Bg.block<3, 3>(0, 0) = Jr * dt;
  Ba.block<3, 3>(3, 0) = dR_ * G1 * dt;
  Ba.block<3, 3>(6, 0) = dR_ * G2 * dt * dt;
  const double qg = noise_.gyro_noise * noise_.gyro_noise / dt, qa = noise_.accel_noise * noise_.accel_noise / dt;
  cov_ = A * cov_ * A.transpose() + qg * Bg * Bg.transpose() + qa * Ba * Ba.transpose();
  // bias Jacobians, then the deltas (p before v before R: each uses the others' old values)
  J_p_ba_ += J_v_ba_ * dt - dR_ * G2 * dt * dt;
  J_p_bg_ += J_v_bg_ * dt - dR_ * hat(G2 * a) * J_R_bg_ * dt * dt;
  J_v_ba_ += -dR_ * G1 * dt;
  // the rotation so far turns with the bias, and Gamma1(w dt) a changes with w = gyro - b_g (-hat(a) / 2 to first order)
  J_v_bg_ += -dR_ * hat(G1 * a) * J_R_bg_ * dt + 0.5 * Ra_hat * dt * dt;
  J_R_bg_ = dRk.transpose() * J_R_bg_ - Jr * dt;
  dp_ += dv_ * dt + dR_ * G2 * a * dt * dt;
  dv_ += dR_ * G1 * a * dt;
  dR_ = dR_ * dRk;
  // keep dR a rotation over long intervals
  dR_ = Quat(dR_).normalized().toRotationMatrix();
  dt_ += dt;
}

bool ImuPreintegration::integrateSamples(const std::vector<ImuSample>& s, int64_t t0, int64_t t1) {
  if (s.empty() || t1 <= t0) return false;
  auto at = [&](int64_t t) {
    // measurement at t: linear interpolation, the nearest sample outside the span
    auto it = std::lower_bound(s.begin(), s.end(), t, [](const ImuSample& a, int64_t v) { return a.t_ns < v; });
    if (it == s.begin()) return *it;
    if (it == s.end()) return s.back();
    const ImuSample& b = *it;
    const ImuSample& a = *(it - 1);
    if (b.t_ns == a.t_ns) return b;
    const double f = static_cast<double>(t - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
    ImuSample r;
    r.t_ns = t;
    r.gyro = a.gyro + f * (b.gyro - a.gyro);
    r.accel = a.accel + f * (b.accel - a.accel);
    return r;
  };
  auto first = std::upper_bound(s.begin(), s.end(), t0, [](int64_t v, const ImuSample& a) { return v < a.t_ns; });
  const int64_t max_gap = 100'000'000;
  if (s.front().t_ns > t0 + max_gap || s.back().t_ns < t1 - max_gap) return false;
  // each interval between samples integrates the mean of its two ends (the ends interpolated at t0 and t1)
  ImuSample prev = at(t0);
  for (auto it = first; it != s.end() && it->t_ns < t1; ++it) {
    integrate(0.5 * (prev.gyro + it->gyro), 0.5 * (prev.accel + it->accel), static_cast<double>(it->t_ns - prev.t_ns) * 1e-9);
    prev = *it;
  }
  const ImuSample last = at(t1);
  integrate(0.5 * (prev.gyro + last.gyro), 0.5 * (prev.accel + last.accel), static_cast<double>(t1 - prev.t_ns) * 1e-9);
  return true;
}

Mat3 ImuPreintegration::correctedR(const Vec3& bg) const { return dR_ * expSO3(J_R_bg_ * (bg - bg0_)); }
Vec3 ImuPreintegration::correctedV(const Vec3& bg, const Vec3& ba) const {
  return dv_ + J_v_bg_ * (bg - bg0_) + J_v_ba_ * (ba - ba0_);
}
Vec3 ImuPreintegration::correctedP(const Vec3& bg, const Vec3& ba) const {
  return dp_ + J_p_bg_ * (bg - bg0_) + J_p_ba_ * (ba - ba0_);
}

}  // namespace tagvio::batch
