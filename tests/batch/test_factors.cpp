// The batch refinement's pieces: the pose manifold, the tag-corner factor's analytic Jacobians, the IMU
// preintegration (against exact motion and the filter's propagation) and its factor.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include <ceres/manifold_test_utils.h>

#include "tagvio/batch/factors.hpp"
#include "tagvio/batch/preintegration.hpp"
#include "tagvio/batch/refine.hpp"
#include "tagvio/filter/propagation.hpp"
#include "tagvio/frontend/corner_prediction.hpp"

using namespace tagvio;
using namespace tagvio::batch;

namespace {

Pose randomPose(std::mt19937& rng, double trans) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Pose(expQuat(Vec3(n(rng), n(rng), n(rng))), trans * Vec3(n(rng), n(rng), n(rng)));
}

std::array<double, 7> block(const Pose& T) {
  std::array<double, 7> b{};
  poseToBlock(T, b.data());
  return b;
}

TEST(PoseManifold, HoldsCeresManifoldInvariants) {
  using namespace ceres;  // the invariant macro names ceres' Vector and checks unqualified
  PoseManifold m;
  std::mt19937 rng(7);
  for (int k = 0; k < 5; ++k) {
    const auto x = block(randomPose(rng, 1.0));
    Eigen::VectorXd xv = Eigen::Map<const Eigen::VectorXd>(x.data(), 7);
    Eigen::VectorXd d(6);
    std::normal_distribution<double> n(0.0, 0.3);
    for (int i = 0; i < 6; ++i) d(i) = n(rng);
    Eigen::VectorXd y(7);
    m.Plus(xv.data(), d.data(), y.data());
    EXPECT_THAT_MANIFOLD_INVARIANTS_HOLD(m, xv, d, y, 1e-9);
  }
}

TEST(PoseManifold, PlusIsTagviosRightPerturbation) {
  std::mt19937 rng(3);
  const Pose T = randomPose(rng, 1.0);
  Vec6 d;
  d << 0.1, -0.2, 0.3, 0.05, -0.02, 0.04;
  const auto x = block(T);
  std::array<double, 7> y{};
  PoseManifold().Plus(x.data(), d.data(), y.data());
  const Pose expected = boxplus(T, d);
  const Pose got = poseFromBlock(y.data());
  EXPECT_LT((got.p - expected.p).norm(), 1e-12);
  EXPECT_LT(boxminus(got.q, expected.q).norm(), 1e-12);
}

CameraModel radtanCamera() {
  CameraModel c;
  c.model = DistortionModel::RadTan;
  c.coeffs = {-0.28, 0.07, 2e-4, 2e-5};
  return c;
}

TEST(TagCornersFactor, AnalyticJacobiansMatchNumericOnTheManifolds) {
  std::mt19937 rng(11);
  const CameraModel cam = radtanCamera();
  PoseManifold pose_m;
  for (int k = 0; k < 5; ++k) {
    // a tag about 1 m in front of the camera, seen at an angle
    const Pose T_imu_cam = Pose(expQuat(Vec3(0.01, -0.02, 1.57)), Vec3(-0.02, -0.06, 0.01));
    const Pose T_ref_imu = randomPose(rng, 0.5);
    std::normal_distribution<double> n(0.0, 0.2);
    const Pose T_cam_tag(expQuat(Vec3(M_PI + n(rng), n(rng), n(rng))), Vec3(0.1 * n(rng), 0.1 * n(rng), 1.0));
    const Pose T_ref_tag = T_ref_imu * T_imu_cam * T_cam_tag;
    Vec8 z;
    ASSERT_TRUE(predictCorners(cam, T_ref_imu, T_imu_cam, T_ref_tag, 0.088, &z));
    std::array<Vec2, 4> meas;
    for (int i = 0; i < 4; ++i) meas[static_cast<size_t>(i)] = z.segment<2>(2 * i) + Vec2(0.3, -0.2);
    TagCornersFactor f(cam, meas, 0.088, 0.5);
    auto a = block(T_ref_imu), b = block(T_ref_tag), c = block(T_imu_cam);
    Eigen::VectorXd intr = cam.intrinsics();
    // each tangent direction by central differences through the manifold's Plus, against the analytic ambient
    // Jacobian times PlusJacobian (what Ceres forms). Not ceres::GradientChecker: its results hold Eigen objects
    // across the library boundary, and Debian's Ceres is not built with this project's -march flags.
    const int n_intr = cam.numIntrinsics();
    // the pose and intrinsics Jacobians at zero offsets (where leaving out the mode basis' change is exact)
    std::array<double, kTagOffsetModes> offsets{};
    double* params[] = {a.data(), b.data(), c.data(), intr.data(), offsets.data()};
    std::vector<Eigen::Matrix<double, 8, Eigen::Dynamic, Eigen::RowMajor>> J(5);
    double* jac[5];
    for (int i = 0; i < 5; ++i) {
      J[size_t(i)].resize(8, i < 3 ? 7 : i == 3 ? n_intr : kTagOffsetModes);
      jac[i] = J[size_t(i)].data();
    }
    double r0[8];
    ASSERT_TRUE(f.Evaluate(params, r0, jac));
    const double h = 1e-6;
    for (int blk = 0; blk < 3; ++blk) {
      Eigen::Matrix<double, 7, 6, Eigen::RowMajor> P;
      pose_m.PlusJacobian(params[blk], P.data());
      const Eigen::Matrix<double, 8, 6> analytic = J[size_t(blk)] * P;
      const std::array<double, 7> x0 = blk == 0 ? a : blk == 1 ? b : c;
      for (int d = 0; d < 6; ++d) {
        double delta[6] = {0, 0, 0, 0, 0, 0}, rp[8], rm[8];
        delta[d] = h;
        pose_m.Plus(x0.data(), delta, params[blk]);
        ASSERT_TRUE(f.Evaluate(params, rp, nullptr));
        delta[d] = -h;
        pose_m.Plus(x0.data(), delta, params[blk]);
        ASSERT_TRUE(f.Evaluate(params, rm, nullptr));
        std::copy(x0.begin(), x0.end(), params[blk]);
        for (int row = 0; row < 8; ++row)
          EXPECT_NEAR(analytic(row, d), (rp[row] - rm[row]) / (2 * h), 1e-4 * (1.0 + std::abs(analytic(row, d))))
              << "block " << blk << " tangent " << d << " row " << row;
      }
    }
    for (int d = 0; d < n_intr; ++d) {
      const double x0 = intr(d), hd = 1e-6 * std::max(1.0, std::abs(x0));
      double rp[8], rm[8];
      intr(d) = x0 + hd;
      ASSERT_TRUE(f.Evaluate(params, rp, nullptr));
      intr(d) = x0 - hd;
      ASSERT_TRUE(f.Evaluate(params, rm, nullptr));
      intr(d) = x0;
      for (int row = 0; row < 8; ++row)
        EXPECT_NEAR(J[3](row, d), (rp[row] - rm[row]) / (2 * hd), 1e-4 * (1.0 + std::abs(J[3](row, d))));
    }
    // the offsets' Jacobian, at offsets of a few hundredths of a pixel
    offsets = {0.03, -0.02, 0.01, 0.02};
    ASSERT_TRUE(f.Evaluate(params, r0, jac));
    for (int d = 0; d < kTagOffsetModes; ++d) {
      double rp[8], rm[8];
      const double x0 = offsets[size_t(d)];
      offsets[size_t(d)] = x0 + 1e-6;
      ASSERT_TRUE(f.Evaluate(params, rp, nullptr));
      offsets[size_t(d)] = x0 - 1e-6;
      ASSERT_TRUE(f.Evaluate(params, rm, nullptr));
      offsets[size_t(d)] = x0;
      for (int row = 0; row < 8; ++row) EXPECT_NEAR(J[4](row, d), (rp[row] - rm[row]) / 2e-6, 1e-6);
    }
    // a shift-u offset moves all four corners along u by the same amount (the first mode's basis vector)
    offsets = {0.0, 0.0, 0.0, 0.0};
    for (int row = 0; row < 8; row += 2) EXPECT_NEAR(J[4](row, 0), J[4](0, 0), 1e-9);
    EXPECT_NEAR(J[4](1, 0), 0.0, 1e-9);
    // and the residual is the whitened prediction error
    double r[8];
    ASSERT_TRUE(f.Evaluate(params, r, nullptr));
    EXPECT_NEAR(r[0], -0.3 / 0.5, 1e-9);
    EXPECT_NEAR(r[1], 0.2 / 0.5, 1e-9);
  }
}

// smooth motion with known derivatives: p(t), R(t) = Exp(phi(t)), sampled as an IMU with biases
struct Motion {
  Vec3 g_ref{0.0, 0.0, -9.81};
  Vec3 bg{0.01, -0.02, 0.03}, ba{0.1, -0.05, 0.2};
  Vec3 p(double t) const { return Vec3(0.5 * std::sin(1.3 * t), 0.3 * std::cos(0.9 * t), 0.2 * t * t); }
  Vec3 a(double t) const {
    return Vec3(-0.5 * 1.69 * std::sin(1.3 * t), -0.3 * 0.81 * std::cos(0.9 * t), 0.4);
  }
  Vec3 v(double t) const { return Vec3(0.5 * 1.3 * std::cos(1.3 * t), -0.3 * 0.9 * std::sin(0.9 * t), 0.4 * t); }
  // constant body rate: R(t) = R0 Exp(w t)
  Vec3 w{0.4, -0.7, 1.1};
  Mat3 R(double t) const { return expSO3(Vec3(0.1, 0.2, 0.3)) * expSO3(w * t); }
  ImuSample sample(double t) const {
    ImuSample s;
    s.t_ns = static_cast<int64_t>(std::llround(t * 1e9));
    s.gyro = w + bg;
    s.accel = R(t).transpose() * (a(t) - g_ref) + ba;
    return s;
  }
};

TEST(ImuPreintegration, PredictsExactMotionAndItsFactorIsZeroThere) {
  const Motion m;
  std::vector<ImuSample> s;
  for (int k = 0; k <= 2000; ++k) s.push_back(m.sample(k * 0.0005));  // 1 s at 2 kHz
  ImuNoise noise;
  const double t0 = 0.1, t1 = 0.6;
  ImuPreintegration pre(m.bg, m.ba, noise);
  ASSERT_TRUE(pre.integrateSamples(s, static_cast<int64_t>(t0 * 1e9), static_cast<int64_t>(t1 * 1e9)));
  EXPECT_NEAR(pre.dt(), 0.5, 1e-12);
  const double dt = pre.dt();
  const Mat3 Ri = m.R(t0);
  EXPECT_LT(logSO3((Ri * pre.dR()).transpose() * m.R(t1)).norm(), 1e-9);
  EXPECT_LT((m.v(t0) + m.g_ref * dt + Ri * pre.dv() - m.v(t1)).norm(), 2e-6);
  EXPECT_LT((m.p(t0) + m.v(t0) * dt + 0.5 * m.g_ref * dt * dt + Ri * pre.dp() - m.p(t1)).norm(), 2e-6);

  // the factor at the true states: well inside one sigma of its noise
  ImuFactor f(pre, 9.81);
  auto pi = block(Pose(Mat3(Ri), m.p(t0))), pj = block(Pose(Mat3(m.R(t1)), m.p(t1)));
  std::array<double, 9> si{}, sj{};
  for (int i = 0; i < 3; ++i) {
    si[size_t(i)] = m.v(t0)(i);
    sj[size_t(i)] = m.v(t1)(i);
    si[size_t(3 + i)] = sj[size_t(3 + i)] = m.bg(i);
    si[size_t(6 + i)] = sj[size_t(6 + i)] = m.ba(i);
  }
  const double g_dir[3] = {0.0, 0.0, -1.0};
  double r[15];
  using Vec15 = Eigen::Matrix<double, 15, 1>;
  ASSERT_TRUE(f(pi.data(), si.data(), pj.data(), sj.data(), g_dir, r));
  EXPECT_LT(Eigen::Map<Vec15>(r).norm(), 0.1);
  // a velocity 1 cm/s off shows up clearly
  sj[0] += 0.01;
  ASSERT_TRUE(f(pi.data(), si.data(), pj.data(), sj.data(), g_dir, r));
  EXPECT_GT(Eigen::Map<Vec15>(r).norm(), 3.0);
}

TEST(ImuPreintegration, BiasJacobiansMatchReintegration) {
  const Motion m;
  std::vector<ImuSample> s;
  for (int k = 0; k <= 400; ++k) s.push_back(m.sample(k * 0.005));
  const ImuNoise noise;
  ImuPreintegration pre(m.bg, m.ba, noise);
  ASSERT_TRUE(pre.integrateSamples(s, 0, 1'000'000'000));
  const Vec3 dbg(2e-4, -1e-4, 3e-4), dba(2e-3, 1e-3, -3e-3);
  ImuPreintegration moved(m.bg + dbg, m.ba + dba, noise);
  ASSERT_TRUE(moved.integrateSamples(s, 0, 1'000'000'000));
  // first order: errors far below the changes themselves
  const double dR_change = logSO3(pre.dR().transpose() * moved.dR()).norm();
  EXPECT_LT(logSO3(pre.correctedR(m.bg + dbg).transpose() * moved.dR()).norm(), 1e-3 * dR_change + 1e-12);
  EXPECT_LT((pre.correctedV(m.bg + dbg, m.ba + dba) - moved.dv()).norm(), 1e-3 * (moved.dv() - pre.dv()).norm());
  EXPECT_LT((pre.correctedP(m.bg + dbg, m.ba + dba) - moved.dp()).norm(), 1e-3 * (moved.dp() - pre.dp()).norm());
}

TEST(ImuPreintegration, AgreesWithTheFiltersPropagation) {
  const Motion m;
  std::vector<ImuSample> s;
  for (int k = 0; k <= 200; ++k) s.push_back(m.sample(k * 0.005));  // 1 s at 200 Hz, the VI-Sensor's rate
  ImuNoise noise;
  ImuPreintegration pre(m.bg, m.ba, noise);
  ASSERT_TRUE(pre.integrateSamples(s, 0, 1'000'000'000));
  ekf::ImuNominal x;
  x.T_ref_imu = Pose(Mat3(m.R(0)), m.p(0));
  x.v = m.v(0);
  x.bg = m.bg;
  x.ba = m.ba;
  x.R_g = Quat::Identity();
  ekf::Propagator prop(noise, 9.81);
  int64_t t = 0;
  for (size_t k = 0; k + 1 < s.size(); ++k) {
    // the filter holds each sample until the next; the preintegration averages the two ends
    const Vec3 gyro = 0.5 * (s[k].gyro + s[k + 1].gyro), accel = 0.5 * (s[k].accel + s[k + 1].accel);
    prop.propagate(x, t, s[k + 1].t_ns, gyro, accel);
  }
  const Mat3 R1 = m.R(0) * pre.dR();
  const Vec3 p1 = m.p(0) + m.v(0) * 1.0 + 0.5 * Vec3(0, 0, -9.81) + m.R(0) * pre.dp();
  EXPECT_LT(logSO3(R1.transpose() * x.T_ref_imu.R()).norm(), 1e-9);
  EXPECT_LT((p1 - x.T_ref_imu.p).norm(), 1e-6);
  EXPECT_LT((m.p(1.0) - x.T_ref_imu.p).norm(), 1e-3);
}

TEST(ImuPreintegration, RefusesAnIntervalWithoutSamples) {
  ImuPreintegration pre(Vec3::Zero(), Vec3::Zero(), ImuNoise{});
  std::vector<ImuSample> s(2);
  s[0].t_ns = 0;
  s[1].t_ns = 5'000'000;
  EXPECT_FALSE(pre.integrateSamples(s, 1'000'000'000, 2'000'000'000));
}

TEST(Keyframes, ChosenByMotionAmongFramesWithDetections) {
  std::vector<EstState> st;
  std::vector<int64_t> with_dets;
  for (int k = 0; k < 100; ++k) {
    EstState e;
    e.t_ns = k * 50'000'000LL;                 // 20 Hz
    e.T_ref_imu.p = Vec3(0.01 * k, 0.0, 0.0);  // 1 cm per frame
    st.push_back(e);
    if (k != 10) with_dets.push_back(e.t_ns);  // frame 10 has no detections
  }
  KeyframeOptions o;
  o.min_translation_m = 0.05;
  o.max_interval_s = 10.0;
  const auto kf = selectKeyframes(st, with_dets, o);
  ASSERT_GE(kf.size(), 2u);
  EXPECT_EQ(kf[0], 0u);
  EXPECT_EQ(kf[1], 5u);
  EXPECT_EQ(kf[2], 11u);  // 10 has none: the next frame with detections
  o.max_interval_s = 0.1;  // standing still would still give one every 0.1 s
  EXPECT_GT(selectKeyframes(st, with_dets, o).size(), 40u);
  // turning on the spot gives no parallax: no keyframe but the first (and those of the interval)
  for (int k = 0; k < 100; ++k) {
    st[size_t(k)].T_ref_imu.p.setZero();
    st[size_t(k)].T_ref_imu.q = expQuat(Vec3(0.0, 0.0, 0.02 * k));  // 1.15 deg per frame
  }
  o.max_interval_s = 10.0;
  EXPECT_EQ(selectKeyframes(st, with_dets, o).size(), 1u);
}

}  // namespace

namespace {
TEST(TagOffsetPrior, WhitensTheOffsetsByTheirSigma) {
  const TagOffsetPrior prior({0.1, 0.2, 0.05, 0.4});
  const double c[4] = {0.01, -0.02, 0.05, 0.2};
  const double* params[] = {c};
  double r[4], J[16];
  double* jac[] = {J};
  ASSERT_TRUE(prior.Evaluate(params, r, jac));
  const double expect[4] = {0.1, -0.1, 1.0, 0.5};
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR(r[i], expect[i], 1e-12);
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(J[4 * i + j], i == j ? expect[i] / c[i] : 0.0, 1e-12);
  }
}
}  // namespace
