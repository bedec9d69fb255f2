// Measurement-level Monte Carlo consistency target of issue 4 (ANCHORS.md section 7): fixed seeds, the exact
// chi-square band of the run count used, every quantity relative to the reference tag, no alignment.
// Target: ANEES of pose, position, orientation, velocity, each tag's pose and ANIS inside the 95 % band at >= 90 %
// of the time steps, and the time mean of each within 15 % of its dimension.
#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tagvio/consistency.hpp"
#include "tagvio/filter_config.hpp"
#include "tagvio/sim/sim_source.hpp"

using namespace tagvio;

namespace {

// N seeded runs on 2 threads, summed in run order (each run owns its simulator)
// filter settings from `config` (a YAML file under config/, empty: library defaults), sigma_px = noise_px
eval::ConsistencyAccumulator monteCarlo(const std::string& scene, int runs, double duration_s, double noise_px,
                                        const std::string& config = "") {
  std::vector<eval::ConsistencyAccumulator> per_run(runs);
  std::vector<std::string> failures(runs);
  std::atomic<int> next{0};
  auto worker = [&] {
    for (int k = next++; k < runs; k = next++) {
      sim::SimConfig c;
      c.scene_path = std::string(TAGVIO_SOURCE_DIR) + "/scenes/" + scene + ".xml";
      c.motion = "handheld";
      c.duration_s = duration_s;
      c.seed = 1 + static_cast<uint64_t>(k);
      c.render_images = false;
      c.detection_noise_px = noise_px;
      std::vector<eval::GtState> gt;
      sim::SimSource src(c, [&gt](const sim::SimEvent& e) {
        if (const auto* imu = std::get_if<sim::SimImu>(&e)) {
          eval::GtState g;
          g.t_ns = imu->truth.t_ns;
          g.T_world_imu = imu->truth.state.T_world_imu;
          g.v_world = imu->truth.state.v_world;
          g.omega_imu = imu->truth.state.omega_imu;
          gt.push_back(g);
        }
      });
      const std::vector<eval::TagPose> gt_tags = sim::groundTruthTags(src.simulator());
      RunOptions opts;
      opts.progress = false;
      if (!config.empty()) opts.filter = loadFilterConfig(std::string(TAGVIO_SOURCE_DIR) + "/config/" + config);
      // diagnosis: TAGVIO_MC_CONFIG=file.yaml runs the same scenario with that filter config
      if (const char* f = std::getenv("TAGVIO_MC_CONFIG")) opts.filter = loadFilterConfig(f);
      opts.filter.sigma_px = noise_px;
      for (const auto& t : gt_tags) opts.filter.tag_sizes[t.id] = t.size;
      const eval::RunRecord rec = eval::recordRun(src, opts);
      failures[k] = rec.failure;
      eval::accumulateRun(rec, gt, gt_tags, per_run[k]);
    }
  };
  std::thread a(worker), b(worker);
  a.join();
  b.join();
  eval::ConsistencyAccumulator acc;
  for (int k = 0; k < runs; ++k) {
    EXPECT_EQ(failures[k], "") << "run " << k;
    per_run[k].runs = 1;
    acc.merge(per_run[k]);
  }
  return acc;
}

void expectTarget(const eval::ConsistencyAccumulator& acc, int runs) {
  ASSERT_EQ(acc.runs, runs);
  const auto& s = acc.series();
  for (const char* q : {"pose", "position", "orientation", "velocity", "nis"}) ASSERT_TRUE(s.count(q)) << q;
  int tags = 0;
  for (const auto& [name, series] : s) {
    const eval::QuantityReport r = eval::summarise(name, series);
    if (name.rfind("tag", 0) == 0) ++tags;
    // the band of each step comes from that step's own count: check it is the exact band of `runs` when all ran
    if (name != "nis" && r.mean_count == runs) {
      const eval::Band b = eval::averageChi2Band(runs, series.dim);
      EXPECT_EQ(eval::aneesSeries(series).back().band.lo, b.lo);
    }
    EXPECT_GE(r.fraction_inside, 0.90) << name << ": " << r.verdict << ", " << 100 * r.fraction_above
                                       << " % of steps above the band, " << 100 * r.fraction_below << " % below";
    EXPECT_NEAR(r.time_mean_ratio, 1.0, 0.15) << name << ": time mean of ANEES " << r.time_mean << " (d " << r.dim
                                              << ")";
    EXPECT_EQ(r.invalid, 0) << name;
  }
  EXPECT_GE(tags, 1);
}

}  // namespace

// 50 runs x 30 s, as in the issue (about 10 s on 2 cores): band d=6 [5.078, 6.998], d=3 [2.360, 3.716]
TEST(MonteCarlo, MeasurementLevelTableIsConsistent) {
  constexpr int kRuns = 50;
  expectTarget(monteCarlo("table", kRuns, 30.0, 0.5), kRuns);
}

// dense, 50 runs x 30 s as in the issue (about 45 s on 2 cores), with config/vi_sensor.yaml (iterated update,
// anchor PnP attitude gate 0.02 rad, 1 s batch start-up, new tags from a 1 s multi-view fit against cloned poses
// with attitude sigma <= 0.01 rad: 18 of the 24 tags are mapped; docs/results/README.md)
TEST(MonteCarlo, MeasurementLevelDenseIsConsistent) {
  constexpr int kRuns = 50;
  expectTarget(monteCarlo("dense", kRuns, 30.0, 0.5, "vi_sensor.yaml"), kRuns);
}
