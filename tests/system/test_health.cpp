// Run health: with one setting wrong in turn, the run names it (RunResult::health, warnings()) and nothing else.
// Measurement-level simulation of the table scene, handheld, 20 s, 0.1 px corners (about the renders' detector),
// the recommended defaults; the wrong family on rendered images of the aprilgrid scene.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <optional>
#include <set>
#include <string>

#include "tagvio/core/errors.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "test_paths.hpp"

using namespace tagvio;

namespace {

// the checks that failed, by name
std::set<std::string> failed(const RunResult& r) {
  std::set<std::string> f;
  for (const HealthCheck& c : r.health)
    if (!c.ok) f.insert(c.name);
  return f;
}

void print(const char* setting, const RunResult& r) {
  std::string checks;
  for (const HealthCheck& c : r.health) {
    char b[96];
    std::snprintf(b, sizeof b, "%s%s %.4g%s", checks.empty() ? "" : ", ", c.name.c_str(), c.value, c.ok ? "" : " (!)");
    checks += b;
  }
  std::printf("HEALTH | %s | %s | lag %.2f +- %.2f ms (%ld pairs) | corner scale %.3f, at the start %.3f px |\n", setting,
              checks.c_str(), 1e3 * r.time_lag.lag_s, 1e3 * r.time_lag.sigma_s, r.time_lag.pairs,
              r.counters.corner_noise_scale, r.counters.corner_noise_px);
}

// a source with another calibration handed to the estimator
class WithCalibration : public SensorSource {
 public:
  WithCalibration(SensorSource& s, Calibration c) : s_(s), c_(std::move(c)) {}
  const Calibration& calibration() const override { return c_; }
  std::optional<SensorEvent> next() override { return s_.next(); }
  std::string describe() const override { return s_.describe(); }

 private:
  SensorSource& s_;
  Calibration c_;
};

// the run with the tags' true sizes (times size_factor) and the camera-IMU rotation check on; `calib` may change
// the calibration the estimator is given
RunResult runWith(const sim::SimConfig& c, RunOptions opts, double size_factor = 1.0,
                  const std::function<void(Calibration&)>& calib = {}) {
  sim::SimSource src(c);
  for (const auto& t : sim::groundTruthTags(src.simulator())) opts.filter.tags.sizes[t.id] = size_factor * t.size;
  opts.progress = false;
  opts.check_extrinsics = true;
  Calibration k = src.calibration();
  if (calib) calib(k);
  WithCalibration with(src, k);
  return runEstimator(with, opts);
}

sim::SimConfig table() { return test::measurementSim("table", "handheld", 20.0, 3, 0.1); }

}  // namespace

TEST(Health, ARightSettingRaisesNoWarning) {
  const RunResult r = runWith(table(), RunOptions{});
  print("right settings", r);
  EXPECT_TRUE(failed(r).empty());
  EXPECT_TRUE(r.warnings().empty());
  ASSERT_TRUE(r.time_lag.valid);
  EXPECT_LT(std::abs(r.time_lag.lag_s), 0.001) << "no lag where there is none";
  ASSERT_TRUE(r.time_lag.rotation_valid);
  EXPECT_LT(r.time_lag.rotation_error_deg, 1.0) << "the rates' rotation fit agrees with the calibration";
  EXPECT_LT(r.time_lag.sigma_s, 0.004);
  // every check is in the summary, with its figure
  std::set<std::string> names;
  for (const HealthCheck& c : r.health) names.insert(c.name);
  EXPECT_EQ(names, (std::set<std::string>{"gated_fraction", "reinitialisations_per_1000_updates", "nis", "time_lag_s",
                                          "tag_size_scale", "camera_imu_rotation_deg", "imu_noise_factor"}));
  ASSERT_TRUE(r.size_scale.valid);
  EXPECT_NEAR(r.size_scale.scale, 1.0, 0.01);
  // the simulated ADIS16448's white noise, read from its samples (measured 1.017 times the calibration's)
  ASSERT_TRUE(r.imu_noise.valid);
  EXPECT_NEAR(r.imu_noise.gyro_density / 1.6968e-4, 1.0, 0.1);
  EXPECT_NEAR(r.imu_noise.accel_density / 2.0e-3, 1.0, 0.1);
}

TEST(Health, ATimeOffsetIsMeasuredAndNamed) {
  sim::SimConfig c = table();
  c.calib_error.time_offset_s = 0.020;  // the images are taken 20 ms after their stamps
  const RunResult r = runWith(c, RunOptions{});
  print("images 20 ms late", r);
  ASSERT_TRUE(r.time_lag.valid);
  EXPECT_NEAR(r.time_lag.lag_s, 0.020, 0.001);
  EXPECT_LT(std::abs(r.time_lag.lag_s - 0.020), 4.0 * r.time_lag.sigma_s + 2e-4) << "inside its sigma";
  EXPECT_EQ(failed(r), (std::set<std::string>{"time_lag_s"}));
  ASSERT_EQ(r.warnings().size(), 1u);
  EXPECT_NE(r.warnings()[0].find("timeshift_cam_imu to 0.02"), std::string::npos) << r.warnings()[0];
}

// a measured cause, and the symptoms it brings (gated updates, re-initialisations) in the summary but not printed
std::set<std::string> causes(const RunResult& r) {
  std::set<std::string> f;
  for (const HealthCheck& c : r.health)
    if (!c.ok && !c.symptom) f.insert(c.name);
  return f;
}

TEST(Health, AWrongTagSizeIsMeasuredAndNamed) {
  const RunResult r = runWith(table(), RunOptions{}, 1.1);  // configured 10 % larger than printed
  print("tag size 10 % large", r);
  ASSERT_TRUE(r.size_scale.valid);
  EXPECT_NEAR(r.size_scale.scale, 1.0 / 1.1, 0.01);
  EXPECT_EQ(causes(r), (std::set<std::string>{"tag_size_scale"}));
  ASSERT_EQ(r.warnings().size(), 1u);
  EXPECT_NE(r.warnings()[0].find("tags.default_size"), std::string::npos) << r.warnings()[0];
}

TEST(Health, AWrongCameraImuRotationIsNamed) {
  // the calibration's camera turned back onto the IMU's axes (the VI-Sensor's is about 90 deg from them)
  const RunResult r = runWith(table(), RunOptions{}, 1.0, [](Calibration& k) { k.T_imu_cam.q.setIdentity(); });
  print("identity camera-IMU rotation", r);
  EXPECT_EQ(causes(r), (std::set<std::string>{"camera_imu_rotation_deg"}));
  // the online check's prior holds it at ~20 deg; the rates' fit finds the whole error and the true rotation
  const Quat q_true = sim::SimSource(table()).calibration().T_imu_cam.q;
  const double true_deg = 2.0 * std::acos(std::min(1.0, std::abs(q_true.w()))) * 180.0 / M_PI;
  ASSERT_TRUE(r.time_lag.rotation_valid);
  std::printf("rates' rotation fit: %.2f deg from the calibration (truth %.2f), %.3f deg from the true rotation\n",
              r.time_lag.rotation_error_deg, true_deg,
              Eigen::AngleAxisd(q_true.toRotationMatrix().transpose() * r.time_lag.R_imu_cam_fit).angle() * 180.0 / M_PI);
  EXPECT_NEAR(r.time_lag.rotation_error_deg, true_deg, 1.0);
  EXPECT_LT(Eigen::AngleAxisd(q_true.toRotationMatrix().transpose() * r.time_lag.R_imu_cam_fit).angle(), 1.0 * M_PI / 180.0);
  // the rotation named; besides it only the tags the wrong rotation had the filter take out of the map
  int named = 0;
  for (const std::string& w : r.warnings()) {
    std::printf("  %s\n", w.c_str());
    if (w.find("camera-IMU rotation") != std::string::npos) {
      ++named;
      EXPECT_NE(w.find("rotation rates against the gyro's put it"), std::string::npos) << w;
    }
    else EXPECT_NE(w.find("taken out of the map"), std::string::npos) << w;
  }
  EXPECT_EQ(named, 1);
  // with the wrong rotation the views of a tag taken out never agree again: it stays out, and out of tags.yaml (it
  // once came straight back, from the very view that removed it)
  ASSERT_FALSE(r.disabled_tags.empty());
  EXPECT_EQ(r.tags_out, r.disabled_tags);
  for (int id : r.tags_out)
    for (const TagMapEntry& e : r.map.tags) EXPECT_NE(e.id, id) << "tag " << id << " is out of the map, but in tags.yaml";
}

// the IMU's noise configured 10x off in either direction: the filter's checks see nothing on this scene (the three
// large tags carry the estimate), the samples' own second differences do (measured 10.2 and 0.099 times the
// configured noise), and the warning names imu.noise_scale with the factor
TEST(Health, AWrongImuNoiseIsMeasuredAndNamed) {
  for (double f : {0.1, 10.0}) {
    RunOptions imu;
    imu.filter.imu.noise_scale = f;
    char b[64];
    std::snprintf(b, sizeof b, "IMU noise x%g", f);
    const RunResult r = runWith(table(), imu);
    print(b, r);
    EXPECT_EQ(causes(r), (std::set<std::string>{"imu_noise_factor"})) << b;
    ASSERT_EQ(r.warnings().size(), 1u) << b;
    const std::string w = r.warnings()[0];
    EXPECT_NE(w.find(f < 1 ? "noisier" : "quieter"), std::string::npos) << w;
    EXPECT_NE(w.find("imu.noise_scale to about 1"), std::string::npos) << w;  // the right scale, 1
  }
}

// the aprilgrid scene's board (Kalibr's family) run with the default tag36h11: nothing is detected, and the run
// names the family that finds the board in its first images; with the right family nothing is probed
TEST(Health, AWrongFamilyIsNamed) {
  sim::SimConfig c = test::measurementSim("aprilgrid", "handheld", 1.0, 1, 0.0);
  c.render_images = true;
  RunOptions opts;
  opts.progress = false;
  sim::SimSource src(c);
  const RunResult r = runEstimator(src, opts);
  print("family tag36h11 on an AprilGrid", r);
  EXPECT_EQ(r.counters.detections, 0);
  EXPECT_EQ(causes(r), (std::set<std::string>{"other_family_detections"}));
  ASSERT_EQ(r.warnings().size(), 1u);
  EXPECT_NE(r.warnings()[0].find("set detector.family: aprilgrid"), std::string::npos) << r.warnings()[0];
  opts.detector.family = "aprilgrid";
  sim::SimSource again(c);
  const RunResult right = runEstimator(again, opts);
  EXPECT_GT(right.counters.detections, 0);
  for (const HealthCheck& h : right.health) EXPECT_NE(h.name, "other_family_detections");
}
