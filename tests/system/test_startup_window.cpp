// Batch start-up (startup.window_s): the start state solved over the first window is consistent with
// its covariance across seeds, and the start comes one window after the first usable view.
#include <gtest/gtest.h>

#include <cstdio>
#include <cmath>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "tagvio/eval/consistency.hpp"
#include "tagvio/eval/evaluation.hpp"
#include "tagvio/filter/corner_noise_model.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "tagvio/sim/simulator.hpp"
#include "test_paths.hpp"

using namespace tagvio;
using namespace tagvio::sim;

namespace {

struct Start {
  double t_first_frame_s = 0, t_start_s = 0;
  double nees_pose = 0, nees_vel = 0, err_p = 0, err_deg = 0;
};

// a measurement-level run of the table scene (0.5 px corners) with the printed tag sizes, and its errors against
// ground truth in the reference tag's frame (no rows if it never started)
struct TableRun {
  RunResult r;
  eval::Metrics m;
};

TableRun runTable(double duration_s, uint64_t seed, RunOptions o) {
  const SimConfig c = test::measurementSim("table", "handheld", duration_s, seed, 0.5);
  auto gt = std::make_shared<std::vector<GtState>>();
  SimSource src(c, groundTruthRecorder(gt));
  o.progress = false;
  const std::vector<TagPose> gt_tags = groundTruthTags(src.simulator());
  for (const auto& t : gt_tags) o.filter.tags.sizes[t.id] = t.size;
  TableRun out;
  out.r = runEstimator(src, o);
  for (const auto& t : gt_tags)
    if (t.id == out.r.reference_tag && !out.r.states.empty())
      out.m = eval::evaluate(out.r.states, eval::toReferenceFrame(*gt, t.T));
  return out;
}

Start firstState(uint64_t seed, double window_s) {
  RunOptions o;
  o.filter.setWhiteCornerNoise(0.5);
  o.filter.startup.window_s = window_s;
  const TableRun run = runTable(3.0, seed, o);
  Start s;
  if (run.m.rows.empty() || run.r.frames.empty()) return s;
  const eval::ErrorRow& e = run.m.rows.front();
  s.t_first_frame_s = run.r.frames.front().first * 1e-9;
  s.t_start_s = e.t_ns * 1e-9;
  s.nees_pose = e.nees_pose;
  s.nees_vel = e.nees_vel;
  s.err_p = e.e_p.norm();
  s.err_deg = e.e_theta.norm() * 180.0 / M_PI;
  return s;
}

}  // namespace

TEST(StartupWindow, StartStateIsConsistentAcrossSeeds) {
  const int n = 20;
  double sum_pose = 0, sum_vel = 0, classic_pose = 0, classic_vel = 0, mean_p = 0, classic_p = 0;
  for (int k = 0; k < n; ++k) {
    const Start w = firstState(100 + k, 1.0);
    const Start c = firstState(100 + k, 0.0);
    ASSERT_GT(w.t_start_s, 0.0) << "seed " << 100 + k << ": no start";
    // the window opens at the first usable view and lasts 1 s
    EXPECT_GE(w.t_start_s, w.t_first_frame_s + 1.0 - 1e-6);
    EXPECT_LE(w.t_start_s, w.t_first_frame_s + 1.2);
    sum_pose += w.nees_pose;
    sum_vel += w.nees_vel;
    classic_pose += c.nees_pose;
    classic_vel += c.nees_vel;
    mean_p += w.err_p / n;
    classic_p += c.err_p / n;
  }
  const eval::Band b6 = eval::averageChi2Band(n, 6, 0.99), b3 = eval::averageChi2Band(n, 3, 0.99);
  std::printf("start state over %d seeds: window 1 s ANEES pose %.2f, velocity %.2f, mean |e_p| %.1f mm; "
              "classic start ANEES pose %.2f, velocity %.2f, mean |e_p| %.1f mm; 99 %% bands d=6 [%.2f, %.2f], "
              "d=3 [%.2f, %.2f]\n",
              n, sum_pose / n, sum_vel / n, mean_p * 1e3, classic_pose / n, classic_vel / n, classic_p * 1e3, b6.lo,
              b6.hi, b3.lo, b3.hi);
  EXPECT_TRUE(b6.contains(sum_pose / n));
  EXPECT_TRUE(b3.contains(sum_vel / n));
}

// `corner_noise.scale: auto`: white 0.5 px corners, the filter's white model told 0.1 px. Before the start the
// single-tag PnP residuals measure 0.5 px (scale ~5); once running the updates' NIS keep it there, and the NIS and
// pose NEES come out consistent although the configured sigma is 5x too small.
TEST(CornerNoiseScale, AutoScaleRecoversAFiveTimesTooSmallSigma) {
  RunOptions o;
  o.filter.setWhiteCornerNoise(0.1);
  o.filter.corner_noise.estimate_scale = true;
  const TableRun run = runTable(20.0, 3, o);
  const RunResult& r = run.r;
  const auto& k = r.counters;
  // the start-up measurement: 0.5 px from the first frame's PnP residuals (2 dof per view, the median of 3 views:
  // within a factor 2)
  EXPECT_GE(k.corner_noise_views, 3);
  EXPECT_GT(k.corner_noise_px, 0.25);
  EXPECT_LT(k.corner_noise_px, 1.0);
  // running: the NIS-driven scale within 15 % of the truth, the NIS per 8 rows near 8, few gated updates
  EXPECT_NEAR(k.corner_noise_scale, 5.0, 0.75);
  EXPECT_GT(r.meanNis(), 6.0);
  EXPECT_LT(r.meanNis(), 10.0);
  EXPECT_LT(k.outliers_gated, k.updates_accepted / 100);
  EXPECT_EQ(k.reinitialisations, 0);
  // the pose is consistent with it (mean NEES, d = 6)
  const eval::Metrics& m = run.m;
  ASSERT_FALSE(m.rows.empty());
  double nees = 0;
  for (const auto& e : m.rows) nees += e.nees_pose;
  nees /= static_cast<double>(m.rows.size());
  std::printf("auto scale: start %.3f px over %ld views, final scale %.3f, mean NIS %.2f, gated %ld of %ld, pose NEES %.2f\n",
              k.corner_noise_px, k.corner_noise_views, k.corner_noise_scale, r.meanNis(), k.outliers_gated,
              k.updates_accepted + k.outliers_gated, nees);
  EXPECT_GT(nees, 3.0) << "underconfident";
  EXPECT_LT(nees, 12.0) << "overconfident";
}

// the meter: the median of chi2_2 residuals over the window, robust to misdetections
TEST(CornerNoiseScale, MeterRecoversSigmaFromPnpResidualsAndIgnoresOutliers) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n01;
  ekf::CornerNoiseMeter meter(200);
  for (int i = 0; i < 400; ++i) {
    const double a = 0.3 * n01(rng), b = 0.3 * n01(rng);
    // every tenth view a misdetection 30 px off
    meter.add(i % 10 == 0 ? 900.0 : a * a + b * b);
  }
  EXPECT_EQ(meter.views(), 400);
  EXPECT_NEAR(meter.sigmaPx(), 0.3, 0.05);
  ekf::CornerNoiseMeter empty;
  EXPECT_EQ(empty.sigmaPx(), 0.0);
}
