// `tagvio calibrate` on a rendered board recording of a camera that is not the VI-Sensor (640 x 400, fx 380,
// stronger radtan distortion, another camera-IMU rotation and lever arm, images 5 ms late), given no calibration at
// all (--resolution only): the bounds of a new-camera calibration, and exit 2 when the board cannot be found.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <filesystem>
#include <string>

#include <yaml-cpp/yaml.h>

#include "cli_helpers.hpp"
#include "tagvio/calibrate.hpp"
#include "tagvio/core/geometry.hpp"

using namespace tagvio;

namespace {
namespace fs = std::filesystem;

// the true camera-IMU pose: EuRoC cam0's rotation turned 8 deg about x and -6 deg about y, lever arm (3, -5, 1.2) cm
const double kT[16] = {0.029758493, -0.989573939, 0.140917887, 0.030000000,  0.996525679, 0.018400463,
                       -0.081228039, -0.050000000, 0.077788196, 0.142845517,  0.986683412, 0.012000000,
                       0.0,          0.0,          0.0,          1.0};

}  // namespace

TEST(Calibrate, ANewCameraFromARenderedBoardRecording) {
  const fs::path d = fs::temp_directory_path() / ("tagvio_calibrate_" + std::to_string(::getpid()));
  fs::remove_all(d);
  std::string T;
  for (double v : kT) {
    char b[32];
    std::snprintf(b, sizeof b, " %.9f", v);
    T += b;
  }
  const test::CliResult sim = test::runCli(
      "simulate --scene " + std::string(TAGVIO_SOURCE_DIR) +
      "/scenes/aprilgrid.xml --motion handheld --duration 30 --seed 3 --width 640 --height 400 --intrinsics 380 382 "
      "322 198 --distortion radtan --dist-coeffs -0.22 0.05 0.0008 -0.0004 --timeshift 0.005 --optics-blur 0.4 "
      "--quiet --T-imu-cam" + T + " --out " + (d / "D").string());
  ASSERT_EQ(sim.code, 0) << sim.output;
  const std::string board = std::string(TAGVIO_SOURCE_DIR) + "/config/aprilgrid_target.yaml";
  const test::CliResult r = test::runCli("calibrate " + (d / "D").string() + " --board " + board +
                                         " --resolution 640 400 --out " + (d / "C").string());
  ASSERT_EQ(r.code, 0) << r.output;
  std::printf("%s", r.output.c_str());
  for (const char* f : {"camchain-imucam.yaml", "cam0_sensor.yaml", "imu0_sensor.yaml", "residuals.csv", "residuals.png"})
    EXPECT_TRUE(fs::exists(d / "C" / f)) << f;
  const YAML::Node c = YAML::LoadFile((d / "C" / "calibration.json").string());
  EXPECT_EQ(c["model"].as<std::string>(), "radtan");
  // intrinsics within 0.2 % (measured -0.086 %, -0.090 %, -0.004 %, -0.016 %: the focal length comes out short by
  // the detector's inward corner bias, about 10 of the filter's own sigmas, which do not count it)
  const double truth[4] = {380, 382, 322, 198};
  for (int i = 0; i < 4; ++i)
    EXPECT_NEAR(c["intrinsics"][i].as<double>() / truth[i] - 1.0, 0.0, 0.002) << "intrinsic " << i;
  // camera-IMU rotation within 0.2 deg (0.018), lever arm within 5 mm (1.8, 1.6, 2.4 mm), time offset within
  // 0.5 ms (0.19 ms), from a start at the identity's fit, zero and zero
  Mat3 R_true;
  Vec3 p_true;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) R_true(i, j) = kT[4 * i + j];
    p_true(i) = kT[4 * i + 3];
  }
  const YAML::Node e = c["T_imu_cam"];
  const Quat q(e["q_wxyz"][0].as<double>(), e["q_wxyz"][1].as<double>(), e["q_wxyz"][2].as<double>(),
               e["q_wxyz"][3].as<double>());
  const double angle_deg = Eigen::AngleAxisd(R_true.transpose() * q.normalized().toRotationMatrix()).angle() * 180 / M_PI;
  EXPECT_LT(angle_deg, 0.2);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(e["p"][i].as<double>(), p_true(i), 0.005) << "axis " << i;
  EXPECT_NEAR(c["timeshift_cam_imu"]["s"].as<double>(), 0.005, 0.0005);
  EXPECT_LT(c["residual_rms_px"].as<double>(), 0.15);

  // a board description that does not match (a 2 x 2 grid): no frame shows 6 of its tags, exit 2 naming --board
  const fs::path small = d / "small.yaml";
  {
    std::ofstream f(small);
    f << "target_type: 'aprilgrid'\ntagCols: 2\ntagRows: 2\ntagSize: 0.088\ntagSpacing: 0.3\n";
  }
  const test::CliResult bad = test::runCli("calibrate " + (d / "D").string() + " --board " + small.string() +
                                           " --resolution 640 400 --out " + (d / "B").string());
  EXPECT_EQ(bad.code, 2) << bad.output;
  EXPECT_NE(bad.output.find("--board"), std::string::npos) << bad.output;
  fs::remove_all(d);
}

// Two calibrations of one camera compared: the same one gives 0; a 1 % focal length moves a ray by 1 % of its
// distance from the principal point; a 0.1 deg turn of the camera about its y axis by fx x 0.1 deg; the lever arm
// and time shift are their differences
TEST(Calibrate, TwoCalibrationsOfOneCameraComparedByWhereARayLands) {
  Calibration a;
  a.camera.model = DistortionModel::RadTan;
  a.camera.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  a.T_imu_cam = Pose(expQuat(Vec3(0.1, -0.2, 1.5)), Vec3(-0.02, -0.065, 0.01));
  const CalibrationDifference same = compareCalibrations(a, a);
  EXPECT_LT(same.ray_max_px, 1e-6);
  EXPECT_EQ(same.lever_arm_m, 0.0);
  EXPECT_LT(same.rotation_deg, 1e-6);

  Calibration f = a;
  f.camera.fx *= 1.01;
  f.camera.fy *= 1.01;
  const CalibrationDifference focal = compareCalibrations(a, f);
  // the distortion changes the factor a little: the RMS distance of the grid from the principal point is ~250 px
  EXPECT_GT(focal.ray_rms_px, 1.5);
  EXPECT_LT(focal.ray_rms_px, 3.5);

  Calibration r = a;
  r.T_imu_cam.q = a.T_imu_cam.q * expQuat(Vec3(0, 0.1 * M_PI / 180, 0));
  r.T_imu_cam.p += Vec3(0.003, 0.004, 0.0);
  r.timeshift_cam_imu = 0.002;
  const CalibrationDifference turn = compareCalibrations(a, r);
  std::printf("1 %% focal: %.3f px RMS (%.3f worst); 0.1 deg turn: %.3f px RMS (%.3f worst)\n", focal.ray_rms_px,
              focal.ray_max_px, turn.ray_rms_px, turn.ray_max_px);
  EXPECT_NEAR(turn.rotation_deg, 0.1, 1e-6);
  EXPECT_NEAR(turn.lever_arm_m, 0.005, 1e-12);
  EXPECT_NEAR(turn.timeshift_s, -0.002, 1e-12);
  // at the principal point fx x 0.1 deg = 0.80 px; the distortion stretches it towards the edges
  EXPECT_GT(turn.ray_rms_px, 0.7);
  EXPECT_LT(turn.ray_rms_px, 1.2);
}
