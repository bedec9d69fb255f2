// Start-up and new-tag options for large rooms: the anchor wait (startup.anchor_max_wait_s) and the
// multi-view new-tag initialisation (new_tags.window_s), on the dense scene (4 x 4 x 4 m, 24 tags,
// most of them 2-4 m away), measurement level, fixed seeds.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "tagvio/eval/evaluation.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "tagvio/sim/simulator.hpp"
#include "test_paths.hpp"

using namespace tagvio;
using namespace tagvio::sim;

namespace {

struct Outcome {
  RunResult run;
  eval::Metrics m;
};

Outcome runDense(uint64_t seed, const FilterConfig& f, double noise_px) {
  const SimConfig c = test::measurementSim("dense", "handheld", 20.0, seed, noise_px);
  auto gt = std::make_shared<std::vector<GtState>>();
  SimSource src(c, groundTruthRecorder(gt));
  RunOptions o;
  o.progress = false;
  o.filter = f;
  const std::vector<TagPose> gt_tags = groundTruthTags(src.simulator());
  for (const auto& t : gt_tags) o.filter.tags.sizes[t.id] = t.size;
  Outcome out;
  out.run = runEstimator(src, o);
  for (const auto& t : gt_tags) {
    if (t.id != out.run.reference_tag) continue;
    out.m = eval::evaluate(out.run.states, eval::toReferenceFrame(*gt, t.T));
    eval::evaluateTags(eval::tagPoses(out.run.map), gt_tags, t.id, out.m);
  }
  return out;
}

FilterConfig denseConfig(double sigma_px) {
  // the gates of config/vi_sensor.yaml (its multi-view window is switched on by the tests that need it)
  FilterConfig f;
  f.setWhiteCornerNoise(sigma_px);
  f.new_tags.max_rot_sigma = 0.01;
  f.startup.anchor_max_rot_sigma = 0.02;
  f.startup.window_s = 1.0;
  return f;
}

}  // namespace

// 1 px corners in the dense room: no single view of any tag has a PnP attitude sigma below 0.02 rad, so without
// the wait the filter never starts, and says why; with a 3 s wait it starts from the best view of a frame, and
// says so
TEST(StartupOptions, AnchorWaitStartsTheFilterAndTheReportSaysWhy) {
  FilterConfig f = denseConfig(1.0);
  const Outcome never = runDense(9, f, 1.0);
  EXPECT_TRUE(never.run.states.empty());
  EXPECT_EQ(never.run.counters.start_t_ns, -1);
  EXPECT_GT(never.run.counters.anchor_views, 0);
  EXPECT_GT(never.run.counters.best_anchor_rot_sigma, 0.02);
  const std::string why = never.run.startupReport(f);
  EXPECT_NE(why.find("never started"), std::string::npos) << why;
  EXPECT_NE(why.find("startup.anchor_max_rot_sigma"), std::string::npos) << why;

  f.startup.anchor_max_wait_s = 3.0;
  const Outcome waited = runDense(9, f, 1.0);
  ASSERT_FALSE(waited.run.states.empty());
  EXPECT_TRUE(waited.run.counters.anchor_wait_expired);
  const double t_start = (waited.run.counters.start_t_ns - waited.run.frames.front().first) * 1e-9;
  EXPECT_GE(t_start, 3.0);   // not before the wait is over
  EXPECT_LT(t_start, 10.0);  // (first anchor view ~1 s, wait 3 s, window 1 s)
  EXPECT_NE(waited.run.startupReport(f).find("started"), std::string::npos);
  EXPECT_EQ(waited.run.failure, "");
  // (no accuracy bound: from one far, poorly seen reference tag the estimate is decimetres to metres off,
  // docs/accuracy.md "dense at 1 px"; the option trades that for a running filter and is off by default)
  EXPECT_TRUE(std::isfinite(waited.m.ate_pos_rmse));
}

// 0.5 px corners: far tags whose single views never meet the 0.01 rad gate enter by delayed initialisation over
// their last second of views (poses cloned); the map then holds several times as many tags, at cm level
TEST(StartupOptions, MultiViewInitialisationMapsFarTags) {
  FilterConfig f = denseConfig(0.5);
  const Outcome single = runDense(1, f, 0.5);
  f.new_tags.window_s = 1.0;
  const Outcome multi = runDense(1, f, 0.5);
  ASSERT_FALSE(single.run.states.empty());
  ASSERT_FALSE(multi.run.states.empty());
  EXPECT_GE(multi.run.map.tags.size(), 2 * single.run.map.tags.size()) << single.run.map.tags.size();
  EXPECT_GE(multi.run.map.tags.size(), 12u);
  EXPECT_LT(multi.m.tag_distance_rmse, 0.01);
  EXPECT_LT(multi.m.tag_rotation_rmse_deg, 1.0);
  EXPECT_LT(multi.m.ate_pos_rmse, 0.03);
  EXPECT_EQ(multi.run.failure, "");
}
