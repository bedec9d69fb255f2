// tagvio calibrate: a board recording in, a camera + IMU calibration out (tagvio/calibrate.hpp).
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>

#include "commands.hpp"
#include "run_common.hpp"
#include "tagvio/calibrate.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/io/calibration_io.hpp"
#include "tagvio/io/sources.hpp"

namespace tagvio::cli {
namespace {
namespace fs = std::filesystem;

struct CalibrateArgs {
  std::string input, board, out, config, imu_calib, model = "auto";
  std::vector<int> resolution;
  bool force = false;
  BagTopics topics;
};

int runCalibrate(const CalibrateArgs& a) {
  if (fs::exists(a.out) && !fs::is_empty(a.out) && !a.force)
    throw ConfigError("--out " + a.out + " is not empty (use --force to replace its files)");
  CalibrateOptions o;
  o.board = readAprilGridTarget(a.board).board();
  o.model = a.model;
  if (!a.config.empty()) loadRunConfig(a.config, o.run);
  o.log = [](const std::string& s) { std::cout << "tagvio calibrate: " << s << std::endl; };
  // a recording without a camera calibration: the image size (and the IMU noise) from the command line
  SourceOptions so;
  if (!a.resolution.empty()) {
    if (a.resolution.size() != 2 || a.resolution[0] <= 0 || a.resolution[1] <= 0)
      throw ConfigError("--resolution: expected two positive integers W H");
    Calibration c;
    c.camera.width = a.resolution[0];
    c.camera.height = a.resolution[1];
    if (!a.imu_calib.empty()) c.imu = readKalibrImuYaml(a.imu_calib);
    so.calibration = c;
  } else if (!a.imu_calib.empty()) {
    throw ConfigError("--imu goes with --resolution (a recording without a camera calibration)");
  }
  so.max_cameras = 1;
  OpenedSource src = openSource(a.input, so, a.topics);
  CalibrationReport rep;
  try {
    rep = calibrateRig(*src.source, o);
  } catch (const CalibrationUndetermined& e) {
    std::cerr << "tagvio calibrate: the recording cannot determine the calibration: " << e.what() << "\n";
    return 2;
  }
  if (a.resolution.empty()) {
    // the recording came with a calibration: how far the new one is from it
    const Calibration& own = src.source->calibration();
    rep.against_recording = compareCalibrations(rep.calib, own);
    const CalibrationDifference& d = *rep.against_recording;
    std::printf("against the recording's own calibration (%s): one ray lands %.2f px apart RMS (%.2f px at worst) over "
                "the image; camera-IMU lever arm %.1f mm and rotation %.3f deg apart; time shift %+.2f ms\n",
                toString(own.camera.model).c_str(), d.ray_rms_px, d.ray_max_px, d.lever_arm_m * 1e3, d.rotation_deg,
                d.timeshift_s * 1e3);
  }
  writeCalibrationReport(rep, a.out);
  const CameraModel& c = rep.calib.camera;
  const auto& s = rep.intrinsics_sigma;
  std::printf("camera %s %dx%d: fx %.3f +- %.3f, fy %.3f +- %.3f, cx %.3f +- %.3f, cy %.3f +- %.3f; distortion",
              toString(c.model).c_str(), c.width, c.height, c.fx, s.size() > 0 ? s(0) : 0.0, c.fy,
              s.size() > 1 ? s(1) : 0.0, c.cx, s.size() > 2 ? s(2) : 0.0, c.cy, s.size() > 3 ? s(3) : 0.0);
  for (size_t i = 0; i < c.coeffs.size(); ++i)
    std::printf(" %.5f +- %.5f", c.coeffs[i], s.size() > long(4 + i) ? s(long(4 + i)) : 0.0);
  const Pose& T = rep.calib.T_imu_cam;
  const Eigen::Quaterniond q = T.q;
  std::printf("\nT_imu_cam: p [%.4f %.4f %.4f] +- [%.4f %.4f %.4f] m, q_wxyz [%.5f %.5f %.5f %.5f] +- [%.3f %.3f %.3f] deg\n",
              T.p.x(), T.p.y(), T.p.z(), std::sqrt(rep.extrinsics_cov(0, 0)), std::sqrt(rep.extrinsics_cov(1, 1)),
              std::sqrt(rep.extrinsics_cov(2, 2)), q.w(), q.x(), q.y(), q.z(),
              180 / M_PI * std::sqrt(rep.extrinsics_cov(3, 3)), 180 / M_PI * std::sqrt(rep.extrinsics_cov(4, 4)),
              180 / M_PI * std::sqrt(rep.extrinsics_cov(5, 5)));
  std::printf("timeshift_cam_imu %.5f +- %.5f s\n", rep.calib.timeshift_cam_imu, rep.timeshift_sigma_s);
  double ss = 0;
  long n = 0;
  for (const auto& f : rep.residuals)
    for (const Vec2& r : f.residuals_px) ss += r.squaredNorm(), n += 2;
  std::printf("board reprojection RMS %.3f px over %zu frames; outputs in %s (camchain-imucam.yaml, cam0_sensor.yaml, "
              "imu0_sensor.yaml, calibration.json, residuals.csv, residuals.png)\n",
              n ? std::sqrt(ss / double(n)) : 0.0, rep.residuals.size(), a.out.c_str());
  return 0;
}

}  // namespace

void addCalibrateCommand(CLI::App& app, Action& action) {
  auto a = std::make_shared<CalibrateArgs>();
  auto* sub = app.add_subcommand(
      "calibrate",
      "Camera + IMU calibration from a recording of a Kalibr AprilGrid, with no camera calibration to start from: "
      "intrinsics (pinhole-radtan or pinhole-equidistant), the camera-IMU rotation and time offset from vision vs gyro "
      "rates, then the filter over the whole recording with intrinsics, camera-IMU pose and time offset in its state. "
      "Writes a Kalibr camchain-imucam.yaml, EuRoC cam0_sensor.yaml and imu0_sensor.yaml, calibration.json with the "
      "sigmas, residuals.csv and residuals.png. Exit code 2 when the recording cannot determine the calibration.");
  sub->add_option("input", a->input, "an EuRoC folder, a corner-CSV folder or a ROS bag of the board")->required();
  sub->add_option("--board", a->board, "Kalibr AprilGrid target.yaml (tagRows, tagCols, tagSize, tagSpacing)")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--out", a->out, "output folder")->required();
  sub->add_flag("--force", a->force, "replace the files of a non-empty --out");
  sub->add_option("--model", a->model,
                  "camera model: radtan, equidistant, or auto (equidistant only when its fit is clearly better)")
      ->capture_default_str();
  sub->add_option("--resolution", a->resolution, "W H: the image size, for a recording without cam0 sensor.yaml")
      ->expected(2);
  sub->add_option("--imu", a->imu_calib, "Kalibr imu.yaml (noise densities), with --resolution");
  sub->add_option("--config", a->config, "YAML config: its detector and filter settings");
  sub->add_option("--image-topic", a->topics.image, "ROS bag: the image topic")->capture_default_str();
  sub->add_option("--imu-topic", a->topics.imu, "ROS bag: the IMU topic")->capture_default_str();
  sub->callback([a, &action] { action = [a] { return runCalibrate(*a); }; });
}

}  // namespace tagvio::cli
