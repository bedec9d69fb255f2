// `tagvio run` on the in-process simulation gives the same estimates as on the EuRoC folder the same simulation
// writes: the estimator cannot tell its sources apart. Image level (render -> PNG -> detector), short run.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>

#include <unistd.h>

#include "test_paths.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/euroc_writer.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "tagvio/sim/simulator.hpp"
#include "tagvio/io/sources.hpp"

namespace fs = std::filesystem;
using namespace tagvio;
using namespace tagvio::sim;

namespace {

using tagvio::test::scenePath;
using tagvio::test::scratch;

}  // namespace

// 3 s of handheld motion over the table with radial-tangential distortion, a time shift, read noise and dropped
// frames: every stage that differs between the two paths (PNG round trip, sensor.yaml, clock shift) is exercised
TEST(SimVsFiles, InProcessSourceAndEurocFolderGiveTheSameEstimates) {
  SimConfig c;
  c.scene_path = scenePath("table");
  c.motion = "handheld";
  c.duration_s = 3.0;
  c.seed = 4;
  c.camera = SimConfig::eurocCam0Camera(true);
  c.timeshift_cam_imu_s = 0.0015;
  c.stress.read_noise_dn = 2.0;
  c.stress.dropped_fraction = 0.05;

  RunOptions opts;
  opts.progress = false;
  {
    Simulator probe(c);
    for (const auto& t : probe.tags()) opts.filter.tags.sizes[t.id] = t.size;
  }

  // in process
  SimSource live(c);
  const RunResult a = runEstimator(live, opts);

  // through the files
  const std::string dir = scratch("sim_vs_files");
  {
    Simulator sim(c);
    writeEurocDataset(sim, dir);
  }
  EurocSource files(dir);
  const RunResult b = runEstimator(files, opts);

  std::printf("sim vs files: %zu / %zu states, %ld / %ld detections, %ld / %ld accepted updates\n", a.states.size(),
              b.states.size(), a.counters.detections, b.counters.detections, a.counters.updates_accepted,
              b.counters.updates_accepted);
  // the run did something worth comparing
  ASSERT_GT(a.states.size(), 40u);
  EXPECT_GT(a.counters.updates_accepted, 60);
  EXPECT_EQ(a.counters.frames, b.counters.frames);
  EXPECT_EQ(a.counters.detections, b.counters.detections);
  EXPECT_EQ(a.counters.updates_accepted, b.counters.updates_accepted);
  EXPECT_EQ(a.counters.outliers_gated, b.counters.outliers_gated);
  EXPECT_EQ(a.reference_tag, b.reference_tag);
  ASSERT_EQ(a.states.size(), b.states.size());

  // same estimates: the folder stores every number with %.17g and lossless PNGs, so only the calibration's
  // text round trip (intrinsics, T_BS) may differ, in the last bits
  double max_dp = 0, max_dth = 0, max_dv = 0, max_dP = 0;
  for (size_t i = 0; i < a.states.size(); ++i) {
    const auto& x = a.states[i];
    const auto& y = b.states[i];
    ASSERT_EQ(x.t_ns, y.t_ns) << "state " << i;
    max_dp = std::max(max_dp, (x.T_ref_imu.p - y.T_ref_imu.p).norm());
    max_dth = std::max(max_dth, logSO3(x.T_ref_imu.R().transpose() * y.T_ref_imu.R()).norm());
    max_dv = std::max(max_dv, (x.v_ref - y.v_ref).norm());
    max_dP = std::max(max_dP, (x.P_pose - y.P_pose).cwiseAbs().maxCoeff() / x.P_pose.cwiseAbs().maxCoeff());
  }
  std::printf("sim vs files: max differences %.3g m, %.3g rad, %.3g m/s, %.3g (relative covariance)\n", max_dp, max_dth,
              max_dv, max_dP);
  EXPECT_LT(max_dp, 1e-9);
  EXPECT_LT(max_dth, 1e-9);
  EXPECT_LT(max_dv, 1e-9);
  EXPECT_LT(max_dP, 1e-6);
  // same map
  ASSERT_EQ(a.map.tags.size(), b.map.tags.size());
  for (size_t i = 0; i < a.map.tags.size(); ++i) {
    EXPECT_EQ(a.map.tags[i].id, b.map.tags[i].id);
    EXPECT_LT((a.map.tags[i].T_ref_tag.p - b.map.tags[i].T_ref_tag.p).norm(), 1e-9);
  }
  fs::remove_all(dir);
}
