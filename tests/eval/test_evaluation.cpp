#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <unistd.h>

#include "tagvio/eval/evaluation.hpp"
#include "tagvio/eval/online_metrics.hpp"

using namespace tagvio;
using namespace tagvio::eval;

namespace {

std::vector<GtState> circleGt(int n) {
  std::vector<GtState> gt;
  for (int i = 0; i < n; ++i) {
    GtState g;
    g.t_ns = int64_t(i) * 5'000'000;  // 200 Hz
    const double t = i * 0.005;
    g.T_world_imu = Pose(expQuat(Vec3(0.1 * std::sin(t), 0.2, t)), Vec3(std::cos(t), std::sin(t), 0.3 * t));
    g.v_world = Vec3(-std::sin(t), std::cos(t), 0.3);
    g.omega_imu = Vec3(0.0, 0.0, 1.0);
    gt.push_back(g);
  }
  return gt;
}

}  // namespace

TEST(Evaluation, KnownConstantOffsetGivesItsRmse) {
  auto gt = circleGt(400);
  std::vector<EstState> est;
  for (size_t i = 0; i < gt.size(); i += 10) {
    EstState e;
    e.t_ns = gt[i].t_ns;
    e.T_ref_imu = Pose(gt[i].T_world_imu.q * expQuat(Vec3(0.0, 0.0, 0.01)), gt[i].T_world_imu.p + Vec3(0.003, -0.004, 0));
    e.v_ref = gt[i].v_world + Vec3(0.02, 0, 0);
    e.omega_imu = gt[i].omega_imu;
    e.P_pose = Mat6::Identity() * 1e-4;
    e.P_vel = Mat3::Identity() * 1e-4;
    est.push_back(e);
  }
  Metrics m = evaluate(est, gt);
  EXPECT_EQ(m.n, 40);
  EXPECT_NEAR(m.ate_pos_rmse, 0.005, 1e-12);
  EXPECT_NEAR(m.ate_rot_rmse_deg, 0.01 * 180 / M_PI, 1e-9);
  EXPECT_NEAR(m.vel_rmse, 0.02, 1e-12);
  EXPECT_NEAR(m.rate_rmse, 0.0, 1e-12);
  // e = [p_gt - p_est; Log(R_est^T R_gt)]: nees_pos = (0.003^2+0.004^2)/1e-4
  EXPECT_NEAR(m.rows[0].nees_pos, 0.25, 1e-9);
  EXPECT_NEAR(m.rows[0].e_theta.z(), -0.01, 1e-12);
}

// A straight path at 1.25 m/s along x, estimated 1 % too long: every 0.5 m segment is estimated 5 mm too long and
// every 1 m one 10 mm; the segments start at every estimate that still has one ahead of it.
TEST(Evaluation, RelativePoseErrorOfAScaleErrorIsItsShareOfTheDistance) {
  std::vector<GtState> gt;
  std::vector<EstState> est;
  for (int i = 0; i <= 40; ++i) {
    GtState g;
    g.t_ns = int64_t(i) * 100'000'000;
    g.T_world_imu.p = Vec3(0.125 * i, 0, 0);  // exact in binary: the path lengths add up without round-off
    gt.push_back(g);
    EstState e;
    e.t_ns = g.t_ns;
    e.T_ref_imu.p = 1.01 * g.T_world_imu.p;
    e.P_pose = Mat6::Identity();
    e.P_vel = Mat3::Identity();
    est.push_back(e);
  }
  const Metrics m = evaluate(est, gt, Alignment::None, {0.5, 1.0, 10.0});
  ASSERT_EQ(m.rpe_pos_rmse.count(0.5), 1u);
  EXPECT_NEAR(m.rpe_pos_rmse.at(0.5), 0.005, 1e-12);
  EXPECT_NEAR(m.rpe_pos_rmse.at(1.0), 0.010, 1e-12);
  EXPECT_NEAR(m.rpe_rot_rmse_deg.at(0.5), 0.0, 1e-12);
  EXPECT_EQ(m.rpe_pos_rmse.count(10.0), 0u) << "the 5 m path has no 10 m segment";
}

// Ground truth and estimates arriving interleaved as in a run (an estimate before the truth sample after it):
// LiveEvaluation gives evaluate()'s numbers exactly, while holding a few samples instead of the whole run.
TEST(Evaluation, LiveEvaluationGivesTheBatchNumbersInBoundedMemory) {
  const std::vector<GtState> gt = circleGt(4000);  // 20 s at 200 Hz
  TagPose ref;
  ref.id = 7;
  ref.T = Pose(expQuat(Vec3(0.1, -0.2, 0.3)), Vec3(0.5, -1.0, 0.2));
  const std::vector<GtState> gt_ref = toReferenceFrame(gt, ref.T);
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 1.0);
  auto truth = std::make_shared<GroundTruthStream>();
  LiveEvaluation live(truth, {ref});
  std::vector<EstState> est;
  size_t most_held = 0;
  for (size_t i = 0; i < gt.size(); ++i) {
    if (i % 10 == 3 && i + 1 < gt.size()) {
      // a frame between samples i - 1 and i: its estimate comes before sample i
      const int64_t t = gt[i].t_ns - 2'000'000;
      const GtState g = *interpolate(gt_ref, t);
      EstState e;
      e.t_ns = t;
      e.T_ref_imu = Pose(g.T_world_imu.q * expQuat(Vec3(n(rng), n(rng), n(rng)) * 1e-3),
                         g.T_world_imu.p + Vec3(n(rng), n(rng), n(rng)) * 2e-3);
      e.v_ref = g.v_world + Vec3(n(rng), n(rng), n(rng)) * 1e-2;
      e.omega_imu = g.omega_imu;
      e.P_pose = Mat6::Identity() * 4e-6;
      e.P_vel = Mat3::Identity() * 1e-4;
      est.push_back(e);
      live.addEstimate(e, ref.id);
      live.advance(t);
    }
    truth->push(gt[i]);
    most_held = std::max(most_held, truth->size());
  }
  const Metrics batch = evaluate(est, gt_ref);
  const Metrics online = live.finish();
  ASSERT_EQ(online.n, batch.n);
  EXPECT_EQ(online.n, 400);
  // the same up to round-off (the live path interpolates before it moves the truth into ref, evaluate() after)
  const auto same = [](double a, double b) { EXPECT_NEAR(a, b, 1e-12 * std::max(1.0, std::abs(b))); };
  same(online.ate_pos_rmse, batch.ate_pos_rmse);
  same(online.ate_rot_rmse_deg, batch.ate_rot_rmse_deg);
  same(online.vel_rmse, batch.vel_rmse);
  same(online.pos_max, batch.pos_max);
  same(online.mean_nees_pose, batch.mean_nees_pose);
  same(online.mean_nees_vel, batch.mean_nees_vel);
  EXPECT_GT(batch.ate_pos_rmse, 1e-3);
  ASSERT_EQ(online.rpe_pos_rmse.size(), batch.rpe_pos_rmse.size());
  EXPECT_FALSE(batch.rpe_pos_rmse.empty());
  for (const auto& [d, v] : batch.rpe_pos_rmse) same(online.rpe_pos_rmse.at(d), v);
  EXPECT_TRUE(online.rows.empty());
  EXPECT_LE(most_held, 22u) << "two frame intervals of samples (an estimate is matched at the next frame), not the run";

  // no estimate for a long time (a filter that has not started): the truth of the horizon (5 s) before the latest
  // frame is held, no more
  auto idle_truth = std::make_shared<GroundTruthStream>();
  LiveEvaluation idle(idle_truth, {ref});
  size_t idle_most = 0;
  for (size_t i = 0; i < gt.size(); ++i) {
    idle_truth->push(gt[i]);
    if (i % 10 == 0) idle.advance(gt[i].t_ns);
    idle_most = std::max(idle_most, idle_truth->size());
  }
  EXPECT_LE(idle_most, 1012u);
  EXPECT_GE(idle_most, 1000u);
  EXPECT_EQ(idle.finish().n, 0);
}

TEST(Evaluation, InterpolationIsExactOnSamplesAndBetweenForLinearMotion) {
  std::vector<GtState> gt(2);
  gt[0].t_ns = 0;
  gt[1].t_ns = 10;
  gt[1].T_world_imu = Pose(expQuat(Vec3(0, 0, 1.0)), Vec3(1, 2, 3));
  auto mid = interpolate(gt, 5);
  ASSERT_TRUE(mid.has_value());
  EXPECT_NEAR((mid->T_world_imu.p - Vec3(0.5, 1, 1.5)).norm(), 0, 1e-12);
  EXPECT_NEAR(logQuat(mid->T_world_imu.q).z(), 0.5, 1e-12);
  EXPECT_FALSE(interpolate(gt, 11).has_value());
}

TEST(Evaluation, AlignmentRecoversAKnownTransform) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0, 1);
  std::vector<Vec3> a, b;
  const Pose T(expQuat(Vec3(0.3, -0.2, 1.1)), Vec3(1, -2, 0.5));
  const Pose Tyaw(expQuat(Vec3(0, 0, -0.7)), Vec3(0.1, 0.2, 0.3));
  std::vector<Vec3> byaw;
  for (int i = 0; i < 50; ++i) {
    Vec3 x(n(rng), n(rng), n(rng));
    a.push_back(x);
    b.push_back(T * x);
    byaw.push_back(Tyaw * x);
  }
  Pose E = alignSE3(a, b);
  EXPECT_LT(boxminus(E, T).norm(), 1e-9);
  Pose Y = alignPositionYaw(a, byaw);
  EXPECT_LT(boxminus(Y, Tyaw).norm(), 1e-9);
}

TEST(Evaluation, NeesOfErrorsDrawnFromTheCovarianceAveragesToDimension) {
  auto gt = circleGt(2001);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n(0, 1);
  Mat6 P = Mat6::Zero();
  P.diagonal() << 4e-6, 9e-6, 1e-6, 1e-6, 4e-6, 2e-6;
  P(0, 1) = P(1, 0) = 3e-6;
  Eigen::LLT<Mat6> L(P);
  std::vector<EstState> est;
  for (const auto& g : gt) {
    Vec6 z;
    for (int k = 0; k < 6; ++k) z[k] = n(rng);
    const Vec6 e = L.matrixL() * z;  // e = gt [-] est  =>  est = gt [+] (-e) to first order; use exact inverse
    EstState s;
    s.t_ns = g.t_ns;
    s.T_ref_imu = Pose(g.T_world_imu.q * expQuat(-e.tail<3>()), g.T_world_imu.p - e.head<3>());
    s.P_pose = P;
    s.P_vel = Mat3::Identity();
    s.v_ref = g.v_world;
    est.push_back(s);
  }
  Metrics m = evaluate(est, gt);
  // mean of 2001 chi2(6) draws: sd of the mean = sqrt(12/2001) = 0.077; 4 sigma bound
  EXPECT_NEAR(m.mean_nees_pose, 6.0, 0.31);
  EXPECT_NEAR(m.mean_nees_pos, 3.0, 0.22);
}

TEST(Evaluation, TagPairErrorsInTheReferenceFrame) {
  std::vector<TagPose> gt(3), est(2);
  gt[0].id = 0;
  gt[0].T = Pose(expQuat(Vec3(0.5, 0, 0)), Vec3(1, 1, 0));
  gt[1].id = 1;
  gt[1].T = gt[0].T * Pose(Quat::Identity(), Vec3(0.5, 0, 0));
  gt[2].id = 2;
  gt[2].T = gt[0].T * Pose(expQuat(Vec3(0, 0, 0.2)), Vec3(0, 0.4, 0));
  est[0].id = 1;
  est[0].T = Pose(Quat::Identity(), Vec3(0.501, 0, 0));
  est[0].P = Mat6::Identity() * 1e-6;
  est[1].id = 2;
  est[1].T = Pose(expQuat(Vec3(0, 0, 0.2 + 0.001)), Vec3(0, 0.4, 0));
  est[1].P = Mat6::Identity() * 1e-6;
  Metrics m;
  evaluateTags(est, gt, 0, m);
  ASSERT_EQ(m.tags.size(), 2u);
  EXPECT_NEAR(m.tags[0].e.head<3>().x(), -0.001, 1e-12);
  ASSERT_EQ(m.tag_pairs.size(), 3u);  // (0,1) (0,2) (1,2)
  EXPECT_NEAR(m.tag_pairs[0].distance_error, 0.001, 1e-12);
  EXPECT_NEAR(m.tag_pairs[1].rotation_error_deg, 0.001 * 180 / M_PI, 1e-9);
  EXPECT_NEAR(m.tag_distance_max, 0.001, 1e-9);
}

TEST(Evaluation, TagPairsOverTimeFromARunFile) {
  namespace fs = std::filesystem;
  const fs::path d = fs::temp_directory_path() / ("tagvio_eval_pairs_" + std::to_string(::getpid()));
  fs::create_directories(d);
  // ground truth: ref tag 0 at (1,1,0) turned 0.5 rad about x, tag 1 0.5 m along its x, tag 2 0.4 m along its y
  std::vector<TagPose> gt(3);
  gt[0].id = 0;
  gt[0].T = Pose(expQuat(Vec3(0.5, 0, 0)), Vec3(1, 1, 0));
  gt[1].id = 1;
  gt[1].T = gt[0].T * Pose(Quat::Identity(), Vec3(0.5, 0, 0));
  gt[2].id = 2;
  gt[2].T = gt[0].T * Pose(Quat::Identity(), Vec3(0, 0.4, 0));
  // two frames: first tag 1 is 2 mm long, then 1 mm long and tag 2 appears 0.01 rad off
  {
    std::ofstream f(d / "tags_over_time.csv");
    f << "#t_ns,id,p_x,p_y,p_z,q_w,q_x,q_y,q_z,sigma_p,sigma_theta\n"
      << "100,1,0.502,0,0,1,0,0,0,0.01,0.01\n"
      << "200,1,0.501,0,0,1,0,0,0,0.01,0.01\n";
    const Quat q = expQuat(Vec3(0, 0, 0.01));
    f << "200,2,0,0.4,0," << q.w() << "," << q.x() << "," << q.y() << "," << q.z() << ",0.01,0.01\n";
  }
  const long rows = writeTagPairsOverTime((d / "tags_over_time.csv").string(), gt, 0, (d / "out.csv").string());
  // frame 100: pair (0,1); frame 200: (0,1), (0,2), (1,2)
  EXPECT_EQ(rows, 4);
  std::ifstream in(d / "out.csv");
  std::string header, r1, r2;
  std::getline(in, header);
  std::getline(in, r1);
  std::getline(in, r2);
  EXPECT_NE(r1.find("100,0,1,0.5"), std::string::npos) << r1;
  EXPECT_NEAR(std::stod(r1.substr(r1.rfind(',', r1.rfind(',') - 1) + 1)), 0.002, 1e-9) << r1;
  EXPECT_NE(r2.find("200,0,1"), std::string::npos) << r2;
  fs::remove_all(d);
}
