// Accuracy in simulation, image level: rendered frames -> AprilTag detector -> TagEkf, measured
// with the project's evaluation (toReferenceFrame + evaluate + evaluateTags, as `tagvio run` prints it).
//
// CI runs shorter sequences than the 60 s of the spec (rendering costs ~1-2 min per 60 s on this machine); set
// TAGVIO_ACCURACY_DURATION=60 to run the full-length figures with the same bounds (docs/accuracy.md).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Eigenvalues>

#include "test_paths.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/eval/evaluation.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "tagvio/sim/simulator.hpp"

using namespace tagvio;
using namespace tagvio::sim;

namespace {

using tagvio::test::scenePath;

double durationOr(double ci_default) {
  const char* e = std::getenv("TAGVIO_ACCURACY_DURATION");
  return e ? std::atof(e) : ci_default;
}

struct Outcome {
  RunResult run;
  eval::Metrics m;
  std::vector<GtState> gt_ref;
};

// one image-level run through the pipeline, evaluated like `tagvio run` does (tools/cli/run_common.cpp)
Outcome runScenario(const SimConfig& c, RunOptions opts) {
  auto gt = std::make_shared<std::vector<GtState>>();
  SimSource src(c, groundTruthRecorder(gt));
  const std::vector<TagPose> gt_tags = groundTruthTags(src.simulator());
  // printed sizes are known, as `tagvio run` takes them from the scene
  for (const auto& t : gt_tags) opts.filter.tags.sizes[t.id] = t.size;
  opts.progress = false;
  Outcome o;
  try {
    o.run = runEstimator(src, opts);
  } catch (const RuntimeFailure& e) {
    ADD_FAILURE() << "estimator failed: " << e.what();
    return o;
  }
  const TagPose* ref = nullptr;
  for (const auto& t : gt_tags)
    if (t.id == o.run.reference_tag) ref = &t;
  if (!ref) {
    ADD_FAILURE() << "no reference tag";
    return o;
  }
  o.gt_ref = eval::toReferenceFrame(*gt, ref->T);
  o.m = eval::evaluate(o.run.states, o.gt_ref);
  const std::vector<TagPose> est = eval::tagPoses(o.run.map);
  eval::evaluateTags(est, gt_tags, o.run.reference_tag, o.m);
  return o;
}

}  // namespace

// table + handheld, VI-Sensor IMU noise, rendered images with read noise; the accuracy targets of the table scene
TEST(Accuracy, TableHandheldImageLevel) {
  SimConfig c;
  c.scene_path = scenePath("table");
  c.motion = "handheld";
  c.duration_s = durationOr(20.0);
  c.seed = 1;
  c.stress.read_noise_dn = 2.0;
  const Outcome o = runScenario(c, RunOptions{});
  const auto& m = o.m;
  std::printf("table/handheld %.0f s image level: pos RMSE %.2f mm, rot RMSE %.3f deg, vel RMSE %.2f cm/s, "
              "tag distance max %.3f mm, tag rotation max %.4f deg, mean NEES pose %.2f (d=6), mean NIS %.2f, "
              "frames %ld, gated %ld, reinit %ld\n",
              c.duration_s, m.ate_pos_rmse * 1e3, m.ate_rot_rmse_deg, m.vel_rmse * 1e2, m.tag_distance_max * 1e3,
              m.tag_rotation_max_deg, m.mean_nees_pose, o.run.meanNis(), o.run.counters.frames,
              o.run.counters.outliers_gated, o.run.counters.reinitialisations);
  ASSERT_GT(m.n, 10 * c.duration_s);
  EXPECT_LE(m.ate_pos_rmse, 5e-3);
  EXPECT_LE(m.ate_rot_rmse_deg, 0.3);
  EXPECT_LE(m.vel_rmse, 0.02);
  ASSERT_GE(m.tag_pairs.size(), 3u);  // all three tags estimated
  EXPECT_LE(m.tag_distance_max, 1e-3);
  EXPECT_LE(m.tag_rotation_max_deg, 0.1);
}

// online calibration on rendered images (config/online_calibration.yaml): the calibration handed to the filter has
// fx, fy 1 % too large and the images are 5 ms late; after 30 s of handheld on the table both are recovered to
// 0.1 % and 0.2 ms, and the trajectory keeps the table's accuracy
TEST(Accuracy, TableHandheldOnlineCalibrationRecoversFocalLengthAndTimeOffset) {
  SimConfig c;
  c.scene_path = scenePath("table");
  c.motion = "handheld";
  c.duration_s = 30.0;
  c.seed = 1;
  c.calib_error.focal = 0.01;
  c.calib_error.time_offset_s = 0.005;
  RunOptions opts;
  loadRunConfig(std::string(TAGVIO_SOURCE_DIR) + "/config/online_calibration.yaml", opts);
  const Outcome o = runScenario(c, opts);
  ASSERT_TRUE(o.run.final_state);
  const FilterState& s = *o.run.final_state;
  const double fx = s.camera.fx / c.camera.fx - 1.0, fy = s.camera.fy / c.camera.fy - 1.0;
  const double dt = s.time_offset_s - c.calib_error.time_offset_s;
  std::printf("online calibration, table/handheld 30 s image level: fx %+.4f %% (sigma %.4f %%), fy %+.4f %%, "
              "time offset %+.3f ms (sigma %.3f ms); pos RMSE %.2f mm, mean NEES pose %.2f\n",
              100 * fx, 100 * s.intrinsics_sigma(0) / c.camera.fx, 100 * fy, 1e3 * dt, 1e3 * s.time_offset_sigma_s,
              o.m.ate_pos_rmse * 1e3, o.m.mean_nees_pose);
  EXPECT_LT(std::abs(fx), 0.001);
  EXPECT_LT(std::abs(fy), 0.001);
  EXPECT_LT(std::abs(dt), 0.0002);
  EXPECT_LE(o.m.ate_pos_rmse, 5e-3);
}

// room + fast with detection gaps: sparse 16 cm tags at non-ideal angles in a 4 m room, 2-3 rad/s, many frames
// without any detection. Measurement level (exact projection + corner noise) so the spec's full 60 s fits CI; the
// gaps come from occluders (10 % of frames lose one tag in view) and 5 % dropped frames, which gives ~19 % frames
// without detection (motion blur on images gives gaps of the same kind: the image-level command and its figures
// are in docs/accuracy.md).
namespace {
// the room test's scenario: measurement level, fast motion, 10 % occluded and 5 % dropped frames
SimConfig roomScenario(uint64_t seed) {
  SimConfig c;
  c.scene_path = scenePath("room");
  c.motion = "fast";
  c.duration_s = durationOr(60.0);
  c.seed = seed;
  c.render_images = false;
  c.stress.occluded_fraction = 0.1;
  c.stress.dropped_fraction = 0.05;
  return c;
}

// mean pose NEES (d = 6) of the states after t0_s
double meanPoseNeesAfter(const Outcome& o, double t0_s) {
  double sum = 0;
  int n = 0;
  for (const auto& row : o.m.rows) {
    if (row.t_ns * 1e-9 < t0_s) continue;
    sum += row.nees_pose;
    ++n;
  }
  return n ? sum / n : std::numeric_limits<double>::infinity();
}
}  // namespace

// room + fast, 60 s, occluders and dropped frames: never diverges, and after every gap >= 0.5 s the position error
// is back under 2 cm within 2 s of re-observing a well-estimated tag. The filter's corner sigma
// must match the detections: with the library default 1 px against 0.5 px corners the filter under-weighted every
// tag and recovered only 15 of 36 re-observations over seeds 1-8 (position sigma 31-40 mm after 30 s); at 0.5 px
// it recovers all 36 (docs/accuracy.md, "Corner noise is the input that matters"). TAGVIO_ROOM_SEED / TAGVIO_ROOM_CONFIG / TAGVIO_ROOM_TRACE:
// diagnosis.
static void checkRoomRecovery(SimConfig c, RunOptions opts) {
  if (const char* seed = std::getenv("TAGVIO_ROOM_SEED")) c.seed = std::stoull(seed);
  if (const char* cfg = std::getenv("TAGVIO_ROOM_CONFIG")) loadRunConfig(cfg, opts);
  const Outcome o = runScenario(c, opts);
  const RunResult& r = o.run;
  ASSERT_FALSE(r.states.empty());

  // frames without any detection
  long empty = 0;
  for (const auto& f : r.frames) empty += f.second == 0 ? 1 : 0;
  const double empty_frac = double(empty) / double(r.frames.size());

  // never diverges: finite states, pose covariance positive definite at every frame
  bool finite = true, pd = true;
  for (const auto& s : r.states) {
    finite = finite && s.T_ref_imu.p.allFinite() && s.T_ref_imu.q.coeffs().allFinite() && s.v_ref.allFinite();
    Eigen::SelfAdjointEigenSolver<Mat6> es(s.P_pose, Eigen::EigenvaluesOnly);
    pd = pd && es.eigenvalues().minCoeff() > 0.0;
  }

  // recovery: after every gap of >= 0.5 s without detections, the first frame that sees a well-estimated tag
  // (>= 20 accepted updates before the gap); the position error must be under 2 cm within 2 s of it
  std::map<int64_t, double> err;  // t -> |e_p|
  for (const auto& row : o.m.rows) err[row.t_ns] = row.e_p.norm();
  std::map<int, int> accepted_so_far;
  size_t u = 0;
  int gaps = 0, recovered = 0;
  double worst_recovery_s = 0, worst_gap_err = 0;
  int64_t last_seen = -1;
  std::vector<int> accepted_prev;  // accepted updates of the previous frame, counted once it is past
  for (const auto& [t, n] : r.frames) {
    // accepted updates up to (excluding) this frame
    for (int id : accepted_prev) ++accepted_so_far[id];
    accepted_prev.clear();
    std::vector<int> seen_now;
    while (u < r.updates.size() && r.updates[u].t_ns <= t) {
      if (r.updates[u].t_ns == t) seen_now.push_back(r.updates[u].tag_id);
      if (r.updates[u].accepted) {
        if (r.updates[u].t_ns < t) ++accepted_so_far[r.updates[u].tag_id];
        else accepted_prev.push_back(r.updates[u].tag_id);
      }
      ++u;
    }
    if (n == 0) continue;
    const bool after_gap = last_seen >= 0 && t - last_seen >= 500'000'000;
    last_seen = t;
    if (!after_gap) continue;
    bool well = false;
    for (int id : seen_now) well = well || accepted_so_far[id] >= 20;
    if (!well) continue;
    ++gaps;
    auto it = err.lower_bound(t);
    if (it != err.end()) worst_gap_err = std::max(worst_gap_err, it->second);
    for (; it != err.end() && it->first <= t + 2'000'000'000; ++it) {
      if (it->second < 0.02) {
        ++recovered;
        worst_recovery_s = std::max(worst_recovery_s, (it->first - t) * 1e-9);
        break;
      }
    }
  }
  if (std::getenv("TAGVIO_ROOM_TRACE")) {  // diagnosis: the position error every 0.5 s
    int64_t next = 0;
    const double fine_until = std::getenv("TAGVIO_ROOM_TRACE_FINE_S") ? std::atof(std::getenv("TAGVIO_ROOM_TRACE_FINE_S")) : 0.0;
    for (const auto& row : o.m.rows) {
      if (row.t_ns * 1e-9 < fine_until) {  // every frame: rotation error and sigma per axis [deg]
        std::printf("  t %6.2f s  e_th %6.2f %6.2f %6.2f  sig_th %6.2f %6.2f %6.2f deg  |e_p| %6.1f mm  |sig_p| %6.1f mm"
                    "  NEES rot %7.1f pos %7.1f\n",
                    row.t_ns * 1e-9, row.e_theta.x() * 180 / M_PI, row.e_theta.y() * 180 / M_PI,
                    row.e_theta.z() * 180 / M_PI, row.sigma_theta.x() * 180 / M_PI, row.sigma_theta.y() * 180 / M_PI,
                    row.sigma_theta.z() * 180 / M_PI, row.e_p.norm() * 1e3, row.sigma_p.norm() * 1e3, row.nees_rot,
                    row.nees_pos);
        continue;
      }
      if (row.t_ns < next) continue;
      next = row.t_ns + 500'000'000;
      std::printf("  t %6.2f s  |e_p| %7.1f mm  |e_th| %5.2f deg  NEES pose %8.1f\n", row.t_ns * 1e-9, row.e_p.norm() * 1e3,
                  row.e_theta.norm() * 180.0 / M_PI, row.nees_pose);
    }
  }
  std::printf("room/fast: mean pose NEES after 20 s %.1f (d = 6)\n", meanPoseNeesAfter(o, 20.0));
  const auto& m = o.m;
  std::printf("room/fast gaps %.0f s: %.1f %% frames without detection, %d re-observations after gaps >= 0.5 s, "
              "%d back under 2 cm within 2 s (worst %.2f s; worst error at re-observation %.1f cm); pos RMSE "
              "%.1f mm, rot RMSE %.2f deg, vel RMSE %.1f cm/s, gated %ld, reinit %ld\n",
              c.duration_s, 100 * empty_frac, gaps, recovered, worst_recovery_s, worst_gap_err * 1e2,
              m.ate_pos_rmse * 1e3, m.ate_rot_rmse_deg, m.vel_rmse * 1e2, r.counters.outliers_gated,
              r.counters.reinitialisations);
  EXPECT_GE(empty_frac, 0.15);
  EXPECT_LE(empty_frac, 0.60);  // the motion does see the tags: 40-85 % of frames have a detection
  EXPECT_TRUE(finite);
  EXPECT_TRUE(pd);
  EXPECT_GE(gaps, 2);  // the scenario really has outages followed by re-observations
  EXPECT_EQ(recovered, gaps);
}

// the spec's scenario on rendered images: 15 ms motion blur (6 sub-frames), AprilTag on the images. The blurred
// corners' calibrated rms is 0.14 px, but 1 % of them are beyond 0.8 px (max 2.2 px; `tagvio montecarlo
// calibrate-noise --scene room --motion fast --exposure 0.015 --subframes 6`): at sigma_px 0.15 / 0.3 the gate
// rejects 123 / 31 updates and the filter re-initialises 33 / 3 times; 0.5 px covers the tails (3 gated, none).
// CI runs the first 30 s (6 blurred renders per frame cost ~4 CPU-min per 30 s); TAGVIO_ACCURACY_DURATION=60 runs
// the spec's 60 s with the same bounds.
TEST(Accuracy, RoomFastBlurNeverDivergesAndRecovers) {
  SimConfig c = roomScenario(2);
  c.duration_s = durationOr(30.0);
  c.render_images = true;
  c.stress.exposure_s = 0.015;
  c.stress.blur_subframes = 6;
  RunOptions opts;
  opts.filter.setWhiteCornerNoise(0.5);
  checkRoomRecovery(c, opts);
}

// the same at measurement level (no rendering, no blur: 0.5 px Gaussian corners, the filter told so), a few seconds
TEST(Accuracy, RoomFastGapsRecoverMeasurementLevel) {
  SimConfig c = roomScenario(2);
  RunOptions opts;
  opts.filter.setWhiteCornerNoise(c.detection_noise_px);
  checkRoomRecovery(c, opts);
}

// Started from a 16 cm reference tag at ~3 m (attitude sigma ~19 deg), an EKF whose transition ignores where the
// last updates were linearised gains information along the rotation of everything about that reference from its own
// corrections and ends up far overconfident (mean pose NEES after 20 s 450 with a plain transition, 1513 with an
// iterated update, on this seed); the observability constraint of the filter's transition removes that
// (docs/filter.md, "Observability constraint").
TEST(Accuracy, RoomFastStartFromAFarReferenceDoesNotLockIn) {
  const Outcome b = runScenario(roomScenario(2), RunOptions{});
  const double nees = meanPoseNeesAfter(b, 20.0);
  std::printf("room/fast seed 2, mean pose NEES after 20 s (d = 6): %.1f; pos RMSE %.1f mm\n", nees,
              b.m.ate_pos_rmse * 1e3);
  EXPECT_LT(nees, 18.0);  // within 3 d: no lock-in
  for (const auto& s : b.run.states) ASSERT_TRUE(s.T_ref_imu.p.allFinite());
}

