// Real-data validation pieces that need no recording: the board-PnP corner noise and its fit against the body rate.
#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "tagvio/core/geometry.hpp"
#include "tagvio/eval/real_eval.hpp"

namespace tagvio {
namespace {

// frames whose residuals are drawn with sigma^2 = a^2 + (b |w|)^2 at a known body rate; the fit returns a and b,
// and the pooled sigma is the dof-weighted mean
TEST(RealEval, BoardPnpNoiseFitAgainstTheBodyRate) {
  const double a = 0.33, b = 0.18;
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> rate(0.0, 3.0);
  std::vector<BoardPnpFrame> pnp;
  std::vector<EstState> states;
  double ss = 0, dof = 0;
  for (int k = 0; k < 2000; ++k) {
    const double w = rate(rng);
    const double sigma = std::sqrt(a * a + b * b * w * w);
    BoardPnpFrame f;
    f.t_ns = 1000000000LL + 50000000LL * k;
    f.n_points = 60;
    for (int i = 0; i < 2 * f.n_points - 6; ++i) f.sum_sq_px += std::pow(sigma * n01(rng), 2);
    f.rms_px = std::sqrt(f.sum_sq_px / f.n_points);
    ss += f.sum_sq_px;
    dof += 2 * f.n_points - 6;
    pnp.push_back(f);
    EstState s;
    s.t_ns = f.t_ns;
    s.omega_imu = Vec3(0.6, -0.8, 0.0) * w;  // |omega| = w
    states.push_back(s);
  }
  const PnpResidualStats r = pnpResidualStats(pnp, states);
  EXPECT_EQ(r.frames, 2000);
  EXPECT_EQ(r.rate_frames, 2000);
  EXPECT_NEAR(r.sigma_px, std::sqrt(ss / dof), 1e-12);
  EXPECT_NEAR(r.sigma0_px, a, 0.02 * a);
  EXPECT_NEAR(r.per_radps_px, b, 0.04 * b);
  // without states: the pooled figures only
  const PnpResidualStats p = pnpResidualStats(pnp);
  EXPECT_EQ(p.rate_frames, 0);
  EXPECT_NEAR(p.sigma_px, r.sigma_px, 1e-15);
  // noise that does not grow with the rate: no blur term
  for (auto& f : pnp) f.sum_sq_px = a * a * (2 * f.n_points - 6);
  const PnpResidualStats flat = pnpResidualStats(pnp, states);
  EXPECT_NEAR(flat.sigma0_px, a, 1e-9);
  EXPECT_NEAR(flat.per_radps_px, 0.0, 1e-4);
}


// a 6 x 6 board seen from 1 m with 0.3 px corner noise: the board PnP's position sigma (from its own residual)
// matches the spread of the camera position over 400 noise draws, and compareTrajectory's "sure" subset keeps only
// the frames whose sigma is below kSureReferenceSigmaM (here: all of the full board's, none of a single row's)
TEST(RealEval, BoardPnpPositionSigmaMatchesItsSpreadAndSelectsTheSureFrames) {
  CameraModel cam;
  std::map<int, std::array<Vec3, 4>> board;
  for (int id = 0; id < 36; ++id)
    for (int i = 0; i < 4; ++i)
      board[id][size_t(i)] = Vec3(0.1144 * (id % 6) + 0.088 * (i == 1 || i == 2), 0.1144 * (id / 6) + 0.088 * (i >= 2), 0);
  const Pose T_board_cam(expQuat(Vec3(3.0, 0.2, -0.1)), Vec3(0.3, 0.3, 1.0));
  ASSERT_GT((T_board_cam.inverse() * board[5][0]).z(), 0.5);
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, 0.3);
  auto frameOf = [&](int64_t t_ns, int tags) {
    RecordedFrame f;
    f.t_ns = t_ns;
    for (int id = 0; id < tags; ++id) {
      TagDetection d;
      d.id = id;
      for (int i = 0; i < 4; ++i)
        d.corners_px[size_t(i)] = cam.project(T_board_cam.inverse() * board[id][size_t(i)]) + Vec2(noise(rng), noise(rng));
      f.detections.push_back(d);
    }
    return f;
  };
  std::vector<RecordedFrame> frames;
  for (int k = 0; k < 400; ++k) frames.push_back(frameOf(1000000000LL + 50000000LL * k, 36));
  BoardPnpOptions opts;
  const auto pnp = boardPnp(frames, board, cam, opts);
  ASSERT_EQ(pnp.size(), 400u);
  Vec3 mean = Vec3::Zero();
  Mat3 predicted = Mat3::Zero();
  for (const auto& f : pnp) mean += f.T_board_cam.p / 400.0, predicted += f.cov_p / 400.0;
  Mat3 spread = Mat3::Zero();
  for (const auto& f : pnp) spread += (f.T_board_cam.p - mean) * (f.T_board_cam.p - mean).transpose() / 399.0;
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(std::sqrt(spread(a, a)), std::sqrt(predicted(a, a)), 0.1 * std::sqrt(predicted(a, a))) << a;
  EXPECT_LT(std::sqrt(predicted.trace()), kSureReferenceSigmaM);

  // the estimate equals the truth; 40 more frames see only one row of 4 tags: their PnP is far less sure
  std::vector<RecordedFrame> few;
  for (int k = 0; k < 40; ++k) few.push_back(frameOf(1000000000LL + 50000000LL * (400 + k), 4));
  auto all = boardPnp(frames, board, cam, opts);
  const auto far = boardPnp(few, board, cam, opts);
  ASSERT_EQ(far.size(), 40u);
  for (const auto& f : far) EXPECT_GT(std::sqrt(f.cov_p.trace()), kSureReferenceSigmaM);
  all.insert(all.end(), far.begin(), far.end());
  std::vector<EstState> states;
  for (const auto& f : all) {
    EstState s;
    s.t_ns = f.t_ns;
    s.T_ref_imu = T_board_cam;  // ref = board, imu = cam
    states.push_back(s);
  }
  const TrajectoryAgreement a = compareTrajectory(states, Pose(), Pose(), all);
  EXPECT_EQ(a.n, 440);
  EXPECT_EQ(a.n_sure, 400);
  EXPECT_LE(a.sure_pos_max_m, a.pos_max_m);
  EXPECT_LT(a.sure_pos_rms_m, a.pos_rms_m);
  EXPECT_LT(a.sure_pos_rms_m, 2.0 * std::sqrt(predicted.trace()));
}
}  // namespace
// the per-frame RMS summary: median, 90 % and max of the frames' RMS (101 frames with RMS 0.00, 0.01, ..., 1.00 px)
TEST(RealEval, PerFrameRmsQuantiles) {
  std::vector<BoardPnpFrame> pnp(101);
  for (int k = 0; k < 101; ++k) {
    pnp[size_t(100 - k)].rms_px = 0.01 * k;  // out of order on purpose
    pnp[size_t(100 - k)].n_points = 20;
  }
  const PnpResidualStats r = pnpResidualStats(pnp);
  EXPECT_NEAR(r.median_rms_px, 0.50, 1e-12);
  EXPECT_NEAR(r.p90_rms_px, 0.90, 1e-12);
  EXPECT_NEAR(r.max_rms_px, 1.00, 1e-12);
  EXPECT_NEAR(r.mean_rms_px, 0.50, 1e-12);
}

}  // namespace tagvio

namespace tagvio {
namespace {
// The board's pitch from its images: corners of a board whose tag centres lie 1 % farther apart than the target
// file says (the tags' own size as given) give a pitch scale of 1.01, the board as given 1.00, each to 1e-3, and the
// fitted residual falls to the corner noise
TEST(RealEval, BoardPitchFromTheImagesFindsAPrintOfAnotherSpacing) {
  CameraModel cam;
  std::map<int, std::array<Vec3, 4>> board, printed;
  for (int id = 0; id < 36; ++id)
    for (int i = 0; i < 4; ++i) {
      const Vec3 centre(0.1144 * (id % 6) + 0.044, 0.1144 * (id / 6) + 0.044, 0);
      const Vec3 offset(0.088 * ((i == 1 || i == 2) - 0.5), 0.088 * ((i >= 2) - 0.5), 0);
      board[id][size_t(i)] = centre + offset;
      printed[id][size_t(i)] = 1.01 * centre + offset;
    }
  std::mt19937 rng(12);
  std::normal_distribution<double> noise(0.0, 0.2);
  auto frames = [&](const std::map<int, std::array<Vec3, 4>>& truth) {
    std::vector<RecordedFrame> out;
    for (int k = 0; k < 80; ++k) {
      // the camera 0.7-1.3 m in front of the board's centre, tilted
      const Pose T_board_cam(expQuat(Vec3(3.0 + 0.1 * std::sin(k), 0.2 * std::cos(0.7 * k), 0.1)),
                             Vec3(0.3 + 0.1 * std::sin(0.3 * k), 0.3, 1.0 + 0.3 * std::cos(0.5 * k)));
      RecordedFrame f;
      f.t_ns = 1000000000LL + 50000000LL * k;
      for (int id = 0; id < 36; ++id) {
        TagDetection d;
        d.id = id;
        for (int i = 0; i < 4; ++i)
          d.corners_px[size_t(i)] =
              cam.project(T_board_cam.inverse() * truth.at(id)[size_t(i)]) + Vec2(noise(rng), noise(rng));
        f.detections.push_back(d);
      }
      out.push_back(f);
    }
    return out;
  };
  const BoardPitch asGiven = measureBoardPitch(frames(board), board, cam, BoardPnpOptions{}, 1);
  const BoardPitch other = measureBoardPitch(frames(printed), board, cam, BoardPnpOptions{}, 1);
  std::printf("pitch as given %.4f (sigma %.3f -> %.3f px), printed 1 %% wider %.4f (sigma %.3f -> %.3f px)\n",
              asGiven.pitch_scale, asGiven.sigma_nominal_px, asGiven.sigma_fitted_px, other.pitch_scale,
              other.sigma_nominal_px, other.sigma_fitted_px);
  EXPECT_EQ(asGiven.frames, 80);
  EXPECT_NEAR(asGiven.pitch_scale, 1.0, 1e-3);
  EXPECT_NEAR(other.pitch_scale, 1.01, 1e-3);
  EXPECT_GT(other.sigma_nominal_px, 0.25);  // the misfit shows in the residual (measured 0.296 px)
  EXPECT_NEAR(other.sigma_fitted_px, 0.2, 0.02);  // and is gone at the fitted pitch
}
}  // namespace
}  // namespace tagvio
