// filter maths: Gamma functions, closed-form IMU propagation and its error-state Jacobian, corner prediction with
// analytic Jacobians, pose composition Jacobians, the gated Joseph-form Kalman update. See filter.hpp.
#include <cmath>

#include <Eigen/Cholesky>

#include "tagvio/errors.hpp"
#include "tagvio/filter.hpp"
#include "tagvio/pnp.hpp"

namespace tagvio {
namespace ekf {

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

ImuNominal boxplus(const ImuNominal& x, const Eigen::Matrix<double, kImuDim, 1>& d) {
  ImuNominal y;
  y.T_ref_imu = tagvio::boxplus(x.T_ref_imu, Vec6(d.head<6>()));
  y.v = x.v + d.segment<3>(6);
  y.ba = x.ba + d.segment<3>(9);
  y.bg = x.bg + d.segment<3>(12);
  y.R_g = tagvio::boxplus(x.R_g, Vec3(d(15), d(16), 0.0));
  return y;
}

Eigen::Matrix<double, kImuDim, 1> boxminus(const ImuNominal& x2, const ImuNominal& x1) {
  Eigen::Matrix<double, kImuDim, 1> d;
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
  // closed form for constant body-frame rate and specific force (file doc of filter.hpp)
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

bool predictCorners(const CameraModel& cam, const Pose& T_ref_imu, const Pose& T_imu_cam, const Pose& T_ref_tag,
                    double size, Vec8* z, Mat8x6* H_imu, Mat8x6* H_tag, Mat8x6* H_extr) {
  const Mat3 R = T_ref_imu.R();
  const Mat3 Rc = T_imu_cam.R();
  const Mat3 Rt = T_ref_tag.R();
  const Mat3 RcT_RT = Rc.transpose() * R.transpose();
  for (int i = 0; i < 4; ++i) {
    const Vec3 c = tagCornerInTag(i, size);
    const Vec3 p_ref = T_ref_tag * c;
    const Vec3 p_imu = R.transpose() * (p_ref - T_ref_imu.p);
    const Vec3 p_cam = Rc.transpose() * (p_imu - T_imu_cam.p);
    if (!(p_cam.z() > 0.01)) return false;
    Eigen::Matrix<double, 2, 3> Jp;
    z->segment<2>(2 * i) = cam.project(p_cam, &Jp);
    // d p_cam / d(imu [dp; dth]) = Rc^T [ -R^T, hat(p_imu) ]
    if (H_imu) {
      H_imu->block<2, 3>(2 * i, 0) = Jp * (-RcT_RT);
      H_imu->block<2, 3>(2 * i, 3) = Jp * (Rc.transpose() * hat(p_imu));
    }
    // d p_cam / d(tag [dp; dth]) = Rc^T R^T [ I, -Rt hat(c) ]
    if (H_tag) {
      H_tag->block<2, 3>(2 * i, 0) = Jp * RcT_RT;
      H_tag->block<2, 3>(2 * i, 3) = Jp * (-RcT_RT * Rt * hat(c));
    }
    // d p_cam / d(extrinsics [dp; dth]) = [ -Rc^T, hat(p_cam) ]
    if (H_extr) {
      H_extr->block<2, 3>(2 * i, 0) = Jp * (-Rc.transpose());
      H_extr->block<2, 3>(2 * i, 3) = Jp * hat(p_cam);
    }
  }
  return true;
}

Eigen::Matrix<double, 8, 6> cornerModeBasis(const Vec8& z, const Mat8x6& H_tag) {
  Eigen::Matrix<double, 8, 6> A = Eigen::Matrix<double, 8, 6>::Zero();
  Vec2 centre = Vec2::Zero();
  for (int i = 0; i < 4; ++i) centre += 0.25 * z.segment<2>(2 * i);
  for (int i = 0; i < 4; ++i) {
    A(2 * i, 0) = 1.0;
    A(2 * i + 1, 1) = 1.0;
    const Vec2 d = z.segment<2>(2 * i) - centre;
    if (d.norm() > 0.0) A.block<2, 1>(2 * i, 2) = d.normalized();
  }
  A.rightCols<3>() = H_tag.rightCols<3>();
  // modified Gram-Schmidt, in column order
  Eigen::Matrix<double, 8, 6> Q = Eigen::Matrix<double, 8, 6>::Zero();
  for (int j = 0; j < 6; ++j) {
    Vec8 v = A.col(j);
    for (int k = 0; k < j; ++k) v -= Q.col(k).dot(v) * Q.col(k);
    const double n = v.norm();
    if (n > 1e-9 * std::max(1.0, A.col(j).norm())) Q.col(j) = v / n;
  }
  return Q;
}

Pose compose(const Pose& A, const Pose& B, Mat6* JA, Mat6* JB) {
  const Mat3 RA = A.R();
  if (JA) {
    // (pA + dp + RA Exp(d) pB, RA Exp(d) RB) = C [+] [dp - RA hat(pB) d; RB^T d]
    JA->setZero();
    JA->block<3, 3>(0, 0) = Mat3::Identity();
    JA->block<3, 3>(0, 3) = -RA * hat(B.p);
    JA->block<3, 3>(3, 3) = B.R().transpose();
  }
  if (JB) {
    JB->setZero();
    JB->block<3, 3>(0, 0) = RA;
    JB->block<3, 3>(3, 3) = Mat3::Identity();
  }
  return A * B;
}

KalmanResult kalmanUpdate(Eigen::MatrixXd& P, const Eigen::MatrixXd& H, const Eigen::VectorXd& r,
                          const Eigen::MatrixXd& Rm, double gate) {
  KalmanResult res;
  const Eigen::MatrixXd PHt = P * H.transpose();
  Eigen::MatrixXd S = H * PHt + Rm;
  S = 0.5 * (S + S.transpose());
  const Eigen::LLT<Eigen::MatrixXd> llt(S);
  if (llt.info() != Eigen::Success) throw RuntimeFailure("EKF update: innovation covariance not positive definite");
  res.nis = llt.matrixL().solve(r).squaredNorm();
  if (!std::isfinite(res.nis)) throw RuntimeFailure("EKF update: NIS is not finite");
  if (res.nis > gate) return res;
  res.accepted = true;
  // K = P H^T S^-1 by solving S K^T = H P
  const Eigen::MatrixXd K = llt.solve(PHt.transpose()).transpose();
  res.dx = K * r;
  // Joseph form (I - KH) P (I - KH)^T + K R K^T as rank-m corrections: M = P - K (HP); P+ = M - (M H^T) K^T + K R K^T
  const Eigen::MatrixXd M = P - K * PHt.transpose();
  P = M - (M * H.transpose()) * K.transpose() + K * Rm * K.transpose();
  P = 0.5 * (P + P.transpose()).eval();
  return res;
}

}  // namespace ekf
}  // namespace tagvio
