// Calibration-error stress and camera profiles: the written calibration differs from the truth by exactly the
// recorded error, the draw has the Kalibr-typical spread, the true IMU reads through its scale/misalignment matrix,
// images are taken the recorded time offset after their stamps; vignetting and the named profiles.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include <opencv2/core.hpp>

#include "test_paths.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/sim/camera_profile.hpp"
#include "tagvio/sim/image_stress.hpp"
#include "tagvio/sim/imu_model.hpp"
#include "tagvio/sim/sim_spec.hpp"
#include "tagvio/sim/simulator.hpp"

using namespace tagvio;
using namespace tagvio::sim;

namespace {

SimConfig measurementConfig(uint64_t seed) {
  SimConfig c;
  c.scene_path = tagvio::test::scenePath("table");
  c.duration_s = 1.0;
  c.seed = seed;
  c.render_images = false;
  c.camera = SimConfig::eurocCam0Camera(true);
  c.calib_error_scale = 1.0;
  return c;
}

}  // namespace

TEST(CalibrationError, WrittenCalibrationDiffersFromTheTruthByTheRecordedError) {
  const SimConfig c = measurementConfig(3);
  const Simulator sim(c);
  const CalibrationError& e = sim.calibrationError();
  const Calibration& w = sim.calibration();
  // a draw, not zero
  EXPECT_NE(e.focal, 0.0);
  EXPECT_GT(e.extrinsic_rotation.norm(), 0.0);
  EXPECT_NEAR(w.camera.fx, c.camera.fx * (1 + e.focal), 1e-12);
  EXPECT_NEAR(w.camera.fy, c.camera.fy * (1 + e.focal), 1e-12);
  EXPECT_NEAR(w.camera.cx - c.camera.cx, e.principal_point_px.x(), 1e-12);
  EXPECT_NEAR(w.camera.cy - c.camera.cy, e.principal_point_px.y(), 1e-12);
  for (size_t i = 0; i < 4; ++i) EXPECT_NEAR(w.camera.coeffs[i] - c.camera.coeffs[i], e.distortion[i], 1e-15);
  const Vec3 dphi = logQuat(c.T_imu_cam.q.conjugate() * w.T_imu_cam.q);
  EXPECT_LT((dphi - e.extrinsic_rotation).norm(), 1e-12);
  EXPECT_LT((w.T_imu_cam.p - c.T_imu_cam.p - e.extrinsic_translation).norm(), 1e-15);
  // same seed: same error; another seed: another one
  EXPECT_EQ(Simulator(measurementConfig(3)).calibrationError().focal, e.focal);
  EXPECT_NE(Simulator(measurementConfig(4)).calibrationError().focal, e.focal);
}

TEST(CalibrationError, DrawsHaveTheKalibrTypicalSpread) {
  std::mt19937_64 rng(11);
  const CalibrationError s = CalibrationError::kalibrTypical();
  const int n = 4000;
  double focal = 0, rot = 0, trans = 0, dt = 0, k1 = 0, gs = 0;
  for (int i = 0; i < n; ++i) {
    const CalibrationError e = CalibrationError::draw(2.0, rng);
    focal += e.focal * e.focal;
    rot += e.extrinsic_rotation.x() * e.extrinsic_rotation.x();
    trans += e.extrinsic_translation.z() * e.extrinsic_translation.z();
    dt += e.time_offset_s * e.time_offset_s;
    k1 += e.distortion[0] * e.distortion[0];
    gs += e.gyro_scale.y() * e.gyro_scale.y();
  }
  // sample std of n = 4000 normal draws is within 5 % of sigma with probability > 0.999
  auto ratio = [&](double ss, double sigma) { return std::sqrt(ss / n) / (2.0 * sigma); };
  EXPECT_NEAR(ratio(focal, s.focal), 1.0, 0.05);
  EXPECT_NEAR(ratio(rot, s.extrinsic_rotation.x()), 1.0, 0.05);
  EXPECT_NEAR(ratio(trans, s.extrinsic_translation.z()), 1.0, 0.05);
  EXPECT_NEAR(ratio(dt, s.time_offset_s), 1.0, 0.05);
  EXPECT_NEAR(ratio(k1, s.distortion[0]), 1.0, 0.05);
  EXPECT_NEAR(ratio(gs, s.gyro_scale.y()), 1.0, 0.05);
  EXPECT_THROW(CalibrationError::draw(-1.0, rng), ConfigError);
}

TEST(CalibrationError, TrueImuReadsThroughItsScaleAndMisalignment) {
  SimConfig c = measurementConfig(5);
  c.imu_noise = false;
  c.calib_error_scale = 10.0;  // large enough to see clearly
  Simulator sim(c);
  const CalibrationError& e = sim.calibrationError();
  const Mat3 Mg = CalibrationError::imuMatrix(e.gyro_scale, e.gyro_misalignment);
  const Mat3 Ma = CalibrationError::imuMatrix(e.accel_scale, e.accel_misalignment);
  ASSERT_GT((Mg - Mat3::Identity()).norm(), 1e-3);
  int n = 0;
  while (auto ev = sim.next()) {
    const auto* s = std::get_if<SimImu>(&*ev);
    if (!s) continue;
    const ImuMeasurement ideal = exactImu(s->truth.state, c.gravity);
    EXPECT_LT((s->measured.gyro - Mg * ideal.gyro).norm(), 1e-12);
    EXPECT_LT((s->measured.accel - Ma * ideal.accel).norm(), 1e-10);
    // and the ideal IMU would read differently: the error is really there
    if ((Mg * ideal.gyro - ideal.gyro).norm() > 1e-6) ++n;
  }
  EXPECT_GT(n, 100);
}

TEST(CalibrationError, ImagesAreTakenTheTimeOffsetAfterTheirStamps) {
  SimConfig c = measurementConfig(6);
  c.calib_error.time_offset_s = 0.003;  // plus the drawn part
  Simulator sim(c);
  const double dt = sim.calibrationError().time_offset_s;
  EXPECT_NE(dt, 0.003);
  EXPECT_NEAR(dt, 0.003, 5 * CalibrationError::kalibrTypical().time_offset_s);
  int frames = 0;
  while (auto ev = sim.next()) {
    const auto* f = std::get_if<SimFrame>(&*ev);
    if (!f) continue;
    const double t = double(f->t_imu_ns - c.start_time_ns) * 1e-9 + dt;
    const Pose T = sim.trajectory().sample(t).T_world_imu;
    EXPECT_LT((T.p - f->T_world_imu.p).norm(), 1e-9);  // the offset is applied in whole ns
    const Pose at_stamp = sim.trajectory().sample(t - dt).T_world_imu;
    if ((at_stamp.p - f->T_world_imu.p).norm() > 1e-4) ++frames;  // 3 ms of motion: visibly elsewhere
  }
  EXPECT_GT(frames, 10);
}

TEST(CalibrationError, OutOfRangeErrorsAreRefused) {
  SimConfig c = measurementConfig(1);
  c.calib_error.extrinsic_translation = Vec3(0.5, 0, 0);
  EXPECT_THROW(c.validate(), ConfigError);
  c = measurementConfig(1);
  c.calib_error_scale = -1;
  EXPECT_THROW(c.validate(), ConfigError);
  EXPECT_DOUBLE_EQ(parseSimSpec("sim:measurement=1,calib_error=0.5").calib_error_scale, 0.5);
}

TEST(CameraProfile, ViSensorSetsTheImageFormationAndKeysAfterItOverride) {
  SimConfig c;
  applyCameraProfile("vi_sensor", c);
  EXPECT_EQ(c.render.supersample, 2);
  EXPECT_GT(c.render.optics_blur_px, 0.0);
  EXPECT_GT(c.stress.exposure_s, 0.0);
  EXPECT_GT(c.stress.blur_subframes, 1);
  EXPECT_GT(c.stress.read_noise_dn, 0.0);
  EXPECT_LT(c.stress.vignetting_a2 + c.stress.vignetting_a4, 0.0);
  applyCameraProfile("ideal", c);
  const SimConfig d;
  EXPECT_EQ(c.render.supersample, d.render.supersample);
  EXPECT_EQ(c.stress.exposure_s, 0.0);
  EXPECT_EQ(c.stress.read_noise_dn, 0.0);
  EXPECT_THROW(applyCameraProfile("webcam", c), ConfigError);
  const SimConfig s = parseSimSpec("sim:profile=vi_sensor,read_noise=0");
  EXPECT_EQ(s.stress.read_noise_dn, 0.0);
  EXPECT_EQ(s.render.supersample, 2);
  EXPECT_EQ(s.camera_profile, "vi_sensor");
}

TEST(ImageStress, VignettingDarkensTowardsTheCorners) {
  const cv::Mat flat(480, 752, CV_8UC1, cv::Scalar(200));
  const Vec2 centre(367.2, 248.4);
  const cv::Mat v = applyVignetting(flat, -0.3, -0.1, centre);
  EXPECT_EQ(v.at<uint8_t>(248, 367), 200);
  // the farthest corner from the centre: r = 1, factor 1 - 0.3 - 0.1
  EXPECT_NEAR(v.at<uint8_t>(0, 751), 200 * 0.6, 1.0);
  // r^2 = 1/4 halfway to that corner
  const int c = int(std::lround((centre.x() + 751) / 2)), r = int(std::lround(centre.y() / 2));
  EXPECT_NEAR(v.at<uint8_t>(r, c), 200 * (1 - 0.3 * 0.25 - 0.1 * 0.0625), 1.0);
  EXPECT_THROW(applyVignetting(flat, -1.5, 0, centre), ConfigError);
}

// A written camera that is another lens: the images (here the measurement-level corners) come from the true camera,
// the calibration the estimator gets is the written one, and the stamps follow the true time shift
TEST(CalibrationError, AWrittenCameraOfAnotherModelIsWrittenWhileTheTrueOneProjects) {
  SimConfig c = measurementConfig(7);
  c.calib_error_scale = 0.0;
  c.detection_noise_px = 0.0;
  c.camera.model = DistortionModel::Equidistant;
  c.camera.coeffs = {-0.0089, 0.0372, -0.0434, 0.0208};
  c.timeshift_cam_imu_s = 0.002;
  c.written_cam0 = CameraCalibration{SimConfig::eurocCam0Camera(true), SimConfig::eurocCam0Extrinsics(), 0.0};
  c.T_imu_cam.p += Vec3(0.005, -0.004, 0.007);
  Simulator sim(c);
  const Calibration& w = sim.calibration();
  EXPECT_EQ(w.camera.model, DistortionModel::RadTan);
  EXPECT_EQ(w.camera.coeffs, SimConfig::eurocCam0Camera(true).coeffs);
  EXPECT_LT((w.T_imu_cam.p - SimConfig::eurocCam0Extrinsics().p).norm(), 1e-15);
  EXPECT_EQ(w.timeshift_cam_imu, 0.0);
  int corners = 0;
  double worst_true = 0, mean_written = 0;
  while (auto ev = sim.next()) {
    const auto* f = std::get_if<SimFrame>(&*ev);
    if (!f || !f->detections) continue;
    EXPECT_EQ(f->t_imu_ns - f->t_cam_ns, 2000000);  // stamped on the true camera clock
    const Pose T_cam_world = f->T_world_cam.inverse();
    EXPECT_LT((f->T_world_cam.p - (f->T_world_imu * c.T_imu_cam).p).norm(), 1e-12);
    for (const TagDetection& d : *f->detections)
      for (int k = 0; k < 4; ++k) {
        const TagInfo* tag = nullptr;
        for (const TagInfo& t : sim.tags()) tag = t.id == d.id ? &t : tag;
        ASSERT_NE(tag, nullptr);
        const Vec3 p_cam = T_cam_world * tag->corner(k);
        worst_true = std::max(worst_true, (c.camera.project(p_cam) - d.corners_px[k]).norm());
        mean_written += (w.camera.project(p_cam) - d.corners_px[k]).norm();
        ++corners;
      }
  }
  ASSERT_GT(corners, 40);
  EXPECT_LT(worst_true, 1e-6);                     // the true lens made the corners
  EXPECT_GT(mean_written / corners, 0.2);  // and the written one is another lens (measured 0.44 px mean)
  c.written_cam0->camera.width = 640;
  EXPECT_THROW(c.validate(), ConfigError);
}
