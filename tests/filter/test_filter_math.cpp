// filter maths: Gamma functions, propagation Jacobian, the tag measurement's Jacobian over the state layout, the
// Kalman update, each checked against an independent numerical computation.
#include <algorithm>
#include <cstdio>
#include <random>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include <gtest/gtest.h>

#include "tagvio/filter/tag_ekf.hpp"
#include "tagvio/filter/update.hpp"
#include "tagvio/frontend/corner_prediction.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio {
namespace {

using ekf::ImuNominal;
using ekf::kImuDim;

ImuNominal someState() {
  ImuNominal x;
  x.T_ref_imu = Pose(expQuat(Vec3(0.3, -0.5, 1.1)), Vec3(0.2, -0.4, 0.7));
  x.v = Vec3(0.4, -0.2, 0.3);
  x.ba = Vec3(0.05, -0.08, 0.1);
  x.bg = Vec3(0.01, 0.02, -0.015);
  x.R_g = expQuat(Vec3(0.2, -0.1, 0.4));
  return x;
}

// numerical Gamma_k(phi) = int_0^1 (1 - s)^(k-1) Exp(s phi) ds (k = 1, 2) by Simpson's rule
Mat3 numericGamma(const Vec3& phi, int k) {
  const int n = 2000;
  Mat3 sum = Mat3::Zero();
  for (int i = 0; i <= n; ++i) {
    const double s = double(i) / n;
    const double w = (i == 0 || i == n) ? 1.0 : (i % 2 ? 4.0 : 2.0);
    sum += w * (k == 1 ? 1.0 : (1.0 - s)) * expSO3(s * phi);
  }
  return sum / (3.0 * n);
}

TEST(FilterMath, GammaFunctionsMatchQuadrature) {
  for (const Vec3& phi : {Vec3(1e-8, 0, 0), Vec3(0.01, -0.02, 0.03), Vec3(0.04, 0.0, 0.0), Vec3(0.3, -0.2, 0.5),
                          Vec3(0.0, 2.5, -1.0)}) {
    EXPECT_LT((ekf::gamma1(phi) - numericGamma(phi, 1)).norm(), 1e-10) << phi.transpose();
    EXPECT_LT((ekf::gamma2(phi) - numericGamma(phi, 2)).norm(), 1e-10) << phi.transpose();
  }
  // both sides of the series / closed-form switch at 0.05 rad
  for (const double t : {0.0499999, 0.0500001}) {
    const Vec3 phi(0.6 * t, -0.8 * t, 0.0);
    EXPECT_LT((ekf::gamma2(phi) - numericGamma(phi, 2)).norm(), 1e-12) << t;
  }
}

TEST(FilterMath, BoxplusBoxminusRoundTrip) {
  const ImuNominal x = someState();
  Eigen::Matrix<double, kImuDim, 1> d;
  for (int i = 0; i < kImuDim; ++i) d(i) = 0.01 * (i + 1) * (i % 2 ? -1 : 1);
  EXPECT_LT((ekf::boxminus(ekf::boxplus(x, d), x) - d).norm(), 1e-12);
}

TEST(FilterMath, GravityJacobianMatchesNumerical) {
  const Quat Rg = expQuat(Vec3(0.3, -0.2, 0.7));
  const auto J = ekf::gravityJacobian(Rg, 9.81);
  for (int k = 0; k < 2; ++k) {
    Vec3 d = Vec3::Zero();
    d(k) = 1e-6;
    const Vec3 num = (ekf::gravityRef(boxplus(Rg, d), 9.81) - ekf::gravityRef(boxplus(Rg, Vec3(-d)), 9.81)) / 2e-6;
    EXPECT_LT((num - J.col(k)).norm(), 1e-8);
  }
}

// Phi against the numerical Jacobian of the closed-form mean propagation, every error-state component
TEST(FilterMath, PropagationJacobianMatchesNumerical) {
  const ImuNominal x = someState();
  const Vec3 gyro(0.8, -1.2, 1.5), accel(1.5, -2.0, 9.5);
  const double g = 9.81;
  const ImuNoise noise;
  for (double dt : {0.005, 0.0025}) {
    ekf::Mat17 Qd;
    const ekf::Mat17 Phi = ekf::propagationJacobian(x, gyro, accel, dt, g, noise, &Qd);
    const ImuNominal y = ekf::propagateMean(x, gyro, accel, dt, g);
    ekf::Mat17 Jnum;
    const double eps = 1e-6;
    for (int k = 0; k < kImuDim; ++k) {
      Eigen::Matrix<double, kImuDim, 1> d = Eigen::Matrix<double, kImuDim, 1>::Zero();
      d(k) = eps;
      const auto yp = ekf::propagateMean(ekf::boxplus(x, d), gyro, accel, dt, g);
      const auto ym = ekf::propagateMean(ekf::boxplus(x, -d), gyro, accel, dt, g);
      Jnum.col(k) = (ekf::boxminus(yp, y) - ekf::boxminus(ym, y)) / (2 * eps);
    }
    // second-order exact: residual O(dt^3 |w|^2 |a|) ~ 1e-6 at 5 ms for these rates (a first-order Phi misses
    // terms of dt^2 |w| |a| / 2 ~ 1e-4); halving dt must shrink it about 8 times
    const double err = (Phi - Jnum).cwiseAbs().maxCoeff();
    EXPECT_LT(err, 4e-6 * std::pow(dt / 0.005, 3)) << "dt " << dt;
    EXPECT_GT(Qd(3, 3), 0.0);
    EXPECT_NEAR(Qd(6, 6), noise.accel_noise * noise.accel_noise * dt, 1e-18);
  }
}

// the rotation of the whole estimate about the reference (ekf::rotationNullspace) is invisible to the IMU: the
// transition carries N(x) to N(f(x)) up to the discretisation, and N is the derivative of that rotation
TEST(FilterMath, RotationNullspaceIsPropagatedAndMatchesTheRotation) {
  const ImuNominal x = someState();
  const Vec3 gyro(0.8, -1.2, 1.5), accel(1.5, -2.0, 9.5);
  const double g = 9.81;
  const ImuNoise noise;
  const double dt = 0.005;
  const ekf::Mat17 Phi = ekf::propagationJacobian(x, gyro, accel, dt, g, noise);
  const ImuNominal y = ekf::propagateMean(x, gyro, accel, dt, g);
  const auto N0 = ekf::rotationNullspace(x, g);
  const auto N1 = ekf::rotationNullspace(y, g);
  EXPECT_LT((Phi * N0 - N1).cwiseAbs().maxCoeff(), 1e-5);
  // numerical: rotate every part of the state by Exp(eps e_k) about the origin, boxminus against x
  const double eps = 1e-6;
  for (int k = 0; k < 3; ++k) {
    auto rotated = [&](double s) {
      const Mat3 Q = expSO3(s * Vec3::Unit(k));
      ImuNominal r = x;
      r.T_ref_imu = Pose(Quat(Q) * x.T_ref_imu.q, Q * x.T_ref_imu.p);
      r.v = Q * x.v;
      r.R_g = Quat(Q) * x.R_g;  // the gravity direction rotates; its rotation about itself is not a state
      return r;
    };
    const Eigen::VectorXd d = (ekf::boxminus(rotated(eps), x) - ekf::boxminus(rotated(-eps), x)) / (2 * eps);
    // the 2-dim gravity error: compare the resulting gravity vectors, not the (gauge-dependent) R_g tangent
    const Vec3 dg_num = ekf::gravityJacobian(x.R_g, g) * d.segment<2>(15);
    const Vec3 dg_N = ekf::gravityJacobian(x.R_g, g) * N0.col(k).segment<2>(15);
    EXPECT_LT((d.head<15>() - N0.col(k).head<15>()).norm(), 1e-6) << k;
    EXPECT_LT((dg_num - dg_N).norm(), 1e-6) << k;
  }
}

// the dense Jacobian of m (measureTag at x) against the numerical derivative of the residual through
// StateMean::boxplus, the perturbation the update applies (r = z_measured - h(x): dr/dx = -H)
void expectJacobianMatchesNumerical(const ekf::StateMean& x, const CameraModel& cam, const TagDetection& det,
                                    const ekf::CornerNoiseModel& noise, const ekf::TagMeasurement& m,
                                    const Vec3& gyro = Vec3::Zero(), const ekf::SecondaryCamera* other = nullptr) {
  const int n = x.dim();
  const Eigen::MatrixXd H = ekf::denseJacobian(m.jacobian(), n);
  const double eps = 1e-6;
  for (int k = 0; k < n; ++k) {
    Eigen::VectorXd d = Eigen::VectorXd::Zero(n);
    d(k) = eps;
    // the size as the filter hands it over: the configured 0.12 m times the state's tag size scale
    const ekf::StateMean xp = x.boxplus(d), xm = x.boxplus(-d);
    const Vec8 rp = ekf::measureTag(xp, cam, det, Pose(), 0.12 * xp.tagScale(), noise, gyro, other).r;
    const Vec8 rm = ekf::measureTag(xm, cam, det, Pose(), 0.12 * xm.tagScale(), noise, gyro, other).r;
    EXPECT_LT(((rm - rp) / (2 * eps) - H.col(k)).norm(), 1e-4 * (1 + H.col(k).norm())) << "column " << k;
  }
}

// the camera geometry both tag-measurement tests share: a camera 0.5 m above the reference frame looking down at a
// tilted tag; `imuAtCamera` is the IMU part whose camera is there
struct TagView {
  const Pose T_imu_cam{expQuat(Vec3(0.02, -0.01, 1.57)), Vec3(-0.02, -0.06, 0.01)};
  const Pose T_ref_tag{expQuat(Vec3(0.3, 0.1, -0.2)), Vec3(0.1, 0.05, 0.0)};
  const Pose T_ref_cam{expQuat(Vec3(M_PI, 0.0, 0.0)) * expQuat(Vec3(0.2, -0.1, 0.05)), Vec3(0.05, 0.1, 0.5)};
  ekf::ImuNominal imuAtCamera() const {
    ekf::ImuNominal x0;
    x0.T_ref_imu = T_ref_cam * T_imu_cam.inverse();
    return x0;
  }
  // tag 9 detected at its predicted corners plus a fixed offset pattern
  TagDetection detection(const CameraModel& cam, const ekf::StateMean& x) const {
    TagDetection det;
    det.id = 9;
    Vec8 z;
    EXPECT_TRUE(predictCorners(cam, x.imu.T_ref_imu, T_imu_cam, T_ref_tag, 0.12, &z));
    for (int i = 0; i < 4; ++i) det.corners_px[i] = z.segment<2>(2 * i) + Vec2(0.3 * i, -0.2);
    return det;
  }
};

// the EuRoC cam0 intrinsics with its radial-tangential coefficients
CameraModel eurocRadtan() {
  CameraModel cam;
  cam.model = DistortionModel::RadTan;
  cam.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  return cam;
}

// a state with every online-calibration block: IMU (moving, with a gyro bias), tag 9, extrinsics, the 8 radtan
// intrinsics and a time offset of td [s]
ekf::EkfState onlineCalibrationState(const CameraModel& cam, const TagView& v, double td) {
  ekf::EkfState s;
  s.x.setCalibratedCamera(cam);
  ekf::ImuNominal x0 = v.imuAtCamera();
  x0.v = Vec3(0.3, -0.2, 0.4);
  x0.bg = Vec3(0.01, -0.02, 0.005);
  s.reset(x0, ekf::Mat17::Identity());
  s.addTag(9, v.T_ref_tag, Eigen::MatrixXd::Zero(6, s.dim()), Mat6::Identity());
  s.addExtrinsics(v.T_imu_cam, Mat6::Identity());
  s.addIntrinsics(Eigen::MatrixXd::Identity(8, 8));
  s.addTimeOffset(td);
  return s;
}

// the tag measurement model over a whole state (IMU, two tags, extrinsics, a clone): its dense Jacobian equals the
// numerical derivative of the residual through StateMean::boxplus, the same perturbation the update applies
TEST(FilterMath, TagMeasurementJacobianMatchesTheStateLayout) {
  const CameraModel cam = eurocRadtan();
  const TagView v;
  ekf::EkfState s;
  s.reset(v.imuAtCamera(), ekf::Mat17::Identity());
  s.addTag(4, Pose(Quat::Identity(), Vec3(0.3, 0, 0)), Eigen::MatrixXd::Zero(6, s.dim()), Mat6::Identity());
  s.addTag(9, v.T_ref_tag, Eigen::MatrixXd::Zero(6, s.dim()), Mat6::Identity());
  s.addExtrinsics(v.T_imu_cam, Mat6::Identity());
  s.addClone(1);
  ASSERT_EQ(s.dim(), ekf::kImuDim + 6 + 6 + 6 + 6);
  TagDetection det = v.detection(cam, s.x);
  const ekf::CornerNoiseModel white(ekf::CornerNoiseOptions::white(), 0.5);
  const ekf::TagMeasurement m = ekf::measureTag(s.x, cam, det, Pose(), 0.12, white);
  ASSERT_TRUE(m.valid);
  EXPECT_EQ(m.tag_col, s.x.tagIndex(9));
  EXPECT_EQ(m.extr_col, s.x.extrinsicsIndex());
  EXPECT_LT((m.R - 0.25 * ekf::Mat8::Identity()).norm(), 1e-15);
  expectJacobianMatchesNumerical(s.x, cam, det, white, m);
  // a fixed tag (not in the state): its pose comes from the caller and it has no columns
  det.id = 77;
  const ekf::TagMeasurement f = ekf::measureTag(s.x, cam, det, v.T_ref_tag, 0.12, white);
  ASSERT_TRUE(f.valid);
  EXPECT_EQ(f.tag_col, -1);
  EXPECT_LT((f.r - m.r).norm(), 1e-12);
}

// the rotation of the whole estimate over the whole layout (ekf::rotationNullspace(StateMean)): the numerical
// derivative of rotating the IMU part, every tag and every clone about the origin, and invisible to an estimated
// tag's corners (H N = 0, with the time offset's velocity columns too), but not to a fixed (reference) tag's
TEST(FilterMath, WholeStateRotationNullspaceIsInvisibleToEstimatedTags) {
  const CameraModel cam = eurocRadtan();
  const TagView v;
  ekf::EkfState s = onlineCalibrationState(cam, v, 0.003);
  s.x.imu.R_g = expQuat(Vec3(0.1, -0.2, 0.3));
  s.addClone(1);
  const double g = 9.81;
  const Eigen::MatrixXd N = ekf::rotationNullspace(s.x, g);
  ASSERT_EQ(N.rows(), s.dim());
  const double eps = 1e-6;
  for (int k = 0; k < 3; ++k) {
    auto rotated = [&](double a) {
      const Quat Q(expSO3(a * Vec3::Unit(k)));
      ekf::StateMean r = s.x;
      r.imu.T_ref_imu = Pose(Q * s.x.imu.T_ref_imu.q, Q * s.x.imu.T_ref_imu.p);
      r.imu.v = Q * s.x.imu.v;
      r.imu.R_g = Q * s.x.imu.R_g;
      // tag 9 and the clone through the boxplus of the layout: their exact rotated poses as a correction
      Eigen::VectorXd d = Eigen::VectorXd::Zero(s.dim());
      const Pose& T = s.x.tag(9);
      d.segment<6>(s.x.tagIndex(9)) = boxminus(Pose(Q * T.q, Q * T.p), T);
      const Pose& C = s.x.clone(1).T_ref_imu;
      d.segment<6>(s.x.cloneIndex(1)) = boxminus(Pose(Q * C.q, Q * C.p), C);
      return std::make_pair(r, d);
    };
    const auto [rp, dp] = rotated(eps);
    const auto [rm, dm] = rotated(-eps);
    const Vec6 tag_num = (dp - dm).segment<6>(s.x.tagIndex(9)) / (2 * eps);
    const Vec6 clone_num = (dp - dm).segment<6>(s.x.cloneIndex(1)) / (2 * eps);
    EXPECT_LT((tag_num - N.col(k).segment<6>(s.x.tagIndex(9))).norm(), 1e-6) << k;
    EXPECT_LT((clone_num - N.col(k).segment<6>(s.x.cloneIndex(1))).norm(), 1e-6) << k;
    EXPECT_LT((N.col(k).head<kImuDim>() - ekf::rotationNullspace(s.x.imu, g).col(k)).norm(), 1e-15);
    // the rig's blocks do not rotate
    EXPECT_EQ(N.col(k).segment(s.x.extrinsicsIndex(), s.dim() - s.x.extrinsicsIndex() - 6).norm(), 0.0);
  }
  const ekf::CornerNoiseModel white(ekf::CornerNoiseOptions::white(), 0.5);
  const Vec3 gyro(0.4, -0.3, 0.8);
  TagDetection det = v.detection(cam, s.x);
  const ekf::TagMeasurement m = ekf::measureTag(s.x, cam, det, Pose(), 0.12, white, gyro);
  ASSERT_TRUE(m.valid);
  ASSERT_GE(m.td_col, 0);
  const Eigen::MatrixXd H = ekf::denseJacobian(m.jacobian(), s.dim());
  EXPECT_LT((H * N).norm(), 1e-9 * H.norm());
  // the same view of a fixed tag at that pose sees the rotation: 0.01 rad moves its corners by pixels
  det.id = 77;
  const ekf::TagMeasurement f = ekf::measureTag(s.x, cam, det, v.T_ref_tag, 0.12, white, gyro);
  ASSERT_TRUE(f.valid);
  EXPECT_GT((ekf::denseJacobian(f.jacobian(), s.dim()) * N).norm(), 100.0);  // [px/rad]
}

// a correction moves the rotation's directions N(x); the covariance is re-expressed with it: each attitude block by
// the reset Jr(d) (G), then the rotation direction carried, Psi G N0 = N1. A covariance N0 Sigma N0^T + eps P0
// before is N1 Sigma N1^T + eps Psi G P0 G^T Psi^T after, positive definite; a bias correction changes nothing
TEST(FilterMath, CorrectionCarriesTheCovariancesRotationDirection) {
  // without and with an estimated tag size scale (then N = [rotation, scaleDirection], 4 columns)
  for (const bool with_scale : {false, true}) {
  const CameraModel cam = eurocRadtan();
  const TagView v;
  ekf::EkfState s = onlineCalibrationState(cam, v, 0.0);
  if (with_scale) s.addTagScale(0.1);
  s.addTag(4, Pose(expQuat(Vec3(0.1, 0.2, -0.3)), Vec3(0.3, -0.1, 0.05)), Eigen::MatrixXd::Zero(6, s.dim()),
           Mat6::Identity());
  s.addClone(1);
  const double g = 9.81;
  const int n = s.dim();
  auto directions = [&](const ekf::StateMean& x) {
    const Eigen::MatrixXd R = ekf::rotationNullspace(x, g);
    if (!with_scale) return R;
    Eigen::MatrixXd N(n, 4);
    N << R, ekf::scaleDirection(x);
    return N;
  };
  std::mt19937 rng(7);
  std::normal_distribution<double> gauss;
  Eigen::MatrixXd B(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) B(i, j) = gauss(rng);
  const Eigen::MatrixXd P0 = B * B.transpose() / n + Eigen::MatrixXd::Identity(n, n);
  const Eigen::MatrixXd N0 = directions(s.x);
  const Eigen::MatrixXd Sigma = Eigen::Vector4d(0.01, 0.02, 0.03, 0.04).head(N0.cols()).asDiagonal();
  const double small = 1e-6;
  s.P = N0 * Sigma * N0.transpose() + small * P0;
  Eigen::VectorXd dx(n);
  for (int i = 0; i < n; ++i) dx(i) = 0.02 * gauss(rng);
  ekf::EkfState t = s;
  t.correctWithReset(dx, g);
  const Eigen::MatrixXd N1 = directions(t.x);
  ASSERT_GT((N1 - N0).norm(), 1e-3);
  // the reset, built independently: Jr of each block's attitude correction on its attitude rows
  Eigen::MatrixXd G = Eigen::MatrixXd::Identity(n, n);
  std::vector<int> blocks = {0, s.x.tagIndex(9), s.x.tagIndex(4), s.x.extrinsicsIndex(), s.x.cloneIndex(1)};
  for (int o : blocks) G.block<3, 3>(o + 3, o + 3) = rightJacobianSO3(dx.segment<3>(o + 3));
  const Eigen::MatrixXd GN0 = G * N0;
  const Eigen::MatrixXd& N1c = N1;
  const Eigen::MatrixXd W = (GN0.transpose() * GN0).ldlt().solve(GN0.transpose());
  const Eigen::MatrixXd Psi = Eigen::MatrixXd::Identity(n, n) + (N1c - GN0) * W;
  EXPECT_LT((Psi * GN0 - N1c).norm(), 1e-12 * N1.norm());
  const Eigen::MatrixXd expected =
      N1c * Sigma * N1c.transpose() + small * Psi * G * P0 * G.transpose() * Psi.transpose();
  EXPECT_LT((t.P - expected).norm(), 1e-12 * expected.norm()) << with_scale;
  EXPECT_EQ(Eigen::LLT<Eigen::MatrixXd>(t.P).info(), Eigen::Success);
  // a bias correction leaves N, and so P, as they were
  Eigen::VectorXd db = Eigen::VectorXd::Zero(n);
  db.segment<3>(ekf::ImuBlock::kAccelBias) = Vec3(0.01, -0.02, 0.03);
  ekf::EkfState u = s;
  u.correctWithReset(db, g);
  EXPECT_LT((u.P - s.P).norm(), 1e-15 * s.P.norm());
  }
}

// the scaling of the whole estimate about the reference origin: e scaleDirection moves every position, the
// velocity and the tag size scale to (1 + e) times theirs and nothing else; with the lever arm of T_imu_cam at
// zero an estimated tag's corners do not see it (H N = 0), with the lever arm they do, a little
TEST(FilterMath, ScaleDirectionIsTheScalingOfTheEstimate) {
  const CameraModel cam = eurocRadtan();
  const TagView v;
  ekf::EkfState s = onlineCalibrationState(cam, v, 0.0);
  EXPECT_EQ(ekf::scaleDirection(s.x).size(), 0);
  s.addTagScale(0.1);
  s.addClone(1);
  Eigen::VectorXd d0 = Eigen::VectorXd::Zero(s.dim());
  d0(s.x.tagScaleIndex()) = 0.04;
  s.correct(d0);
  auto scaled = [&](double e) {
    ekf::StateMean y = s.x;
    Eigen::VectorXd d = e * ekf::scaleDirection(s.x);
    return y.boxplus(d);
  };
  const Eigen::VectorXd N = ekf::scaleDirection(s.x);
  ASSERT_EQ(N.size(), s.dim());
  EXPECT_DOUBLE_EQ(N(s.x.tagScaleIndex()), 1.04);
  EXPECT_EQ(N.segment<3>(0), s.x.imu.T_ref_imu.p);
  EXPECT_EQ(N.segment<3>(s.x.tagIndex(9)), s.x.tag(9).p);
  EXPECT_EQ(N.segment<3>(s.x.cloneIndex(1)), s.x.clone(1).T_ref_imu.p);
  EXPECT_NEAR(scaled(0.01).tagScale(), 1.04 * 1.01, 1e-12);
  EXPECT_LT((scaled(0.01).tag(9).p - 1.01 * s.x.tag(9).p).norm(), 1e-12);
  EXPECT_EQ(N.segment<6>(s.x.extrinsicsIndex()), Vec6::Zero());
  // a tag's corners: invariant with no lever arm, not quite with one
  const ekf::CornerNoiseModel white(ekf::CornerNoiseOptions::white(), 0.5);
  for (const bool lever : {false, true}) {
    ekf::EkfState t = s;
    if (!lever) {
      Eigen::VectorXd d = Eigen::VectorXd::Zero(t.dim());
      d.segment<3>(t.x.extrinsicsIndex()) = -t.x.T_imu_cam().p;
      t.correct(d);
    }
    const TagDetection det = v.detection(cam, t.x);
    const ekf::TagMeasurement m = ekf::measureTag(t.x, cam, det, Pose(), 0.12 * t.x.tagScale(), white);
    ASSERT_TRUE(m.valid);
    const Eigen::MatrixXd H = ekf::denseJacobian(m.jacobian(), t.dim());
    const double seen = (H * ekf::scaleDirection(t.x)).norm();
    if (lever) {
      EXPECT_GT(seen, 1e-3);
    } else {
      EXPECT_LT(seen, 1e-9 * H.norm());
    }
  }
}

// a view of a second camera of the rig (cam1 of the EuRoC VI-Sensor, 11 cm to the side): predicted through
// T_imu_cam0 * T_cam0_cam1 with cam1's own intrinsics, the extrinsics columns chained to cam0's estimate, no
// intrinsics columns; with the Gauss-Markov model the offset columns scaled by the cameras' offset correlation
TEST(FilterMath, SecondCameraMeasurementMatchesTheStateLayout) {
  const CameraModel cam = eurocRadtan();
  const TagView v;
  ekf::EkfState s = onlineCalibrationState(cam, v, 0.004);
  ekf::SecondaryCamera cam1;
  cam1.camera = cam;
  cam1.camera.fx = 457.587;
  cam1.camera.cx = 379.999;
  cam1.T_cam0_cam = Pose(expQuat(Vec3(0.003, -0.002, 0.001)), Vec3(0.110, 0.0004, -0.0009));
  const Vec3 gyro(0.5, -0.8, 1.1);
  TagDetection det = v.detection(cam, s.x);
  det.camera = 1;
  const ekf::CornerNoiseModel white(ekf::CornerNoiseOptions::white(), 0.5);
  const ekf::TagMeasurement m = ekf::measureTag(s.x, cam, det, Pose(), 0.12, white, gyro, &cam1);
  ASSERT_TRUE(m.valid);
  EXPECT_EQ(m.intr_col, -1);
  EXPECT_EQ(m.extr_col, s.x.extrinsicsIndex());
  expectJacobianMatchesNumerical(s.x, cam, det, white, m, gyro, &cam1);
  // the prediction is cam1's projection from where cam1 is
  Vec8 z;
  ASSERT_TRUE(predictCorners(cam1.camera, ekf::poseAtFrame(s.x, gyro), v.T_imu_cam * cam1.T_cam0_cam, v.T_ref_tag,
                             0.12, &z));
  EXPECT_LT((m.z - z).norm(), 1e-9);
  // Gauss-Markov: rho = camera_offset_correlation times cam0's offset states, (1 - rho^2) of their stationary
  // covariance in R
  ekf::CornerNoiseOptions gm;
  const ekf::CornerNoiseModel gauss(gm, 0.5);
  const double rho = gm.camera_offset_correlation;
  ASSERT_GT(rho, 0.0);
  ASSERT_LT(rho, 1.0);
  const ekf::TagMeasurement no_offsets = ekf::measureTag(s.x, cam, det, Pose(), 0.12, gauss, gyro, &cam1);
  EXPECT_EQ(no_offsets.offset_col, -1) << "a tag without offset states: all of their covariance is white";
  s.addTagOffsets(9, Vec6::Constant(0.02));
  s.addSharedOffsets(Vec3::Constant(0.03));
  // the Jacobian at zero offsets, where dQ/dx c vanishes (as for cam0's views); the prediction at nonzero ones
  const ekf::TagMeasurement g0 = ekf::measureTag(s.x, cam, det, Pose(), 0.12, gauss, gyro, &cam1);
  expectJacobianMatchesNumerical(s.x, cam, det, gauss, g0, gyro, &cam1);
  Eigen::VectorXd dx = Eigen::VectorXd::Zero(s.dim());
  dx.segment<6>(s.x.tagOffsetIndex(9)) << 0.05, -0.03, 0.02, 0.01, -0.02, 0.04;
  dx.segment<3>(s.x.sharedOffsetIndex()) << 0.02, 0.01, -0.03;
  s.correct(dx);
  const ekf::TagMeasurement g = ekf::measureTag(s.x, cam, det, Pose(), 0.12, gauss, gyro, &cam1);
  ASSERT_TRUE(g.valid);
  EXPECT_EQ(g.offset_col, s.x.tagOffsetIndex(9));
  EXPECT_EQ(g.shared_col, s.x.sharedOffsetIndex());
  const Eigen::Matrix<double, 8, 6> Q = cornerModeBasis(no_offsets.z, no_offsets.H_tag);
  EXPECT_LT((g.Q - rho * Q).norm(), 1e-9);
  EXPECT_LT((g.z - no_offsets.z - rho * (Q * s.x.tagOffsets(9) + Q.leftCols<3>() * s.x.sharedOffsets())).norm(), 1e-9);
  const ekf::Mat8 W = gauss.whiteCovariance(Q, (gyro - s.x.imu.bg).norm());
  // the added part: positive semi-definite, (1 - rho^2) of the shift-u variance of both offset processes (all of
  // it without the states)
  const ekf::Mat8 A = g.R - W, A0 = no_offsets.R - W;
  const double var_u = gauss.tagSigma(0) * gauss.tagSigma(0) + gauss.sharedSigma(0) * gauss.sharedSigma(0);
  EXPECT_NEAR(Q.col(0).dot(A0 * Q.col(0)), var_u, 1e-12);
  EXPECT_NEAR(Q.col(0).dot(A * Q.col(0)), (1 - rho * rho) * var_u, 1e-12);
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<ekf::Mat8>(A).eigenvalues().minCoeff(), -1e-12);
}

// online calibration: with the intrinsics (radtan, 8 values) and the time offset in the state, the prediction is
// made with the estimated camera from the IMU pose extrapolated to the frame's true time t + dt; its Jacobian (pose,
// velocity, gyro bias, tag, extrinsics, intrinsics, dt columns) equals the numerical one through boxplus, at a
// nonzero dt, velocity and body rate so that every column is exercised
TEST(FilterMath, TagMeasurementWithOnlineCalibrationMatchesTheStateLayout) {
  const CameraModel cam = eurocRadtan();
  const TagView v;
  ekf::EkfState s = onlineCalibrationState(cam, v, 0.01);
  s.addClone(1);
  ASSERT_EQ(s.x.intrinsicsIndex(), ekf::kImuDim + 12);
  ASSERT_EQ(s.x.timeOffsetIndex(), ekf::kImuDim + 20);
  ASSERT_EQ(s.dim(), ekf::kImuDim + 6 + 6 + 8 + 1 + 6);
  // a time offset of 4 ms and a focal length 1 % off
  Eigen::VectorXd dx = Eigen::VectorXd::Zero(s.dim());
  dx(s.x.timeOffsetIndex()) = 0.004;
  dx(s.x.intrinsicsIndex()) = 0.01 * cam.fx;
  s.correct(dx);
  EXPECT_DOUBLE_EQ(s.x.timeOffset(), 0.004);
  EXPECT_DOUBLE_EQ(s.x.camera().fx, 1.01 * cam.fx);
  const Vec3 gyro(0.5, -0.8, 1.1);
  const TagDetection det = v.detection(cam, s.x);
  const ekf::CornerNoiseModel white(ekf::CornerNoiseOptions::white(), 0.5);
  const ekf::TagMeasurement m = ekf::measureTag(s.x, cam, det, Pose(), 0.12, white, gyro);
  ASSERT_TRUE(m.valid);
  EXPECT_EQ(m.intr_col, s.x.intrinsicsIndex());
  EXPECT_EQ(m.td_col, s.x.timeOffsetIndex());
  expectJacobianMatchesNumerical(s.x, cam, det, white, m, gyro);
  const Eigen::MatrixXd H = ekf::denseJacobian(m.jacobian(), s.dim());
  EXPECT_GT(H.col(s.x.timeOffsetIndex()).norm(), 1.0);
  EXPECT_GT(H.middleCols<3>(ekf::ImuBlock::kGyroBias).norm(), 1e-3);
  // the prediction is that of the estimated camera at the extrapolated pose
  CameraModel c1 = cam;
  c1.fx *= 1.01;
  Vec8 z;
  ASSERT_TRUE(predictCorners(c1, ekf::poseAtFrame(s.x, gyro), v.T_imu_cam, v.T_ref_tag, 0.12, &z));
  EXPECT_LT((m.z - z).norm(), 1e-12);
}

// the tag size scale s after the time offset: the corners of a tag of configured edge a are those of edge s a, and
// the scale's column is their numerical derivative (the reference tag, fixed, sees it too)
TEST(FilterMath, TagMeasurementWithTagSizeScaleMatchesTheStateLayout) {
  const CameraModel cam = eurocRadtan();
  const TagView v;
  ekf::EkfState s = onlineCalibrationState(cam, v, 0.01);
  s.addTagScale(0.1);
  s.addClone(1);
  ASSERT_EQ(s.x.timeOffsetIndex(), ekf::kImuDim + 20);
  ASSERT_EQ(s.x.tagScaleIndex(), ekf::kImuDim + 21);
  ASSERT_EQ(s.dim(), ekf::kImuDim + 6 + 6 + 8 + 1 + 1 + 6);
  EXPECT_DOUBLE_EQ(s.x.tagScale(), 1.0);
  Eigen::VectorXd dx = Eigen::VectorXd::Zero(s.dim());
  dx(s.x.timeOffsetIndex()) = 0.004;
  dx(s.x.tagScaleIndex()) = 0.03;
  s.correct(dx);
  EXPECT_DOUBLE_EQ(s.x.timeOffset(), 0.004);
  EXPECT_DOUBLE_EQ(s.x.tagScale(), 1.03);
  const Vec3 gyro(0.5, -0.8, 1.1);
  const TagDetection det = v.detection(cam, s.x);
  const ekf::CornerNoiseModel white(ekf::CornerNoiseOptions::white(), 0.5);
  const ekf::TagMeasurement m = ekf::measureTag(s.x, cam, det, Pose(), 0.12 * 1.03, white, gyro);
  ASSERT_TRUE(m.valid);
  EXPECT_EQ(m.scale_col, s.x.tagScaleIndex());
  expectJacobianMatchesNumerical(s.x, cam, det, white, m, gyro);
  const Eigen::MatrixXd H = ekf::denseJacobian(m.jacobian(), s.dim());
  EXPECT_GT(H.col(s.x.tagScaleIndex()).norm(), 10.0);  // a tag ~90 px wide: 1 % of scale is ~1 px
  // a fixed tag: the same scale column
  TagDetection fixed = det;
  fixed.id = 77;
  const ekf::TagMeasurement f = ekf::measureTag(s.x, cam, fixed, v.T_ref_tag, 0.12 * 1.03, white, gyro);
  EXPECT_EQ(f.tag_col, -1);
  EXPECT_LT((f.H_scale - m.H_scale).norm(), 1e-12);
}

// with the Gauss-Markov corner model the prediction carries the tag's own and the shared offsets: z = h(x) + Q c +
// Q_s g, with Q = cornerModeBasis at h(x). Its Jacobian columns for the offsets are exactly Q (the model is linear
// in them); the pose columns are checked at zero offsets, where dQ/dx c vanishes
TEST(FilterMath, TagMeasurementWithCornerOffsetsMatchesTheStateLayout) {
  CameraModel cam;
  const TagView v;
  ekf::EkfState s;
  s.x.setCalibratedExtrinsics(v.T_imu_cam);
  s.reset(v.imuAtCamera(), ekf::Mat17::Identity());
  s.addTag(9, v.T_ref_tag, Eigen::MatrixXd::Zero(6, s.dim()), Mat6::Identity());
  s.addSharedOffsets(Vec3::Constant(0.02));
  s.addTagOffsets(3, Vec6::Constant(0.03));
  s.addTagOffsets(9, Vec6::Constant(0.03));
  s.addClone(1);
  ASSERT_EQ(s.dim(), ekf::kImuDim + 6 + 3 + 6 + 6 + 6);
  ASSERT_EQ(s.x.sharedOffsetIndex(), ekf::kImuDim + 6);
  ASSERT_EQ(s.x.tagOffsetIndex(9), ekf::kImuDim + 6 + 3 + 6);
  ASSERT_EQ(s.x.cloneIndex(1), s.dim() - 6);
  ekf::CornerNoiseOptions opt;
  opt.model = ekf::CornerNoiseOptions::Model::GaussMarkov;
  opt.white_px = {{0.05, 0.06, 0.07}};
  opt.small_tag_white_px = opt.small_tag_scale_px = 0.0;  // the small-tag term: CornerNoiseGrowsForSmallTags
  const ekf::CornerNoiseModel model(opt, 1.0);
  const TagDetection det = v.detection(cam, s.x);
  const ekf::TagMeasurement m = ekf::measureTag(s.x, cam, det, Pose(), 0.12, model);
  ASSERT_TRUE(m.valid);
  EXPECT_EQ(m.offset_col, s.x.tagOffsetIndex(9));
  EXPECT_EQ(m.shared_col, s.x.sharedOffsetIndex());
  expectJacobianMatchesNumerical(s.x, cam, det, model, m);
  const Eigen::MatrixXd H = ekf::denseJacobian(m.jacobian(), s.dim());
  // the other tag's offsets have no column; nonzero offsets move the prediction by Q c + Q_s g
  EXPECT_LT(H.middleCols<6>(s.x.tagOffsetIndex(3)).norm(), 1e-15);
  Eigen::VectorXd dx = Eigen::VectorXd::Zero(s.dim());
  const Vec3 g(0.01, -0.02, 0.03);
  const Vec6 c = (Vec6() << 0.02, 0.01, -0.03, 0.005, -0.01, 0.02).finished();
  dx.segment<3>(s.x.sharedOffsetIndex()) = g;
  dx.segment<6>(s.x.tagOffsetIndex(9)) = c;
  const ekf::TagMeasurement m2 = ekf::measureTag(s.x.boxplus(dx), cam, det, Pose(), 0.12, model);
  EXPECT_LT((m2.z - m.z - m.Q * c - m.Q.leftCols<3>() * g).norm(), 1e-12);
  // white part: per group sigma^2 along Q's columns, the non-rigid sigma on the rest
  EXPECT_LT((m.Q.transpose() * m.R * m.Q -
             Vec6(0.0025, 0.0025, 0.0025, 0.0036, 0.0036, 0.0036).asDiagonal().toDenseMatrix()).norm(), 1e-12);
  EXPECT_NEAR(m.R.trace(), 3 * 0.0025 + 3 * 0.0036 + 2 * 0.0049, 1e-12);
}

// motion blur: both models add (k |w|)^2 to every corner coordinate, and the single-view sigma grows alike
TEST(FilterMath, CornerNoiseGrowsWithTheBodyRate) {
  const Eigen::Matrix<double, 8, 6> Q = Eigen::Matrix<double, 8, 8>::Identity().leftCols<6>();
  const ekf::CornerNoiseModel white(ekf::CornerNoiseOptions::white(), 0.3, 0.2);
  EXPECT_LT((white.whiteCovariance(Q, 2.0) - (0.09 + 0.16) * ekf::Mat8::Identity()).norm(), 1e-15);
  EXPECT_NEAR(white.singleViewSigma(2.0), 0.5, 1e-15);
  EXPECT_NEAR(white.singleViewSigma(), 0.3, 1e-15);
  ekf::CornerNoiseOptions gm;
  gm.model = ekf::CornerNoiseOptions::Model::GaussMarkov;
  gm.white_px = {{0.05, 0.06, 0.07}};
  gm.tag_sigma_px = {{0.03, 0.03, 0.03, 0.03}};
  const ekf::CornerNoiseModel m(gm, 1.0, 0.1);
  EXPECT_LT((m.whiteCovariance(Q, 1.5) - m.whiteCovariance(Q) - 0.0225 * ekf::Mat8::Identity()).norm(), 1e-15);
  EXPECT_NEAR(std::pow(m.singleViewSigma(1.5), 2) - std::pow(m.singleViewSigma(), 2), 0.0225, 1e-15);
}

// small tags: at side s0 the factor is 1/2; the view's white covariance gains (k g white)^2 I8 and the tag's scale
// offset (k g scale)^2 of stationary variance (k the model's scale); the single-view sigma and the PnP residual grow
// accordingly; large tags and the white model are untouched
TEST(FilterMath, CornerNoiseGrowsForSmallTags) {
  const std::array<Vec2, 4> quad{{Vec2(10, 10), Vec2(30, 10), Vec2(30, 40), Vec2(10, 40)}};
  EXPECT_DOUBLE_EQ(ekf::tagSidePx(quad), 25.0);
  ekf::CornerNoiseOptions gm;
  gm.small_tag_side_px = 20.0;
  gm.small_tag_exponent = 6.0;
  gm.small_tag_white_px = 0.3;
  gm.small_tag_scale_px = 0.8;
  gm.scale = 2.0;
  const ekf::CornerNoiseModel m(gm, 1.0);
  EXPECT_DOUBLE_EQ(m.smallTagFactor(20.0), 0.5);
  EXPECT_NEAR(m.smallTagFactor(40.0), 1.0 / 65.0, 1e-15);
  EXPECT_EQ(m.smallTagFactor(ekf::CornerNoiseModel::kLargeTag), 0.0);
  Eigen::Matrix<double, 8, 6> Q = Eigen::Matrix<double, 8, 6>::Zero();
  Q.leftCols<6>() = Eigen::Matrix<double, 8, 8>::Identity().leftCols<6>();
  const ekf::Mat8 dR = m.whiteCovariance(Q, 0.0, 20.0) - m.whiteCovariance(Q);
  EXPECT_LT((dR - (2.0 * 0.5 * 0.3) * (2.0 * 0.5 * 0.3) * ekf::Mat8::Identity()).norm(), 1e-15);
  // the scale part goes to the tag's own scale offset; its other offsets are untouched
  EXPECT_NEAR(std::pow(m.tagSigma(2, 20.0), 2) - std::pow(m.tagSigma(2), 2), std::pow(2.0 * 0.5 * 0.8, 2), 1e-15);
  for (int j : {0, 1, 3, 4, 5}) EXPECT_EQ(m.tagSigma(j, 20.0), m.tagSigma(j));
  EXPECT_NEAR(std::pow(m.singleViewSigma(0.0, 20.0), 2) - std::pow(m.singleViewSigma(), 2),
              (8.0 * 0.09 + 0.64) / 8.0, 1e-15);
  EXPECT_NEAR(m.pnpResidualFactor(20.0), std::sqrt(1.0 + 0.15 * 0.15 / (gm.pnp_residual_px * gm.pnp_residual_px)),
              1e-15);
  EXPECT_DOUBLE_EQ(m.pnpResidualFactor(ekf::CornerNoiseModel::kLargeTag), 1.0);
  ekf::CornerNoiseOptions w = ekf::CornerNoiseOptions::white();
  const ekf::CornerNoiseModel white(w, 0.3);
  EXPECT_LT((white.whiteCovariance(Q, 0.0, 5.0) - white.whiteCovariance(Q)).norm(), 1e-15);
}

// the decay of the offsets: x <- phi x, their rows and columns scaled by phi, (1 - phi^2) sigma^2 added, so a
// stationary block stays stationary
TEST(FilterMath, CornerOffsetsDecayAsGaussMarkov) {
  ekf::EkfState s;
  s.reset(ekf::ImuNominal(), ekf::Mat17::Identity() * 0.01);
  s.addSharedOffsets(Vec3(0.01, 0.02, 0.03));
  s.addTagOffsets(4, Vec6::Constant(0.05));
  const int g = s.x.sharedOffsetIndex(), o = s.x.tagOffsetIndex(4);
  s.P(0, o) = s.P(o, 0) = 0.004;
  Eigen::VectorXd dx = Eigen::VectorXd::Zero(s.dim());
  dx(o) = 0.1;
  dx(g + 2) = -0.2;
  s.correct(dx);
  const Vec3 phi_s(0.5, 0.6, 0.7);
  const Vec6 phi_t = Vec6::Constant(0.8);
  const Vec3 q_s = (Vec3::Ones() - phi_s.cwiseAbs2()).cwiseProduct(Vec3(0.01, 0.02, 0.03).cwiseAbs2());
  const Vec6 q_t = (Vec6::Ones() - phi_t.cwiseAbs2()) * 0.0025;
  s.decayOffsets(phi_s, q_s, phi_t, [&](int) { return q_t; });
  EXPECT_NEAR(s.x.tagOffsets(4)(0), 0.08, 1e-15);
  EXPECT_NEAR(s.x.sharedOffsets()(2), -0.14, 1e-15);
  EXPECT_NEAR(s.P(0, o), 0.0032, 1e-15);
  EXPECT_NEAR(s.P(o, o), 0.0025, 1e-15);
  EXPECT_NEAR(s.P(g + 2, g + 2), 0.0009, 1e-15);
  EXPECT_NEAR(s.P(0, 0), 0.01, 1e-15);
}

// the image-mode basis: orthonormal, its first columns the plain shift u / shift v patterns, and the tag's
// rotations lie in its span
TEST(FilterMath, CornerModeBasisIsOrthonormalAndSpansTheRigidModes) {
  CameraModel cam;
  const Pose T_ref_tag(expQuat(Vec3(0.4, -0.2, 0.3)), Vec3(0.05, -0.02, 0.0));
  const Pose T_ref_imu(expQuat(Vec3(M_PI, 0.0, 0.0)), Vec3(0.0, 0.0, 0.6));
  Vec8 z;
  Mat8x6 H_tag;
  ASSERT_TRUE(predictCorners(cam, T_ref_imu, Pose(), T_ref_tag, 0.15, &z, nullptr, &H_tag));
  const Eigen::Matrix<double, 8, 6> Q = cornerModeBasis(z, H_tag);
  EXPECT_LT((Q.transpose() * Q - Mat6::Identity()).norm(), 1e-12);
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR(Q(2 * i, 0), 0.5, 1e-12);
    EXPECT_NEAR(Q(2 * i + 1, 0), 0.0, 1e-12);
    EXPECT_NEAR(Q(2 * i + 1, 1), 0.5, 1e-12);
  }
  const Mat8x6 rest = H_tag - Q * (Q.transpose() * H_tag);
  EXPECT_LT(rest.rightCols<3>().norm(), 1e-9 * H_tag.rightCols<3>().norm());
}

// the dense update this library used before the structured one: Joseph form (I - KH) P (I - KH)^T + K R K^T
Eigen::MatrixXd denseJosephUpdate(const Eigen::MatrixXd& P, const Eigen::MatrixXd& H, const Eigen::MatrixXd& Rm) {
  const Eigen::MatrixXd S = H * P * H.transpose() + Rm;
  const Eigen::MatrixXd K = P * H.transpose() * S.inverse();
  const Eigen::MatrixXd I_KH = Eigen::MatrixXd::Identity(P.rows(), P.cols()) - K * H;
  return I_KH * P * I_KH.transpose() + K * Rm * K.transpose();
}

// a random tag-like Jacobian: 8 rows, blocks at the IMU pose, a tag, an offset block and a 3-column shared block
ekf::BlockJacobian randomBlocks(std::mt19937& rng, int n, double scale = 50.0) {
  std::normal_distribution<double> n01;
  ekf::BlockJacobian H;
  for (const auto& [col, w] : std::vector<std::pair<int, int>>{{0, 6}, {17, 6}, {n - 12, 6}, {n - 3, 3}}) {
    Eigen::MatrixXd B(8, w);
    for (int i = 0; i < 8; ++i)
      for (int j = 0; j < w; ++j) B(i, j) = scale * n01(rng);
    H.push_back({col, B});
  }
  return H;
}

Eigen::MatrixXd randomCovariance(std::mt19937& rng, int n, double scale) {
  std::normal_distribution<double> n01;
  Eigen::MatrixXd L(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) L(i, j) = n01(rng);
  return scale * (L * L.transpose() / n + 1e-3 * Eigen::MatrixXd::Identity(n, n));
}

TEST(FilterMath, KalmanUpdateMatchesTextbookAndGates) {
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  const int n = 47, m = 8;
  const ekf::BlockJacobian Hb = randomBlocks(rng, n);
  const Eigen::MatrixXd H = ekf::denseJacobian(Hb, n);
  EXPECT_EQ(H.middleCols(6, 11).norm(), 0.0);  // columns no block names
  const Eigen::MatrixXd Rm = 0.25 * Eigen::MatrixXd::Identity(m, m);
  Eigen::VectorXd r(m);
  for (int i = 0; i < m; ++i) r(i) = 0.3 * n01(rng);
  const Eigen::MatrixXd P0 = randomCovariance(rng, n, 0.01);
  Eigen::VectorXd x(n);
  for (int i = 0; i < n; ++i) x(i) = n01(rng);
  EXPECT_LT((ekf::applyJacobian(Hb, x) - H * x).norm(), 1e-12 * (H * x).norm());
  // textbook with explicit inverse, for reference only
  const Eigen::MatrixXd S = H * P0 * H.transpose() + Rm;
  const Eigen::MatrixXd K = P0 * H.transpose() * S.inverse();
  const Eigen::MatrixXd P_ref = denseJosephUpdate(P0, H, Rm);
  const double nis_ref = r.dot(S.inverse() * r);

  Eigen::MatrixXd P = P0;
  const auto res = ekf::kalmanUpdate(P, Hb, r, Rm, 1e9);
  ASSERT_TRUE(res.accepted);
  EXPECT_NEAR(res.nis, nis_ref, 1e-9 * nis_ref);
  EXPECT_LT((res.dx - K * r).norm(), 1e-10 * (K * r).norm());
  EXPECT_LT((P - P_ref).norm(), 1e-10 * P0.norm());
  EXPECT_EQ((P - P.transpose()).norm(), 0.0);

  Eigen::MatrixXd P2 = P0;
  const auto rej = ekf::kalmanUpdate(P2, Hb, r, Rm, 0.5 * nis_ref);
  EXPECT_FALSE(rej.accepted);
  EXPECT_NEAR(rej.nis, nis_ref, 1e-9 * nis_ref);
  EXPECT_EQ((P2 - P0).norm(), 0.0);
}

// 2000 updates of ever more certain measurements (0.01 px on a 1 m / 1 rad prior, Jacobians ~50 px per unit) on a
// 59-dim state, in frames of 10: the structured update, one at a time or with the frame's downdates deferred
// (UpdateSequence), agrees with the dense Joseph form to round-off at every frame and P stays symmetric positive
// definite, the guarantee the Joseph form is used for
TEST(FilterMath, StructuredUpdateKeepsTheCovariancePositiveDefinite) {
  std::mt19937 rng(11);
  const int n = 59;
  const Eigen::MatrixXd Rm = 1e-4 * Eigen::MatrixXd::Identity(8, 8);
  Eigen::MatrixXd P = randomCovariance(rng, n, 1.0), P_seq = P, P_dense = P;
  double worst_rel = 0.0, worst_rel_seq = 0.0;
  for (int frame = 0; frame < 200; ++frame) {
    ekf::UpdateSequence seq(P_seq);
    for (int k = 0; k < 10; ++k) {
      const ekf::BlockJacobian Hb = randomBlocks(rng, n);
      ekf::kalmanUpdate(P, Hb, Eigen::VectorXd::Zero(8), Rm, 1e9);
      seq.update(Hb, Eigen::VectorXd::Zero(8), Rm, 1e9);
      P_dense = denseJosephUpdate(P_dense, ekf::denseJacobian(Hb, n), Rm);
      P_dense = 0.5 * (P_dense + P_dense.transpose()).eval();
    }
    seq.apply();
    worst_rel = std::max(worst_rel, (P - P_dense).norm() / P_dense.norm());
    worst_rel_seq = std::max(worst_rel_seq, (P_seq - P_dense).norm() / P_dense.norm());
    // a little process noise between the frames, as propagation adds
    for (Eigen::MatrixXd* Q : {&P, &P_seq, &P_dense}) Q->diagonal().array() += 1e-8;
    for (const Eigen::MatrixXd* Q : {&P, &P_seq}) {
      const Eigen::LLT<Eigen::MatrixXd> llt(*Q);
      ASSERT_EQ(llt.info(), Eigen::Success) << "frame " << frame;
      ASSERT_EQ((*Q - Q->transpose()).norm(), 0.0);
    }
  }
  std::printf("structured vs dense Joseph update over 2000 steps: worst relative difference %.2e, deferred %.2e\n",
              worst_rel, worst_rel_seq);
  EXPECT_LT(worst_rel, 1e-9);
  EXPECT_LT(worst_rel_seq, 1e-9);
}

// a frame's updates with the mirror deferred (only the lower triangle kept) and one mirrorLower after the last give
// the same P and corrections, bit for bit, as mirroring after each update; the upper triangle is never read
TEST(FilterMath, DeferredMirrorEqualsMirroringEveryUpdate) {
  std::mt19937 rng(12);
  const int n = 59;
  const Eigen::MatrixXd Rm = 1e-2 * Eigen::MatrixXd::Identity(8, 8);
  std::normal_distribution<double> n01;
  for (int frame = 0; frame < 50; ++frame) {
    Eigen::MatrixXd P = randomCovariance(rng, n, 1.0), Q = P;
    Q.triangularView<Eigen::StrictlyUpper>().setConstant(std::nan(""));  // poison: must never be read
    for (int k = 0; k < 10; ++k) {
      const ekf::BlockJacobian Hb = randomBlocks(rng, n);
      Eigen::VectorXd r(8);
      for (int i = 0; i < 8; ++i) r(i) = n01(rng);
      const ekf::KalmanResult a = ekf::kalmanUpdate(P, Hb, r, Rm, 1e9);
      const ekf::KalmanResult b = ekf::kalmanUpdate(Q, Hb, r, Rm, 1e9, false);
      ASSERT_EQ(a.nis, b.nis);
      ASSERT_EQ((a.dx - b.dx).norm(), 0.0);
    }
    ekf::mirrorLower(Q);
    ASSERT_TRUE(Q.allFinite());
    EXPECT_EQ((P - Q).norm(), 0.0) << "frame " << frame;
  }
}

// a frame's updates with their downdates deferred (UpdateSequence) give the NIS, gate decisions, corrections and
// final P of the same updates applied one at a time, to round-off, whether the kept rows are applied once at the
// end or every few updates; the upper triangle is never read
TEST(FilterMath, DeferredDowndatesEqualUpdatesInTurn) {
  std::mt19937 rng(13);
  const int n = 83;
  // each update shrinks the variances it sees by a factor of a few, as a frame's tags do (the extreme case is
  // in StructuredUpdateKeepsTheCovariancePositiveDefinite)
  const Eigen::MatrixXd Rm = 1e-2 * Eigen::MatrixXd::Identity(8, 8);
  std::normal_distribution<double> n01;
  int gated = 0, accepted = 0;
  for (const Eigen::Index max_rows : {Eigen::Index{8}, Eigen::Index{24}, Eigen::Index{1000}}) {
    for (int frame = 0; frame < 20; ++frame) {
      Eigen::MatrixXd P = randomCovariance(rng, n, 1.0), Q = P;
      Q.triangularView<Eigen::StrictlyUpper>().setConstant(std::nan(""));  // poison: must never be read
      ekf::UpdateSequence seq(Q, max_rows);
      for (int k = 0; k < 12; ++k) {
        const ekf::BlockJacobian Hb = randomBlocks(rng, n, 0.03);
        Eigen::VectorXd r(8);
        for (int i = 0; i < 8; ++i) r(i) = 0.1 * n01(rng);
        // every third update gated, the gated one in between accepted ones
        const double gate = k % 3 == 1 ? 0.0 : 1e9;
        const ekf::KalmanResult a = ekf::kalmanUpdate(P, Hb, r, Rm, gate);
        const ekf::KalmanResult b = seq.update(Hb, r, Rm, gate);
        ASSERT_NEAR(a.nis, b.nis, 1e-9 * a.nis);
        ASSERT_EQ(a.accepted, b.accepted);
        if (a.accepted) {
          ++accepted;
          ASSERT_LT((a.dx - b.dx).norm(), 1e-9 * a.dx.norm());
        } else {
          ++gated;
        }
      }
      seq.apply();
      ASSERT_TRUE(Q.allFinite());
      EXPECT_EQ((Q - Q.transpose()).norm(), 0.0);
      EXPECT_LT((P - Q).norm(), 1e-11 * P.norm()) << "frame " << frame << ", max_rows " << max_rows;
    }
  }
  std::printf("deferred downdates: %d updates accepted, %d gated\n", accepted, gated);
  EXPECT_EQ(gated, 240);
  EXPECT_EQ(accepted, 480);
}

// exact IMU from an analytic motion, integrated as the filter does (midpoint of sample pairs): < 1 mm in 1 s
TEST(FilterMath, PropagationOfAnalyticMotionDriftsLessThanOneMillimetre) {
  const double g = 9.81;
  const Vec3 gw(0, 0, -g);
  auto pos = [](double t) { return Vec3(0.3 * std::sin(2.0 * t), 0.2 * std::cos(1.5 * t), 0.1 * std::sin(3.0 * t)); };
  auto acc = [](double t) {
    return Vec3(-1.2 * std::sin(2.0 * t), -0.45 * std::cos(1.5 * t), -0.9 * std::sin(3.0 * t));
  };
  auto vel = [](double t) { return Vec3(0.6 * std::cos(2.0 * t), -0.3 * std::sin(1.5 * t), 0.3 * std::cos(3.0 * t)); };
  // R(t) = Exp(phi(t)) with phi smooth; body rate by a central difference of R (h = 1e-5 s, error ~1e-10 rad/s)
  auto rot = [](double t) { return expSO3(Vec3(0.4 * std::sin(1.1 * t), 0.3 * std::sin(0.7 * t + 0.5), 0.8 * t)); };
  auto rate = [&](double t) {
    const double h = 1e-5;
    return Vec3(logSO3(rot(t - h).transpose() * rot(t + h)) / (2 * h));
  };
  auto sample = [&](double t) {
    ImuSample s;
    s.gyro = rate(t);
    s.accel = rot(t).transpose() * (acc(t) - gw);
    return s;
  };
  ImuNominal x;
  x.T_ref_imu = Pose(rot(0.0), pos(0.0));
  x.v = vel(0.0);
  const double dt = 0.005;
  ImuSample prev = sample(0.0);
  for (int k = 1; k <= 200; ++k) {
    const ImuSample cur = sample(k * dt);
    x = ekf::propagateMean(x, 0.5 * (prev.gyro + cur.gyro), 0.5 * (prev.accel + cur.accel), dt, g);
    prev = cur;
  }
  EXPECT_LT((x.T_ref_imu.p - pos(1.0)).norm(), 1e-3);
  EXPECT_LT((x.v - vel(1.0)).norm(), 2e-3);
  EXPECT_LT(logSO3(x.T_ref_imu.R().transpose() * rot(1.0)).norm(), 1e-4);
}

}  // namespace
}  // namespace tagvio
