// Corner prediction and pose composition with analytic Jacobians (corner_prediction.hpp).
#include "tagvio/frontend/corner_prediction.hpp"

#include <algorithm>

namespace tagvio {

bool predictCorners(const CameraModel& cam, const Pose& T_ref_imu, const Pose& T_imu_cam, const Pose& T_ref_tag,
                    double size, Vec8* z, Mat8x6* H_imu, Mat8x6* H_tag, Mat8x6* H_extr,
                    Eigen::Matrix<double, 8, Eigen::Dynamic>* H_intr) {
  if (H_intr) H_intr->resize(8, cam.numIntrinsics());
  Eigen::Matrix<double, 2, Eigen::Dynamic> Jk;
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
    z->segment<2>(2 * i) = cam.project(p_cam, &Jp, H_intr ? &Jk : nullptr);
    if (H_intr) H_intr->middleRows<2>(2 * i) = Jk;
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

}  // namespace tagvio
