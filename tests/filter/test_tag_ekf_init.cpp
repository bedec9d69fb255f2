// Tag initialisation and start-up: the filter's covariance after augmentation equals the one from numerical Jacobians
// of the whole chain (IMU pose, extrinsics, corner pixels -> PnP -> composed pose), in the world of filter_world.hpp.
#include "filter_world.hpp"

namespace tagvio {
namespace {

using namespace filter_test;

// ---------------------------------------------------------------------------------------------------------------
// tag initialisation and start-up: the filter's covariance after augmentation equals the one from numerical
// Jacobians of the whole chain (IMU pose, extrinsics, corner pixels -> PnP -> composed pose)

// best PnP solution for corners, nearest to `near` if given
Pose pnpNear(const TagDetection& d, double size, const CameraModel& cam, const Pose* near) {
  const auto sols = solveTagPnp(d.corners_px, size, cam, 1.0);
  EXPECT_FALSE(sols.empty());
  if (!near) return sols.front().T_cam_tag;
  size_t best = 0;
  for (size_t i = 1; i < sols.size(); ++i)
    if (boxminus(sols[i].T_cam_tag, *near).norm() < boxminus(sols[best].T_cam_tag, *near).norm()) best = i;
  return sols[best].T_cam_tag;
}

// numerical Jacobian of g(corners) (8 pixel coordinates) in the tangent of the result
template <class F>
Eigen::Matrix<double, 6, 8> cornerJacobian(const TagDetection& d, const F& g) {
  const double h = 1e-4;
  const Pose g0 = g(d);
  Eigen::Matrix<double, 6, 8> J;
  for (int k = 0; k < 8; ++k) {
    TagDetection a = d, b = d;
    a.corners_px[k / 2][k % 2] += h;
    b.corners_px[k / 2][k % 2] -= h;
    J.col(k) = (boxminus(g(a), g0) - boxminus(g(b), g0)) / (2 * h);
  }
  return J;
}

// numerical Jacobian of g(T) in the tangents of T and of the result
template <class F>
Mat6 poseJacobian(const Pose& T, const F& g) {
  const double h = 1e-6;
  const Pose g0 = g(T);
  Mat6 J;
  for (int k = 0; k < 6; ++k) {
    const Vec6 e = Vec6::Unit(k) * h;
    J.col(k) = (boxminus(g(boxplus(T, e)), g0) - boxminus(g(boxplus(T, Vec6(-e))), g0)) / (2 * h);
  }
  return J;
}

double relErr(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a - b).norm() / b.norm(); }

// feed noise-free IMU of the analytic world for [t0, t1] at 200 Hz, and frames of the listed tags every 10 samples
void feedWorld(TagEkf& ekf, const World& w, const CameraModel& cam, double t0, double t1, const std::vector<int>& ids) {
  const double dt = 0.005;
  for (int k = 0; t0 + k * dt <= t1 + 1e-12; ++k) {
    const double t = t0 + k * dt;
    ImuSample s;
    s.t_ns = static_cast<int64_t>(std::llround(t * 1e9));
    s.gyro = w.rate(t);
    s.accel = w.rot(t).transpose() * (w.acc(t) - Vec3(0, 0, -kG));
    ekf.addImu(s);
    if (k % 10 != 0) continue;
    std::vector<TagDetection> dets;
    for (int id : ids) {
      TagDetection d;
      if (project(w, cam, t, id, &d)) dets.push_back(d);
    }
    ekf.addFrame(s.t_ns, dets);
  }
}

TEST(TagEkf, StartUpCovarianceMatchesNumericalChain) {
  const Calibration calib = viSensor();
  const World w = makeWorld(calib);
  FilterConfig cfg = testConfig();
  cfg.extrinsics.estimate = true;
  cfg.extrinsics.sigma_pos = 0.004;
  cfg.extrinsics.sigma_rot = 0.006;
  TagEkf ekf(calib, cfg);
  // IMU only for the gravity window, then the first frame sees the reference tag: start-up
  feedWorld(ekf, w, calib.camera, 0.0, 0.3, {});
  ASSERT_FALSE(ekf.initialised());
  const double t = 0.3;
  TagDetection d0;
  ASSERT_TRUE(project(w, calib.camera, t, 0, &d0));
  ekf.addFrame(static_cast<int64_t>(std::llround(t * 1e9)), {d0});
  ASSERT_TRUE(ekf.initialised());
  ASSERT_EQ(ekf.stateDim(), ekf::kImuDim + 6);
  const Eigen::MatrixXd& P = ekf.covarianceAtLastFrame();
  const int e = ekf::kImuDim;

  // T_ref_imu = T_ref_tag0 (identity) * PnP(corners)^-1 * T_imu_cam^-1
  const Pose E = calib.T_imu_cam;
  const Pose C0 = pnpNear(d0, 0.1, calib.camera, nullptr);
  const auto J_z = cornerJacobian(d0, [&](const TagDetection& d) {
    return Pose(pnpNear(d, 0.1, calib.camera, &C0).inverse() * E.inverse());
  });
  const Mat6 J_E = poseJacobian(E, [&](const Pose& Ex) { return Pose(C0.inverse() * Ex.inverse()); });
  Mat6 P_E = Mat6::Zero();
  P_E.diagonal() << 1.6e-5, 1.6e-5, 1.6e-5, 3.6e-5, 3.6e-5, 3.6e-5;
  const double s2 = cfg.update.sigma_px * cfg.update.sigma_px;
  const Mat6 P_xx = s2 * J_z * J_z.transpose() + J_E * P_E * J_E.transpose();
  const Mat6 P_xe = J_E * P_E;
  const double e_xx = relErr(P.topLeftCorner<6, 6>(), P_xx), e_xe = relErr(P.block<6, 6>(0, e), P_xe);
  std::printf("start-up chain: relative error pose block %.2e, pose-extrinsics block %.2e\n", e_xx, e_xe);
  EXPECT_LT(e_xx, 1e-4);
  EXPECT_LT(e_xe, 1e-4);
  EXPECT_LT(relErr(P.block<6, 6>(e, e), P_E), 1e-12);
  // the pose really came from this chain
  EXPECT_LT(boxminus(ekf.state().T_ref_imu, Pose(C0.inverse() * E.inverse())).norm(), 1e-9);
}

TEST(TagEkf, NewTagAugmentationMatchesNumericalChain) {
  const Calibration calib = viSensor();
  const World w = makeWorld(calib);
  FilterConfig cfg = testConfig();
  cfg.extrinsics.estimate = true;
  TagEkf ekf(calib, cfg);
  // the first frame after 3 s that sees tag 17
  double t = 3.0;
  TagDetection d;
  while (t < 20.0 && !project(w, calib.camera, t, 17, &d)) t += 0.05;
  ASSERT_LT(t, 20.0);
  // converge on tags 0 and 5 until then; then augment the state with tag 17 from that view's PnP
  feedWorld(ekf, w, calib.camera, 0.0, t, {0, 5});
  ASSERT_TRUE(ekf.initialised());
  ASSERT_EQ(ekf.tagIds().size(), 1u);
  ekf::EkfState s = ekf.ekfState();
  const Eigen::MatrixXd P0 = s.P;
  const int n0 = static_cast<int>(P0.rows());
  const Pose X = s.x.imu.T_ref_imu, E = s.x.T_imu_cam();
  const Pose C0 = pnpNear(d, 0.14, calib.camera, nullptr);
  Mat6 Sigma = Mat6::Zero();
  for (const auto& sol : solveTagPnp(d.corners_px, 0.14, calib.camera, cfg.update.sigma_px))
    if (boxminus(sol.T_cam_tag, C0).norm() < 1e-12) Sigma = sol.covariance;
  ekf::augmentTag(s, 17, C0, Sigma, calib.camera, 0.14, ekf::CornerNoiseModel(ekf::CornerNoiseOptions::white(), cfg.update.sigma_px));
  ASSERT_EQ(s.x.tagIds().size(), 2u);
  ASSERT_EQ(s.x.tagIds()[1], 17);
  const Eigen::MatrixXd& P1 = s.P;
  const int o = ekf::kImuDim + 6;  // slot of the new tag, before the extrinsics
  ASSERT_EQ(s.x.tagIndex(17), o);
  const int e0 = n0 - 6;           // extrinsics before / after
  const int e1 = n0;
  ASSERT_EQ(s.x.extrinsicsIndex(), e1);

  // T_ref_tag = T_ref_imu * T_imu_cam * PnP(corners), all Jacobians numerical
  const Mat6 J_X = poseJacobian(X, [&](const Pose& Xx) { return Pose(Xx * E * C0); });
  const Mat6 J_E = poseJacobian(E, [&](const Pose& Ex) { return Pose(X * Ex * C0); });
  const auto J_z = cornerJacobian(d, [&](const TagDetection& dd) {
    return Pose(X * E * pnpNear(dd, 0.14, calib.camera, &C0));
  });
  // J over the whole old state: IMU pose and extrinsics columns
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(6, n0);
  J.leftCols<6>() = J_X;
  J.middleCols<6>(e0) = J_E;
  const Eigen::MatrixXd P_tt = J * P0 * J.transpose() + cfg.update.sigma_px * cfg.update.sigma_px * J_z * J_z.transpose();
  const Eigen::MatrixXd P_tx = J * P0;
  // new layout: [old IMU + tags (o cols) | new tag | extrinsics]
  Eigen::MatrixXd P_tx_filter(6, n0);
  P_tx_filter << P1.block(o, 0, 6, o), P1.block(o, e1, 6, 6);
  const double e_tt = relErr(P1.block<6, 6>(o, o), P_tt), e_tx = relErr(P_tx_filter, P_tx);
  std::printf("new-tag chain: relative error tag block %.2e, cross block %.2e\n", e_tt, e_tx);
  EXPECT_LT(e_tt, 1e-4);
  EXPECT_LT(e_tx, 1e-4);
  // the old blocks are untouched
  EXPECT_LT(relErr(P1.topLeftCorner(o, o), P0.topLeftCorner(o, o)), 1e-14);
  EXPECT_LT(relErr(P1.bottomRightCorner(6, 6), P0.bottomRightCorner(6, 6)), 1e-14);
  EXPECT_LT(boxminus(s.x.tag(17), Pose(X * E * C0)).norm(), 1e-9);
}

// the state of a filter that has converged on tags 0 and 5 of the analytic world until the first frame after 3 s
// that sees tag 17, and that view of tag 17
bool stateBeforeTag17(const Calibration& calib, const FilterConfig& cfg, ekf::EkfState* s, TagDetection* d) {
  const World w = makeWorld(calib);
  double t = 3.0;
  while (t < 20.0 && !project(w, calib.camera, t, 17, d)) t += 0.05;
  if (t >= 20.0) return false;
  TagEkf ekf(calib, cfg);
  feedWorld(ekf, w, calib.camera, 0.0, t, {0, 5});
  if (!ekf.initialised()) return false;
  *s = ekf.ekfState();
  return true;
}

// with the online calibration in the state (intrinsics, time offset): the new tag's pose is
// poseAtFrame(x) * T_imu_cam * PnP(corners, x's camera); its cross-covariance with every block equals the one from
// the numerical derivative of that whole chain through StateMean::boxplus (the intrinsics columns re-solve the PnP
// with the perturbed camera), at a nonzero time offset, velocity and body rate
TEST(TagEkf, NewTagAugmentationWithOnlineCalibrationMatchesNumericalChain) {
  const Calibration calib = viSensor();
  const FilterConfig cfg = testConfig();
  TagDetection d;
  ekf::EkfState s;
  ASSERT_TRUE(stateBeforeTag17(calib, cfg, &s, &d));
  s.x.setCalibratedCamera(calib.camera);
  const int nk = calib.camera.numIntrinsics();
  s.addIntrinsics(Eigen::MatrixXd::Identity(nk, nk) * 4.0);
  s.addTimeOffset(0.01);
  s.addTagScale(0.1);
  // correlate the new blocks with the pose, as updates do, and move dt and the tag size scale off their start
  const int k = s.x.intrinsicsIndex(), td = s.x.timeOffsetIndex(), sc = s.x.tagScaleIndex();
  s.P(0, k) = s.P(k, 0) = 0.3 * std::sqrt(s.P(0, 0) * s.P(k, k));
  s.P(4, td) = s.P(td, 4) = -0.2 * std::sqrt(s.P(4, 4) * s.P(td, td));
  s.P(2, sc) = s.P(sc, 2) = 0.25 * std::sqrt(s.P(2, 2) * s.P(sc, sc));
  Eigen::VectorXd dx = Eigen::VectorXd::Zero(s.dim());
  dx(td) = 0.004;
  dx(sc) = -0.02;
  s.correct(dx);
  s.x.imu.v = Vec3(0.3, -0.2, 0.25);
  const Vec3 gyro(0.6, -0.4, 0.9);
  const Eigen::MatrixXd P0 = s.P;
  const int n0 = static_cast<int>(P0.rows());
  const CameraModel& cam = s.x.camera();
  const double size = 0.14 * s.x.tagScale();  // as the filter hands it over
  const Pose C0 = pnpNear(d, size, cam, nullptr);
  const ekf::CornerNoiseModel white(ekf::CornerNoiseOptions::white(), cfg.update.sigma_px);
  const ekf::StateMean x0 = s.x;
  ekf::augmentTag(s, 17, C0, Mat6::Identity(), cam, size, white, gyro);
  const int o = s.x.tagIndex(17);
  ASSERT_EQ(o, ekf::kImuDim + 6);
  EXPECT_LT(boxminus(s.x.tag(17), Pose(ekf::poseAtFrame(x0, gyro) * x0.T_imu_cam() * C0)).norm(), 1e-12);

  // A: d T_ref_tag / d(old state), numerically through boxplus
  auto chain = [&](const ekf::StateMean& x) {
    return Pose(ekf::poseAtFrame(x, gyro) * x.T_imu_cam() * pnpNear(d, 0.14 * x.tagScale(), x.camera(), &C0));
  };
  const Pose T0 = chain(x0);
  Eigen::MatrixXd A(6, n0);
  for (int c = 0; c < n0; ++c) {
    const double h = c >= k && c < k + nk ? 1e-4 : 1e-6;
    Eigen::VectorXd e = Eigen::VectorXd::Zero(n0);
    e(c) = h;
    A.col(c) = (boxminus(chain(x0.boxplus(e)), T0) - boxminus(chain(x0.boxplus(-e)), T0)) / (2 * h);
  }
  const Eigen::MatrixXd P_tx = A * P0;
  Eigen::MatrixXd P_tx_filter(6, n0);
  P_tx_filter << s.P.block(o, 0, 6, o), s.P.block(o, o + 6, 6, n0 - o);
  const double e_tx = relErr(P_tx_filter, P_tx);
  // the intrinsics and time-offset columns alone
  const double e_k = relErr(s.P.block(o, k + 6, 6, nk), P_tx.middleCols(k, nk));
  const double e_td = relErr(s.P.block(o, td + 6, 6, 1), P_tx.col(td));
  const double e_sc = relErr(s.P.block(o, sc + 6, 6, 1), P_tx.col(sc));
  std::printf("new-tag chain with online calibration: relative error cross block %.2e (intrinsics %.2e, time "
              "offset %.2e, tag size scale %.2e)\n", e_tx, e_k, e_td, e_sc);
  EXPECT_LT(e_tx, 1e-4);
  EXPECT_LT(e_k, 1e-4);
  EXPECT_LT(e_td, 1e-4);
  EXPECT_LT(e_sc, 1e-4);
  EXPECT_GT(A.col(td).norm(), 0.1);
  EXPECT_GT(A.col(sc).norm(), 0.1);  // the tag ~0.5 m away moves 5 mm per 1 % of size
  EXPECT_GT(A.middleCols(k, nk).norm(), 1e-4);
}

// the same augmentation under the Gauss-Markov corner model: the view's corners carry the tag's own offsets and
// the shared ones, so the new block is correlated with both through the PnP's numerical corner Jacobian J_z
// (corner error Q c + Q_s g + n: tag error -J_z (Q c + Q_s g) - J_z n), and its white part is the model's
TEST(TagEkf, NewTagAugmentationWithCornerOffsetsMatchesNumericalChain) {
  const Calibration calib = viSensor();
  const FilterConfig cfg = testConfig();
  TagDetection d;
  ekf::EkfState s0;
  ASSERT_TRUE(stateBeforeTag17(calib, cfg, &s0, &d));
  ekf::CornerNoiseOptions opt;
  opt.model = ekf::CornerNoiseOptions::Model::GaussMarkov;
  opt.white_px = {{0.05, 0.06, 0.07}};
  opt.tag_sigma_px = {{0.03, 0.02, 0.025, 0.01}};
  opt.tag_time_s = {{0.4, 0.3, 0.3, 0.2}};
  opt.shared_sigma_px = {{0.01, 0.02, 0.015}};
  opt.shared_time_s = {{0.4, 0.4, 0.4}};
  const ekf::CornerNoiseModel model(opt, 1.0);
  ekf::EkfState s = s0;
  s.addSharedOffsets(Vec3(0.01, 0.02, 0.015));
  Vec6 sig;
  for (int j = 0; j < 6; ++j) sig(j) = model.tagSigma(j);
  s.addTagOffsets(17, sig);
  // correlate the offsets with the pose, as updates do
  const int g = s.x.sharedOffsetIndex(), oc = s.x.tagOffsetIndex(17);
  s.P(0, g + 1) = s.P(g + 1, 0) = 0.3 * std::sqrt(s.P(0, 0) * s.P(g + 1, g + 1));
  s.P(4, oc + 2) = s.P(oc + 2, 4) = -0.2 * std::sqrt(s.P(4, 4) * s.P(oc + 2, oc + 2));
  const Eigen::MatrixXd P0 = s.P;
  const int n0 = static_cast<int>(P0.rows());
  const Pose X = s.x.imu.T_ref_imu, E = s.x.T_imu_cam();
  const Pose C0 = pnpNear(d, 0.14, calib.camera, nullptr);
  ekf::augmentTag(s, 17, C0, Mat6::Identity(), calib.camera, 0.14, model);
  const int o = s.x.tagIndex(17);
  ASSERT_EQ(o, ekf::kImuDim + 6);

  Vec8 z;
  Mat8x6 J;
  ASSERT_TRUE(predictCorners(calib.camera, Pose(), Pose(), C0, 0.14, &z, nullptr, &J));
  const Eigen::Matrix<double, 8, 6> Q = cornerModeBasis(z, J);
  const Mat6 J_X = poseJacobian(X, [&](const Pose& Xx) { return Pose(Xx * E * C0); });
  const auto J_z = cornerJacobian(d, [&](const TagDetection& dd) {
    return Pose(X * E * pnpNear(dd, 0.14, calib.camera, &C0));
  });
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(6, n0);
  A.leftCols<6>() = J_X;
  A.middleCols<3>(g) = -J_z * Q.leftCols<3>();
  A.middleCols<6>(oc) = -J_z * Q;
  const Eigen::MatrixXd P_tt = A * P0 * A.transpose() + J_z * model.whiteCovariance(Q) * J_z.transpose();
  const Eigen::MatrixXd P_tx = A * P0;
  // new layout: [IMU + tag 5 (o cols) | new tag | shared offsets | tag offsets]
  Eigen::MatrixXd P_tx_filter(6, n0);
  P_tx_filter << s.P.block(o, 0, 6, o), s.P.block(o, o + 6, 6, n0 - o);
  const double e_tt = relErr(s.P.block<6, 6>(o, o), P_tt), e_tx = relErr(P_tx_filter, P_tx);
  std::printf("new-tag chain with corner offsets: relative error tag block %.2e, cross block %.2e\n", e_tt, e_tx);
  EXPECT_LT(e_tt, 1e-4);
  EXPECT_LT(e_tx, 1e-4);
  // the basis is a full orthonormal one here, so the offset columns of A are not trivially zero
  EXPECT_LT((Q.transpose() * Q - Mat6::Identity()).norm(), 1e-9);
}


}  // namespace
}  // namespace tagvio
