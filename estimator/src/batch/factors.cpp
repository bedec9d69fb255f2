#include "tagvio/batch/factors.hpp"

#include <ceres/rotation.h>

#include "tagvio/frontend/corner_prediction.hpp"

namespace tagvio::batch {

Pose poseFromBlock(const double* x) {
  return Pose(Quat(x[6], x[3], x[4], x[5]), Vec3(x[0], x[1], x[2]));
}

void poseToBlock(const Pose& T, double* x) {
  const Quat q = T.q.normalized();
  x[0] = T.p.x();
  x[1] = T.p.y();
  x[2] = T.p.z();
  x[3] = q.x();
  x[4] = q.y();
  x[5] = q.z();
  x[6] = q.w();
}

namespace {
// d (q Exp(dθ)) / d dθ at dθ = 0, rows in the block's order (x, y, z, w)
Eigen::Matrix<double, 4, 3> quatPlusJacobian(const double* q) {
  const Vec3 v(q[0], q[1], q[2]);
  Eigen::Matrix<double, 4, 3> J;
  J.topRows<3>() = 0.5 * (q[3] * Mat3::Identity() + hat(v));
  J.row(3) = -0.5 * v.transpose();
  return J;
}
}  // namespace

bool PoseManifold::Plus(const double* x, const double* delta, double* x_plus_delta) const {
  const Pose T = poseFromBlock(x);
  Vec6 d;
  for (int i = 0; i < 6; ++i) d(i) = delta[i];
  poseToBlock(boxplus(T, d), x_plus_delta);
  return true;
}

bool PoseManifold::PlusJacobian(const double* x, double* jacobian) const {
  Eigen::Map<Eigen::Matrix<double, 7, 6, Eigen::RowMajor>> J(jacobian);
  J.setZero();
  J.block<3, 3>(0, 0).setIdentity();
  J.block<4, 3>(3, 3) = quatPlusJacobian(x + 3);
  return true;
}

bool PoseManifold::Minus(const double* y, const double* x, double* y_minus_x) const {
  const Vec6 d = boxminus(poseFromBlock(y), poseFromBlock(x));
  for (int i = 0; i < 6; ++i) y_minus_x[i] = d(i);
  return true;
}

bool PoseManifold::MinusJacobian(const double* x, double* jacobian) const {
  Eigen::Map<Eigen::Matrix<double, 6, 7, Eigen::RowMajor>> J(jacobian);
  J = poseTangentToAmbient(x);
  return true;
}

Eigen::Matrix<double, 6, 7> poseTangentToAmbient(const double* x) {
  // the pseudo-inverse of PlusJacobian: J_q^T J_q = I / 4 for a unit quaternion
  Eigen::Matrix<double, 6, 7> J = Eigen::Matrix<double, 6, 7>::Zero();
  J.block<3, 3>(0, 0).setIdentity();
  J.block<3, 4>(3, 3) = 4.0 * quatPlusJacobian(x + 3).transpose();
  return J;
}

TagCornersFactor::TagCornersFactor(const CameraModel& camera, const std::array<Vec2, 4>& corners_px, double size,
                                   double sigma_px)
    : camera_(camera), size_(size), inv_sigma_(1.0 / sigma_px) {
  for (int i = 0; i < 4; ++i) z_.segment<2>(2 * i) = corners_px[static_cast<size_t>(i)];
  set_num_residuals(8);
  *mutable_parameter_block_sizes() = {7, 7, 7, camera_.numIntrinsics(), kTagOffsetModes};
}

bool TagCornersFactor::Evaluate(double const* const* parameters, double* residuals, double** jacobians) const {
  CameraModel cam = camera_;
  const int n = cam.numIntrinsics();
  cam.setIntrinsics(Eigen::Map<const Eigen::VectorXd>(parameters[3], n));
  const Pose T_ref_imu = poseFromBlock(parameters[0]), T_ref_tag = poseFromBlock(parameters[1]),
             T_imu_cam = poseFromBlock(parameters[2]);
  Vec8 z;
  Mat8x6 H_imu, H_tag, H_extr;
  Eigen::Matrix<double, 8, Eigen::Dynamic> H_intr;
  const bool want = jacobians != nullptr;
  if (!predictCorners(cam, T_ref_imu, T_imu_cam, T_ref_tag, size_, &z, want ? &H_imu : nullptr, &H_tag,
                      want ? &H_extr : nullptr, want ? &H_intr : nullptr))
    return false;
  // the tag's corner offsets along its image modes (the filter's Gauss-Markov model, held constant)
  const Eigen::Matrix<double, 8, kTagOffsetModes> Q = cornerModeBasis(z, H_tag).leftCols<kTagOffsetModes>();
  const Eigen::Map<const Eigen::Matrix<double, kTagOffsetModes, 1>> c(parameters[4]);
  Eigen::Map<Vec8> res(residuals);
  res = inv_sigma_ * (z + Q * c - z_);
  if (!want) return true;
  const Mat8x6* H[3] = {&H_imu, &H_tag, &H_extr};
  for (int k = 0; k < 3; ++k)
    if (jacobians[k]) {
      Eigen::Map<Eigen::Matrix<double, 8, 7, Eigen::RowMajor>> J(jacobians[k]);
      J = inv_sigma_ * (*H[k]) * poseTangentToAmbient(parameters[k]);
    }
  if (jacobians[3]) {
    Eigen::Map<Eigen::Matrix<double, 8, Eigen::Dynamic, Eigen::RowMajor>> J(jacobians[3], 8, n);
    J = inv_sigma_ * H_intr;
  }
  if (jacobians[4]) {
    Eigen::Map<Eigen::Matrix<double, 8, kTagOffsetModes, Eigen::RowMajor>> J(jacobians[4]);
    J = inv_sigma_ * Q;
  }
  return true;
}

bool TagOffsetPrior::Evaluate(double const* const* parameters, double* residuals, double** jacobians) const {
  for (int j = 0; j < kTagOffsetModes; ++j) residuals[j] = parameters[0][j] / sigma_[static_cast<size_t>(j)];
  if (jacobians && jacobians[0]) {
    Eigen::Map<Eigen::Matrix<double, kTagOffsetModes, kTagOffsetModes, Eigen::RowMajor>> J(jacobians[0]);
    J.setZero();
    for (int j = 0; j < kTagOffsetModes; ++j) J(j, j) = 1.0 / sigma_[static_cast<size_t>(j)];
  }
  return true;
}

ImuFactor::ImuFactor(const ImuPreintegration& p, double g) : pre(p), gravity(g) {
  Eigen::Matrix<double, 15, 15> cov = Eigen::Matrix<double, 15, 15>::Zero();
  cov.topLeftCorner<9, 9>() = pre.covariance();
  const double dt = pre.dt();
  const ImuNoise& nz = pre.noise();
  cov.block<3, 3>(9, 9) = nz.gyro_walk * nz.gyro_walk * dt * Mat3::Identity();
  cov.block<3, 3>(12, 12) = nz.accel_walk * nz.accel_walk * dt * Mat3::Identity();
  const Eigen::Matrix<double, 15, 15> info = cov.inverse();
  sqrt_info = info.llt().matrixU();
}

template <typename T>
bool ImuFactor::operator()(const T* pose_i, const T* sb_i, const T* pose_j, const T* sb_j, const T* g_dir,
                           T* residuals) const {
  using V3 = Eigen::Matrix<T, 3, 1>;
  using Q = Eigen::Quaternion<T>;
  const Eigen::Map<const V3> p_i(pose_i), p_j(pose_j), v_i(sb_i), v_j(sb_j), bg_i(sb_i + 3), bg_j(sb_j + 3),
      ba_i(sb_i + 6), ba_j(sb_j + 6), g_u(g_dir);
  const Eigen::Map<const Q> q_i(pose_i + 3), q_j(pose_j + 3);
  const V3 g = T(gravity) * g_u;
  const V3 dbg = bg_i - pre.bg0().cast<T>(), dba = ba_i - pre.ba0().cast<T>();
  // dR Exp(J_R_bg dbg)
  const V3 corr_aa = pre.J_R_bg().cast<T>() * dbg;
  T corr_wxyz[4];
  ceres::AngleAxisToQuaternion(corr_aa.data(), corr_wxyz);
  const Q q_corr(corr_wxyz[0], corr_wxyz[1], corr_wxyz[2], corr_wxyz[3]);
  const Q q_dR = Quat(pre.dR()).cast<T>() * q_corr;
  const Q q_err = q_dR.conjugate() * (q_i.conjugate() * q_j);
  const T err_wxyz[4] = {q_err.w(), q_err.x(), q_err.y(), q_err.z()};
  Eigen::Matrix<T, 15, 1> r;
  T r_theta[3];
  ceres::QuaternionToAngleAxis(err_wxyz, r_theta);
  r(0) = r_theta[0];
  r(1) = r_theta[1];
  r(2) = r_theta[2];
  const T dt = T(pre.dt());
  const Eigen::Matrix<T, 3, 3> Rt = q_i.conjugate().toRotationMatrix();
  const V3 dv = pre.dv().cast<T>() + pre.J_v_bg().cast<T>() * dbg + pre.J_v_ba().cast<T>() * dba;
  const V3 dp = pre.dp().cast<T>() + pre.J_p_bg().cast<T>() * dbg + pre.J_p_ba().cast<T>() * dba;
  r.template segment<3>(3) = Rt * (v_j - v_i - g * dt) - dv;
  r.template segment<3>(6) = Rt * (p_j - p_i - v_i * dt - T(0.5) * g * dt * dt) - dp;
  r.template segment<3>(9) = bg_j - bg_i;
  r.template segment<3>(12) = ba_j - ba_i;
  Eigen::Map<Eigen::Matrix<T, 15, 1>> res(residuals);
  res = sqrt_info.cast<T>() * r;
  return true;
}

ceres::CostFunction* ImuFactor::create(const ImuPreintegration& pre, double gravity) {
  return new ceres::AutoDiffCostFunction<ImuFactor, 15, 7, 9, 7, 9, 3>(new ImuFactor(pre, gravity));
}

}  // namespace tagvio::batch
