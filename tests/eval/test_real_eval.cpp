// Real-data validation pieces that need no recording: the board-PnP corner noise and its fit against the body rate.
#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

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
