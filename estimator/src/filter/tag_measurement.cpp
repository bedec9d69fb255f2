// The tag measurement model (tag_measurement.hpp).
#include "tagvio/filter/tag_measurement.hpp"

#include "tagvio/frontend/pnp.hpp"

namespace tagvio::ekf {

BlockJacobian TagMeasurement::jacobian() const {
  BlockJacobian H;
  H.push_back({0, H_imu});
  if (td_col >= 0) {
    H.push_back({ImuBlock::kVelocity, H_vel});
    H.push_back({ImuBlock::kGyroBias, H_gyro_bias});
  }
  if (tag_col >= 0) H.push_back({tag_col, H_tag});
  if (extr_col >= 0) H.push_back({extr_col, H_extr});
  if (intr_col >= 0) H.push_back({intr_col, H_intr});
  if (td_col >= 0) H.push_back({td_col, H_td});
  if (scale_col >= 0) H.push_back({scale_col, H_scale});
  if (offset_col >= 0) H.push_back({offset_col, Q});
  if (shared_col >= 0) H.push_back({shared_col, Q.leftCols<3>()});
  return H;
}

Pose poseAtFrame(const StateMean& x, const Vec3& gyro, Mat6* J_pose, Eigen::Matrix<double, 6, 3>* J_vel,
                 Eigen::Matrix<double, 6, 3>* J_gyro_bias, Vec6* J_td) {
  // X' = (p + v dt, R Exp(w dt)), w = gyro - bg. With the right perturbations:
  //   dp' = dp + dt dv + v d(dt),   dθ' = Exp(w dt)^T dθ - Jr(w dt) dt dbg + w d(dt)   (Jr(w dt) w = w)
  const double dt = x.timeOffset();
  const Vec3 w = gyro - x.imu.bg;
  const Pose& X = x.imu.T_ref_imu;
  const Vec3 phi = w * dt;
  Pose Y;
  Y.p = X.p + x.imu.v * dt;
  Y.q = tagvio::boxplus(X.q, phi);
  if (J_pose) {
    J_pose->setIdentity();
    J_pose->bottomRightCorner<3, 3>() = expSO3(phi).transpose();
  }
  if (J_vel) {
    J_vel->setZero();
    J_vel->topRows<3>() = dt * Mat3::Identity();
  }
  if (J_gyro_bias) {
    J_gyro_bias->setZero();
    J_gyro_bias->bottomRows<3>() = -dt * rightJacobianSO3(phi);
  }
  if (J_td) *J_td << x.imu.v, w;
  return Y;
}

TagMeasurement measureTag(const StateMean& x, const CameraModel& cam, const TagDetection& det, const Pose& fixed_pose,
                          double size, const CornerNoiseModel& noise, const Vec3& gyro, const SecondaryCamera* other) {
  TagMeasurement m;
  m.tag_col = x.tagIndex(det.id);
  m.extr_col = x.extrinsicsIndex();
  m.intr_col = other ? -1 : x.intrinsicsIndex();
  m.td_col = x.timeOffsetIndex();
  const CameraModel& c = other ? other->camera : m.intr_col >= 0 ? x.camera() : cam;
  // the camera's pose in the IMU frame, and d(it)/d(T_imu_cam0) for the extrinsics columns
  Mat6 J_E = Mat6::Identity();
  const Pose E = other ? compose(x.T_imu_cam(), other->T_cam0_cam, &J_E) : x.T_imu_cam();
  const Pose& T_tag = m.tag_col >= 0 ? x.tag(det.id) : fixed_pose;
  Mat6 J_pose;
  Eigen::Matrix<double, 6, 3> J_vel, J_bg;
  Vec6 J_td;
  const bool shifted = m.td_col >= 0;
  const Pose X = shifted ? poseAtFrame(x, gyro, &J_pose, &J_vel, &J_bg, &J_td) : x.imu.T_ref_imu;
  Mat8x6 H_x;
  m.valid = predictCorners(c, X, E, T_tag, size, &m.z, &H_x, &m.H_tag, &m.H_extr,
                           m.intr_col >= 0 ? &m.H_intr : nullptr);
  if (!m.valid) return m;
  if (other) m.H_extr = (m.H_extr * J_E).eval();
  m.scale_col = x.tagScaleIndex();
  if (m.scale_col >= 0) {
    // corner i in ref is p + R (s a) u_i: d/ds = R a u_i; the tag Jacobian's position columns are d z_i / d(corner
    // in ref)
    const Mat3 R = T_tag.R();
    for (int i = 0; i < 4; ++i)
      m.H_scale.segment<2>(2 * i) = m.H_tag.block<2, 3>(2 * i, 0) * (R * tagCornerInTag(i, size / x.tagScale()));
  }
  if (shifted) {
    m.H_imu = H_x * J_pose;
    m.H_vel = H_x * J_vel;
    m.H_gyro_bias = H_x * J_bg;
    m.H_td = H_x * J_td;
  } else {
    m.H_imu = H_x;
  }
  if (noise.gaussMarkov() && other) {
    // the offsets of this camera's views: rho times cam0's states, the rest (1 - rho^2 of their stationary
    // covariance) white (docs/filter.md, "Tag measurement")
    const double rho = noise.options().camera_offset_correlation;
    const Eigen::Matrix<double, 8, 6> Q = cornerModeBasis(m.z, m.H_tag);
    const int oc = x.tagOffsetIndex(det.id), sc = x.sharedOffsetIndex();
    const bool use_tag = rho > 0 && oc >= 0, use_shared = rho > 0 && sc >= 0;
    if (use_tag || use_shared) m.Q = rho * Q;
    if (use_tag) {
      m.offset_col = oc;
      m.z += m.Q * x.tagOffsets(det.id);
    }
    if (use_shared) {
      m.shared_col = sc;
      m.z += m.Q.leftCols<3>() * x.sharedOffsets();
    }
    for (int i = 0; i < 4; ++i) m.r.segment<2>(2 * i) = det.corners_px[i] - m.z.segment<2>(2 * i);
    const double side = tagSidePx(det.corners_px);
    m.R = noise.whiteCovariance(Q, (gyro - x.imu.bg).norm(), side);
    const double ft = use_tag ? 1.0 - rho * rho : 1.0, fs = use_shared ? 1.0 - rho * rho : 1.0;
    for (int j = 0; j < CornerNoiseModel::kTagOffsets; ++j)
      m.R += ft * std::pow(noise.tagSigma(j, side), 2) * Q.col(j) * Q.col(j).transpose();
    for (int j = 0; j < CornerNoiseModel::kSharedOffsets; ++j)
      m.R += fs * noise.sharedSigma(j) * noise.sharedSigma(j) * Q.col(j) * Q.col(j).transpose();
    return m;
  }
  if (noise.gaussMarkov()) {
    m.Q = cornerModeBasis(m.z, m.H_tag);
    m.offset_col = x.tagOffsetIndex(det.id);
    m.shared_col = x.sharedOffsetIndex();
    if (m.offset_col >= 0) m.z += m.Q * x.tagOffsets(det.id);
    if (m.shared_col >= 0) m.z += m.Q.leftCols<3>() * x.sharedOffsets();
  }
  for (int i = 0; i < 4; ++i) m.r.segment<2>(2 * i) = det.corners_px[i] - m.z.segment<2>(2 * i);
  m.R = noise.whiteCovariance(m.Q, (gyro - x.imu.bg).norm(), tagSidePx(det.corners_px));
  return m;
}

}  // namespace tagvio::ekf
