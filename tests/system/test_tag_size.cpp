// The tag size as an online state (filter: tag_size: estimate): one scale on every configured size, observable
// through the IMU. Measurement-level simulation of the table scene, handheld.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "tagvio/core/errors.hpp"
#include "tagvio/filter/filter_config.hpp"
#include "tagvio/filter/tag_ekf.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "test_paths.hpp"

using namespace tagvio;

namespace {

// the run with every tag configured size_factor times its true size, the size scale estimated
RunResult runWith(const sim::SimConfig& c, double size_factor, bool estimate = true) {
  sim::SimSource src(c);
  RunOptions opts;
  for (const auto& t : sim::groundTruthTags(src.simulator())) opts.filter.tags.sizes[t.id] = size_factor * t.size;
  opts.filter.tag_size.estimate = estimate;
  opts.progress = false;
  return runEstimator(src, opts);
}

}  // namespace

// configured 5 % too large, 30 s of handheld motion at 0.3 px corners (about the real VI-Sensor's): the scale
// ends within 0.5 % of the truth on each of 3 seeds (measured 0.09-0.14 %, its sigma 0.08 %), and tags.yaml's
// sizes follow it
TEST(TagSize, FivePercentTooLargeIsRecovered) {
  for (uint64_t seed : {1, 2, 3}) {
    const RunResult r = runWith(test::measurementSim("table", "handheld", 30.0, seed, 0.3), 1.05);
    ASSERT_TRUE(r.final_state) << r.failure << " / " << r.end_reason;
    const double truth = 1.0 / 1.05;
    std::printf("seed %d: scale %.5f +- %.5f (truth %.5f), error %.3f %%, %.2f sigma; reinit %ld\n", int(seed),
                r.final_state->tag_scale, r.final_state->tag_scale_sigma, truth,
                100.0 * (r.final_state->tag_scale / truth - 1.0),
                (r.final_state->tag_scale - truth) / r.final_state->tag_scale_sigma, r.counters.reinitialisations);
    EXPECT_NEAR(r.final_state->tag_scale / truth, 1.0, 0.005);
    EXPECT_GT(r.final_state->tag_scale_sigma, 0.0);
    EXPECT_LT(r.final_state->tag_scale_sigma, 0.005);
  }
}

// off by default: no scale, the configured sizes as they are
TEST(TagSize, OffByDefault) {
  sim::SimSource src(test::measurementSim("table", "handheld", 5.0, 1, 0.3));
  TagEkf ekf(src.calibration(), FilterConfig{});
  EXPECT_EQ(ekf.state().tag_scale, 1.0);
  EXPECT_EQ(ekf.state().tag_scale_sigma, -1.0);
}

// where the scale's correlation is not carried (the windowed start-up and new-tag fits) or a map fixes the sizes,
// the setting is refused with the key named
TEST(TagSize, RefusedWithWindowsAndWithAMap) {
  try {
    parseFilterConfig("filter:\n  tag_size:\n    estimate: true\n  startup:\n    window_s: 1.0\n", "cfg.yaml");
    ADD_FAILURE() << "accepted with the start-up window";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("tag_size.estimate"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("cfg.yaml"), std::string::npos) << e.what();
  }
  FilterConfig c;
  c.tag_size.estimate = true;
  c.new_tags.window_s = 1.0;
  EXPECT_THROW(c.validate(), ConfigError);
  c.new_tags.window_s = 0.0;
  sim::SimSource src(test::measurementSim("table", "handheld", 5.0, 1, 0.3));
  TagEkf ekf(src.calibration(), c);
  TagMap m;
  m.reference_tag = 0;
  m.tags.push_back(TagMapEntry{});
  EXPECT_THROW(ekf.loadMap(m, MapPriorMode::Fixed), ConfigError);
}
