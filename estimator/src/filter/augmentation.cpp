// A tag's pose from one view into the state and the IMU pose from a tag (tag_init.hpp; docs/filter.md, "New tags").
#include "tagvio/filter/tag_init.hpp"

#include <cmath>

#include <Eigen/Cholesky>

#include "tagvio/filter/tag_measurement.hpp"
#include "tagvio/frontend/corner_prediction.hpp"

namespace tagvio::ekf {

double attitudeSigma(const Mat6& P) { return std::sqrt(P.bottomRightCorner<3, 3>().trace() / 3.0); }

bool tagPnpPose(const TagDetection& det, double size, const CameraModel& cam, double sigma_px, double ambiguity_px,
                bool unambiguous_only, Pose* T_cam_tag, Mat6* cov) {
  const auto sols = solveTagPnp(det.corners_px, size, cam, sigma_px);
  if (sols.empty()) return false;
  if (unambiguous_only && sols.size() > 1) {
    // the other IPPE solution must be less likely by a factor 1000: its chi-square (sum of squared residuals
    // = 4 rms^2, rms over the 4 corners of |r_i|) exceeds the better one's by chi2_2(0.999) = 13.82
    const double d2 = sols[1].reprojection_rms_px * sols[1].reprojection_rms_px -
                      sols[0].reprojection_rms_px * sols[0].reprojection_rms_px;
    if (4.0 * std::abs(d2) / (sigma_px * sigma_px) < kPnpDecisionChi2) return false;
  }
  size_t best = 0;
  if (sols.size() > 1 && std::abs(sols[1].reprojection_rms_px - sols[0].reprojection_rms_px) < ambiguity_px) {
    // ambiguous: take the solution whose face normal points more towards the camera
    auto facing = [](const PnpSolution& s) { return -s.T_cam_tag.R().col(2).dot(s.T_cam_tag.p.normalized()); };
    if (facing(sols[1]) > facing(sols[0])) best = 1;
  }
  *T_cam_tag = sols[best].T_cam_tag;
  *cov = sols[best].covariance;
  return true;
}

namespace {
// A single view's PnP linearised at its solution C: the corners z, their Jacobian J w.r.t. T_cam_tag, the PnP's
// corner sensitivity G = (J^T J)^-1 J^T (e_C = -G e_z), and with `intrinsics` the corners w.r.t. them
struct PnpLinearisation {
  bool valid = false;
  Vec8 z;
  Mat8x6 J;
  Eigen::Matrix<double, 6, 8> G;
  Eigen::Matrix<double, 8, Eigen::Dynamic> H_k;
};
PnpLinearisation linearisePnp(const CameraModel& cam, const Pose& C, double size, bool intrinsics) {
  PnpLinearisation l;
  l.valid = predictCorners(cam, Pose(), Pose(), C, size, &l.z, nullptr, &l.J, nullptr, intrinsics ? &l.H_k : nullptr);
  if (l.valid) l.G = (l.J.transpose() * l.J).ldlt().solve(l.J.transpose());
  return l;
}
}  // namespace

Vec6 pnpScaleJacobian(const Pose& C, double scale) {
  // the views of a tag of edge s a are those of the pose (R, p s / scale) for one of edge a: dp/ds = p / s
  Vec6 J = Vec6::Zero();
  J.head<3>() = C.p / scale;
  return J;
}

Eigen::MatrixXd pnpIntrinsicsJacobian(const CameraModel& cam, const Pose& C, double size) {
  const PnpLinearisation l = linearisePnp(cam, C, size, true);
  if (!l.valid) return Eigen::MatrixXd();
  return -l.G * l.H_k;
}

void augmentTag(EkfState& s, int id, const Pose& C, const Mat6& Sigma, const CameraModel& cam, double size,
                const CornerNoiseModel& noise, const Vec3& gyro) {
  // T_ref_tag = (X * T_imu_cam) * T_cam_tag and its Jacobians, X the IMU pose at the frame (poseAtFrame)
  const int n = s.dim();
  const int td = s.x.timeOffsetIndex();
  Mat6 J_X0 = Mat6::Identity();
  Eigen::Matrix<double, 6, 3> J_vel, J_bg;
  Vec6 J_td;
  const Pose X = td >= 0 ? poseAtFrame(s.x, gyro, &J_X0, &J_vel, &J_bg, &J_td) : s.x.imu.T_ref_imu;
  Mat6 J_X1, J_E1, J_XE, J_C;
  const Pose XE = compose(X, s.x.T_imu_cam(), &J_X1, &J_E1);
  const Pose T = compose(XE, C, &J_XE, &J_C);
  // the new block's error as a linear function of the state's errors, e_T = A e_x + J_C e_C(noise)
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(6, n);
  const Mat6 J_X = J_XE * J_X1;
  A.leftCols<6>() = J_X * J_X0;
  if (td >= 0) {
    A.middleCols<3>(ImuBlock::kVelocity) = J_X * J_vel;
    A.middleCols<3>(ImuBlock::kGyroBias) = J_X * J_bg;
    A.col(td) = J_X * J_td;
  }
  if (const int e = s.x.extrinsicsIndex(); e >= 0) A.middleCols<6>(e) = J_XE * J_E1;
  if (const int c = s.x.tagScaleIndex(); c >= 0) A.col(c) = J_C * pnpScaleJacobian(C, s.x.tagScale());
  const int k = s.x.intrinsicsIndex();
  Mat6 Sigma_C = Sigma;
  const PnpLinearisation l =
      k >= 0 || noise.gaussMarkov() ? linearisePnp(cam, C, size, k >= 0) : PnpLinearisation{};
  // the PnP pose moves with the intrinsics it was made with: e_C = -G H_k e_k + ...
  if (l.valid && k >= 0) A.middleCols(k, l.H_k.cols()) = -J_C * l.G * l.H_k;
  if (l.valid && noise.gaussMarkov()) {
    // the view's corner error is Q c + Q_s g + n, so its PnP error is -G (Q c + Q_s g + n) with
    // G = (J^T J)^-1 J^T (J: the corners w.r.t. T_cam_tag): the block enters correlated with the offsets, or the
    // next views (same offsets, decayed) would read as independent confirmations of it
    const Eigen::Matrix<double, 6, 8>& G = l.G;
    const Eigen::Matrix<double, 8, 6> Q = cornerModeBasis(l.z, l.J);
    if (const int o = s.x.tagOffsetIndex(id); o >= 0) A.middleCols<6>(o) = -J_C * G * Q;
    if (const int g = s.x.sharedOffsetIndex(); g >= 0) A.middleCols<3>(g) = -J_C * G * Q.leftCols<3>();
    std::array<Vec2, 4> z_px;
    for (int i = 0; i < 4; ++i) z_px[static_cast<size_t>(i)] = l.z.segment<2>(2 * i);
    Sigma_C = G * noise.whiteCovariance(Q, (gyro - s.x.imu.bg).norm(), tagSidePx(z_px)) * G.transpose();
  }
  // augmentation: P_tx = A P, P_tt = A P A^T + J_C Sigma_C J_C^T
  const Eigen::MatrixXd Cx = A * s.P;
  const Mat6 P_tt = Cx * A.transpose() + J_C * Sigma_C * J_C.transpose();
  s.addTag(id, T, Cx, P_tt);
}

namespace {
// X = A * C^-1 * E^-1 and its Jacobians w.r.t. A (tag), C (T_cam_tag), E (T_imu_cam)
Pose poseChain(const Pose& A, const Pose& C, const Pose& E, Mat6* J_A, Mat6* J_C, Mat6* J_E) {
  Mat6 J_A1, J_Ci, J_AC, J_Ei;
  const Pose ACi = compose(A, C.inverse(), &J_A1, &J_Ci);
  const Pose X = compose(ACi, E.inverse(), &J_AC, &J_Ei);
  if (J_A) *J_A = J_AC * J_A1;
  if (J_C) *J_C = J_AC * J_Ci * jacobianInverse(C);
  if (J_E) *J_E = J_Ei * jacobianInverse(E);
  return X;
}
}  // namespace

Pose imuPoseFromTag(const Pose& T_ref_tag, const Pose& T_cam_tag, const Pose& T_imu_cam, const Mat6& Sigma,
                    Mat6* covariance) {
  Mat6 J_C;
  const Pose X = poseChain(T_ref_tag, T_cam_tag, T_imu_cam, nullptr, &J_C, nullptr);
  if (covariance) *covariance = J_C * Sigma * J_C.transpose();
  return X;
}

void seedImuPoseFromTag(EkfState& s, int id, const Pose& A, const Pose& C, const Mat6& Sigma,
                        const Eigen::MatrixXd& E_k) {
  Mat6 J_A, J_C, J_E;
  s.x.imu.T_ref_imu = poseChain(A, C, s.x.T_imu_cam(), &J_A, &J_C, &J_E);
  Eigen::MatrixXd Jx = Eigen::MatrixXd::Zero(6, s.dim());
  if (const int o = s.x.tagIndex(id); o >= 0) Jx.middleCols<6>(o) = J_A;
  if (const int e = s.x.extrinsicsIndex(); e >= 0) Jx.middleCols<6>(e) = J_E;
  if (const int k = s.x.intrinsicsIndex(); k >= 0 && E_k.size() > 0) Jx.middleCols(k, E_k.cols()) = J_C * E_k;
  if (const int c = s.x.tagScaleIndex(); c >= 0) Jx.col(c) = J_C * pnpScaleJacobian(C, s.x.tagScale());
  // Jx has no pose columns, so P stays positive definite
  const Eigen::MatrixXd Cx = Jx * s.P;
  s.P.topRows<6>() = Cx;
  s.P.leftCols<6>() = Cx.transpose();
  s.P.topLeftCorner<6, 6>() = Cx * Jx.transpose() + J_C * Sigma * J_C.transpose();
}

}  // namespace tagvio::ekf
