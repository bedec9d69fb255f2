// The filter against per-frame PnP on the same frames (what users do without an IMU).
// In-process measurement-level simulation (no rendering): table scene, handheld motion, 25 s, VI-Sensor IMU noise,
// 0.5 px corner noise. The baseline PnP uses the TRUE tag map of the scene (all corners of every detected tag in one
// PnP, pnp_baseline.hpp), which makes it as strong as a per-frame baseline gets; the filter starts with the map
// unknown.
#include <gtest/gtest.h>

#include <cstdio>
#include <map>
#include <memory>
#include <vector>

#include "tagvio/eval/evaluation.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/eval/pnp_baseline.hpp"
#include "tagvio/sim/sim_source.hpp"

namespace tagvio {
namespace {

struct BaselineRun {
  RunResult run;
  std::vector<RecordedFrame> frames;
  std::vector<GtState> gt_ref;
  std::map<int, Pose> T_ref_tag;   // true map in the filter's ref frame
  PnpBaselineOptions pnp_opts;
  Calibration calib;
};

BaselineRun runTableHandheld() {
  sim::SimConfig cfg;
  cfg.scene_path = std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml";
  cfg.motion = "handheld";
  cfg.duration_s = 25.0;
  cfg.seed = 1;
  cfg.render_images = false;
  cfg.detection_noise_px = 0.5;
  auto gt = std::make_shared<std::vector<GtState>>();
  sim::SimSource src(cfg, sim::groundTruthRecorder(gt));
  BaselineRun b;
  b.calib = src.calibration();
  RunOptions opts;
  loadRunConfig(std::string(TAGVIO_SOURCE_DIR) + "/config/vi_sensor.yaml", opts);
  opts.progress = false;
  opts.filter.setWhiteCornerNoise(cfg.detection_noise_px);  // the simulated corner noise is known
  // printed tag sizes are known, as in `tagvio run` on a simulated scene
  for (const auto& t : src.simulator().tags()) opts.filter.tags.sizes[t.id] = t.size;
  RecordingSource rec(src);
  b.run = runEstimator(rec, opts);
  b.frames = rec.frames();
  // true map and ground truth in the filter's ref frame (the reference tag's true pose)
  const sim::TagInfo* ref = nullptr;
  for (const auto& t : src.simulator().tags())
    if (t.id == b.run.reference_tag) ref = &t;
  if (!ref) throw std::runtime_error("reference tag not in the scene");
  for (const auto& t : src.simulator().tags()) b.T_ref_tag[t.id] = ref->T_world_tag.inverse() * t.T_world_tag;
  b.gt_ref = eval::toReferenceFrame(*gt, ref->T_world_tag);
  b.pnp_opts.sigma_px = cfg.detection_noise_px;
  b.pnp_opts.tag_sizes = opts.filter.tags.sizes;
  return b;
}

class PnpBaseline : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { run_ = std::make_unique<BaselineRun>(runTableHandheld()); }
  static void TearDownTestSuite() { run_.reset(); }
  static std::unique_ptr<BaselineRun> run_;
};
std::unique_ptr<BaselineRun> PnpBaseline::run_;

void print(const char* name, const PnpComparison& c) {
  std::printf("[ pnp baseline %s ] %d frames: position RMSE PnP %.2f mm, filter %.2f mm (ratio %.3f); rotation RMSE PnP "
              "%.3f deg, filter %.3f deg; velocity RMSE PnP central differences %.2f cm/s (%d), filter %.2f cm/s "
              "(ratio %.1f)\n",
              name, c.n_pnp, c.pnp_pos_rmse * 1e3, c.filter_pos_rmse * 1e3, c.posRatio(), c.pnp_rot_rmse_deg,
              c.filter_rot_rmse_deg, c.pnp_fd_vel_rmse * 1e2, c.n_fd, c.filter_vel_rmse * 1e2, c.velRatio());
}

// the filter (map unknown) beats per-frame PnP with the true map: position RMSE at most half, velocity RMSE at least
// 5x lower than central finite differences of the PnP positions. Whole run from the filter's start-up.
TEST_F(PnpBaseline, FilterBeatsAllCornersPnp) {
  const BaselineRun& b = *run_;
  ASSERT_TRUE(b.run.failure.empty());
  PnpBaselineOptions o = b.pnp_opts;
  o.mode = PnpBaselineMode::AllCorners;
  const auto pnp = pnpBaselineTrajectory(b.frames, b.T_ref_tag, b.calib, o);
  // the same frames: from the filter's first estimate on
  ASSERT_FALSE(b.run.states.empty());
  const PnpComparison c = comparePnpWithFilter(pnp, b.run.states, b.gt_ref, b.run.states.front().t_ns);
  print("all corners", c);
  EXPECT_GT(c.n_pnp, 400);  // 25 s at 20 Hz = 500 frames, less the start-up window
  EXPECT_GT(c.n_fd, 350);
  EXPECT_EQ(c.n_filter, c.n_pnp);
  EXPECT_LE(c.filter_pos_rmse, 0.5 * c.pnp_pos_rmse);
  EXPECT_LE(5.0 * c.filter_vel_rmse, c.pnp_fd_vel_rmse);
}

// the weaker per-tag variant (each tag's IPPE pose composed with its true pose, averaged) is worse than all-corners
TEST_F(PnpBaseline, PerTagMeanIsTheWeakerBaseline) {
  const BaselineRun& b = *run_;
  PnpBaselineOptions o = b.pnp_opts;
  o.mode = PnpBaselineMode::AllCorners;
  const int64_t t0 = b.run.states.front().t_ns;
  const auto c_all =
      comparePnpWithFilter(pnpBaselineTrajectory(b.frames, b.T_ref_tag, b.calib, o), b.run.states, b.gt_ref, t0);
  o.mode = PnpBaselineMode::PerTagMean;
  const auto c_tag =
      comparePnpWithFilter(pnpBaselineTrajectory(b.frames, b.T_ref_tag, b.calib, o), b.run.states, b.gt_ref, t0);
  print("per-tag mean", c_tag);
  EXPECT_GT(c_tag.pnp_pos_rmse, c_all.pnp_pos_rmse);
  EXPECT_LE(c_tag.filter_pos_rmse, 0.5 * c_tag.pnp_pos_rmse);
}

// the baseline itself: on noise-free corners of the true map, PnP recovers the true IMU pose
TEST_F(PnpBaseline, ExactOnNoiseFreeCorners) {
  const BaselineRun& b = *run_;
  sim::SimConfig cfg;
  cfg.scene_path = std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml";
  cfg.duration_s = 5.0;
  cfg.render_images = false;
  sim::Simulator simu(cfg);
  const sim::TagInfo* ref = nullptr;
  for (const auto& t : simu.tags())
    if (t.id == b.run.reference_tag) ref = &t;
  ASSERT_NE(ref, nullptr);
  int checked = 0;
  for (int k = 0; k < 50; ++k) {
    const Pose T_world_imu = simu.trajectory().sample(0.1 * k).T_world_imu;
    RecordedFrame f;
    f.detections = simu.projectTags(T_world_imu);
    if (f.detections.empty()) continue;
    const auto p = pnpImuPose(f, b.T_ref_tag, b.calib, b.pnp_opts);
    ASSERT_TRUE(p.has_value());
    const Pose T_ref_imu = ref->T_world_tag.inverse() * T_world_imu;
    EXPECT_LT((p->T_ref_imu.p - T_ref_imu.p).norm(), 1e-6);
    EXPECT_LT(logQuat(p->T_ref_imu.q.conjugate() * T_ref_imu.q).norm(), 1e-6);
    ++checked;
  }
  EXPECT_GT(checked, 20);
}

}  // namespace
}  // namespace tagvio
