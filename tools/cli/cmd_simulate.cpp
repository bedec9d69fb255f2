// tagvio simulate: render a scene along a motion and write an EuRoC/ASL folder (see sim/euroc_writer.hpp).
#include <functional>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "commands.hpp"
#include "run_common.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/progress.hpp"
#include "tagvio/io/calibration_io.hpp"
#include "tagvio/sim/bag_writer.hpp"
#include "tagvio/sim/camera_profile.hpp"
#include "tagvio/sim/euroc_writer.hpp"
#include "tagvio/sim/simulator.hpp"

namespace tagvio::cli {
namespace {

struct SimulateArgs {
  sim::SimConfig cfg;
  std::string out;
  bool force = false;
  bool quiet = false;
  int png_compression = 3;
  int png_threads = 1;
  // camera overrides
  double fovy_deg = 0;                // 0: keep EuRoC intrinsics
  std::vector<double> intrinsics;     // fx fy cx cy
  std::string distortion = "none";
  std::vector<double> dist_coeffs;
  int width = 752, height = 480;
  std::vector<double> T_imu_cam;      // 16 values row-major
  bool no_imu_noise = false;
  bool bag = false;
  bool stereo = false;
  std::string camera_profile = "ideal";
  std::vector<double> vignetting;     // a2 a4
  std::vector<double> gyro_bias, accel_bias;  // x y z
  std::string true_camera;            // Kalibr camchain: cam0 rendered with it, the camera options written
};

int runSimulate(SimulateArgs& a) {
  sim::SimConfig& c = a.cfg;
  // camera: EuRoC cam0 by default; fovy or explicit intrinsics replace the pinhole numbers
  const DistortionModel dm = parseDistortionModel(a.distortion);
  if (a.fovy_deg > 0 && !a.intrinsics.empty()) throw ConfigError("--fovy and --intrinsics are exclusive");
  if (a.fovy_deg > 0) {
    c.camera = sim::SimConfig::pinholeFromFovy(a.width, a.height, a.fovy_deg);
  } else {
    c.camera = sim::SimConfig::eurocCam0Camera(false);
    c.camera.width = a.width;
    c.camera.height = a.height;
    if (!a.intrinsics.empty()) {
      if (a.intrinsics.size() != 4) throw ConfigError("--intrinsics needs 4 values: fx fy cx cy [px]");
      c.camera.fx = a.intrinsics[0];
      c.camera.fy = a.intrinsics[1];
      c.camera.cx = a.intrinsics[2];
      c.camera.cy = a.intrinsics[3];
    }
  }
  c.camera.model = dm;
  if (dm == DistortionModel::None) {
    if (!a.dist_coeffs.empty()) throw ConfigError("--dist-coeffs given with --distortion none");
    c.camera.coeffs.clear();
  } else if (!a.dist_coeffs.empty()) {
    if (a.dist_coeffs.size() != 4) throw ConfigError("--dist-coeffs needs 4 values");
    c.camera.coeffs = a.dist_coeffs;
  } else if (dm == DistortionModel::RadTan) {
    c.camera.coeffs = sim::SimConfig::eurocCam0Camera(true).coeffs;
  } else {
    throw ConfigError("--distortion " + a.distortion + " needs --dist-coeffs");
  }
  if (!a.T_imu_cam.empty()) {
    if (a.T_imu_cam.size() != 16) throw ConfigError("--T-imu-cam needs 16 values (row-major 4x4)");
    Eigen::Matrix4d T;
    for (int i = 0; i < 16; ++i) T(i / 4, i % 4) = a.T_imu_cam[size_t(i)];
    const Mat3 R = T.topLeftCorner<3, 3>();
    if ((R.transpose() * R - Mat3::Identity()).norm() > 1e-6 || std::abs(R.determinant() - 1.0) > 1e-6)
      throw ConfigError("--T-imu-cam: the rotation block is not a rotation");
    c.T_imu_cam = Pose::fromMatrix(T);
  }
  c.imu_noise = !a.no_imu_noise;
  if (!a.gyro_bias.empty()) c.initial_gyro_bias = Vec3(a.gyro_bias[0], a.gyro_bias[1], a.gyro_bias[2]);
  if (!a.accel_bias.empty()) c.initial_accel_bias = Vec3(a.accel_bias[0], a.accel_bias[1], a.accel_bias[2]);
  if (!a.true_camera.empty()) {
    // the camera options are what the calibration says; the images come from this camera
    if (a.stereo) throw ConfigError("--true-camera is for cam0 alone, not with --stereo");
    const Calibration t = readKalibrCamchain(a.true_camera);
    if (t.camera.width != c.camera.width || t.camera.height != c.camera.height)
      throw InputError(a.true_camera, 0, "cam0 is " + std::to_string(t.camera.width) + "x" +
                                             std::to_string(t.camera.height) + ", the written camera " +
                                             std::to_string(c.camera.width) + "x" + std::to_string(c.camera.height));
    c.written_cam0 = CameraCalibration{c.camera, c.T_imu_cam, c.timeshift_cam_imu_s};
    c.camera = t.camera;
    c.T_imu_cam = t.T_imu_cam;
    c.timeshift_cam_imu_s = t.timeshift_cam_imu;
  }
  if (a.stereo) {
    if (c.camera.width != 752 || c.camera.height != 480 || a.fovy_deg > 0 || !a.intrinsics.empty())
      throw ConfigError("--stereo adds EuRoC's cam1 (752x480): give it with EuRoC's cam0 (no --fovy, --intrinsics, "
                        "--width or --height)");
    c.addEurocCam1();
  }

  // build, then stream events into the writer with a progress bar on a terminal
  sim::Simulator simulator(c);
  sim::EurocWriterOptions wopts;
  wopts.overwrite = a.force;
  wopts.png_compression = a.png_compression;
  wopts.png_threads = a.png_threads;
  // the bar counts frames (the expensive events), dropped ones included
  ProgressBar bar(simulator.numFrames(), "simulate frames", a.quiet ? 0 : -1);
  sim::EurocWriter writer(a.out, simulator, wopts);
  std::optional<sim::BagWriter> bag;
  if (a.bag) bag.emplace(a.out + "/data.bag", a.force);
  int64_t frames = 0;
  while (auto e = simulator.next()) {
    writer.write(*e);
    if (bag) bag->write(*e);
    if (std::holds_alternative<sim::SimFrame>(*e)) bar.update(++frames);
  }
  writer.finish();
  if (bag) bag->finish();
  const sim::EurocWriteSummary& sum = writer.summary();
  bar.finish();
  if (!a.quiet)
    std::cerr << "tagvio simulate: " << simulator.describe() << ": " << sum.frames_written << " images ("
              << sum.frames_dropped << " dropped, " << sum.frames_occluded << " occluded), " << sum.imu_rows
              << " IMU rows -> " << a.out << "/mav0" << (a.bag ? " and " + a.out + "/data.bag" : std::string()) << "\n";
  return 0;
}

}  // namespace

void addSimulateCommand(CLI::App& app, Action& action) {
  auto args = std::make_shared<SimulateArgs>();
  sim::SimConfig& c = args->cfg;
  auto* sub = app.add_subcommand(
      "simulate",
      "Simulate a MuJoCo AprilTag scene seen by a VI-Sensor-like rig (cam0 752x480 @ 20 Hz, ADIS16448 IMU @ 200 Hz) "
      "and write an EuRoC/ASL folder DIR/mav0 with images, IMU, calibration, ground truth and metadata.");
  sub->footer(
      "Output: mav0/cam0/{data.csv,data/<ns>.png,sensor.yaml,groundtruth.csv} (and mav0/cam1/ with --stereo), "
      "mav0/imu0/{data.csv,sensor.yaml},\n"
      "mav0/state_groundtruth_estimate0/{data.csv,body_rates.csv}, mav0/tags_groundtruth/data.csv, "
      "mav0/sim_metadata.yaml.\nWritten as DIR/mav0.partial and renamed to DIR/mav0 when complete (an interrupted or "
      "failed simulation leaves mav0.partial).\nSame arguments -> byte-identical files.");

  // scene and motion
  sub->add_option("--scene", c.scene_path, "MJCF scene file")->check(CLI::ExistingFile)->capture_default_str();
  sub->add_option("--motion", c.motion, "motion preset: handheld | fast | orbit")->capture_default_str();
  sub->add_option("--tum", c.tum_path, "TUM waypoint file (t x y z qx qy qz qw; s, m) instead of --motion")
      ->check(CLI::ExistingFile);
  sub->add_option("--duration", c.duration_s, "simulated time [s] (with --tum, <= 0 = the whole file)")
      ->capture_default_str();
  sub->add_option("--seed", c.seed, "master seed of every noise stream")->capture_default_str();
  sub->add_option("--out", args->out, "output folder DIR (DIR/mav0 is created)")->required();
  sub->add_flag("--force", args->force, "replace an existing DIR/mav0 (and DIR/mav0.partial)");
  sub->add_flag("--quiet", args->quiet, "no progress bar and no summary");
  sub->add_flag("--bag", args->bag,
                "also write the images and IMU as a ROS 1 bag, DIR/data.bag (/cam0/image_raw mono8, /imu0; "
                "`tagvio run DIR/data.bag` takes the calibration and ground truth from DIR/mav0)");
  sub->add_flag("--stereo", args->stereo,
                "a stereo rig: EuRoC's cam1 beside cam0 (its intrinsics, distorted when cam0 is, and its T_BS), "
                "rendered at cam0's instants into mav0/cam1");
  sub->add_option("--start-ns", c.start_time_ns, "IMU-clock time of the first sample [ns]")->capture_default_str();
  sub->add_option("--png-compression", args->png_compression, "PNG zlib level [0..9]")
      ->check(CLI::Range(0, 9))->capture_default_str();
  sub->add_option("--png-threads", args->png_threads, "background PNG encoding threads (0: inline)")
      ->check(CLI::Range(0, 16))->capture_default_str();

  // camera
  auto* g_cam = sub->add_option_group("camera", "camera (default: EuRoC cam0 intrinsics, no distortion)");
  g_cam->add_option("--camera-profile", args->camera_profile,
                    "image formation: ideal (one sharp noise-free render) | vi_sensor (the real VI-Sensor: pixel "
                    "footprint, optics and motion blur, noise, vignetting, dark level; docs/architecture.md). "
                    "Render and stress options given explicitly override the profile's values")
      ->check(CLI::IsMember(sim::cameraProfileNames()))
      ->capture_default_str();
  g_cam->add_option("--width", args->width, "image width [px]")->check(CLI::PositiveNumber)->capture_default_str();
  g_cam->add_option("--height", args->height, "image height [px]")->check(CLI::PositiveNumber)->capture_default_str();
  g_cam->add_option("--fovy", args->fovy_deg, "vertical field of view [deg]: pinhole fx = fy = (H/2)/tan(fovy/2), "
                                              "centred principal point (replaces the EuRoC intrinsics)")
      ->check(CLI::Range(1.0, 179.0));
  g_cam->add_option("--intrinsics", args->intrinsics, "fx fy cx cy [px] (OpenCV pixel centres)")->expected(4);
  g_cam->add_option("--distortion", args->distortion, "none | radtan | equidistant (radtan default: EuRoC cam0 coefficients)")
      ->capture_default_str();
  g_cam->add_option("--dist-coeffs", args->dist_coeffs, "4 distortion coefficients (radtan: k1 k2 p1 p2)")->expected(4);
  g_cam->add_option("--camera-rate", c.camera_rate_hz, "frame rate [Hz]")->check(CLI::PositiveNumber)->capture_default_str();
  g_cam->add_option("--T-imu-cam", args->T_imu_cam, "camera pose in the IMU frame, 16 values row-major [m] "
                                                    "(default: EuRoC cam0 T_BS)")->expected(16);
  g_cam->add_option("--timeshift", c.timeshift_cam_imu_s, "timeshift_cam_imu [s]: t_imu = t_cam + shift")
      ->capture_default_str();
  g_cam->add_option("--true-camera", args->true_camera,
                    "render with cam0 of this Kalibr camchain-imucam.yaml (intrinsics, distortion, T_cam_imu, "
                    "timeshift) and write the calibration the other camera options give: a calibration that is "
                    "another lens model, e.g. a recording's own against the one `tagvio calibrate` measures of it "
                    "(recorded in sim_metadata.yaml, written_camera)")
      ->check(CLI::ExistingFile);
  g_cam->add_option("--supersample", c.render.supersample, "render supersampling factor: S times larger, pixel footprint and optics blur applied there [1]")
      ->check(CLI::Range(1, 8))->capture_default_str();
  g_cam->add_option("--msaa", c.render.msaa_samples, "MSAA samples of the offscreen buffer")
      ->check(CLI::Range(0, 16))->capture_default_str();
  g_cam->add_option("--optics-blur", c.render.optics_blur_px,
                    "Gaussian optics blur sigma [px] (0.4 matches the real VI-Sensor's edge width)")
      ->check(CLI::Range(0.0, 5.0))
      ->capture_default_str();

  // imu
  auto* g_imu = sub->add_option_group("imu", "IMU (defaults: ADIS16448, Kalibr continuous-time densities)");
  g_imu->add_option("--imu-rate", c.imu.rate_hz, "IMU rate [Hz]")->check(CLI::PositiveNumber)->capture_default_str();
  g_imu->add_option("--gyro-noise", c.imu.gyro_noise, "gyro white noise density [rad/s/sqrt(Hz)]")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_imu->add_option("--gyro-walk", c.imu.gyro_walk, "gyro bias random walk [rad/s^2/sqrt(Hz)]")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_imu->add_option("--accel-noise", c.imu.accel_noise, "accel white noise density [m/s^2/sqrt(Hz)]")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_imu->add_option("--accel-walk", c.imu.accel_walk, "accel bias random walk [m/s^3/sqrt(Hz)]")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_imu->add_option("--gyro-bias", args->gyro_bias, "fixed initial gyro bias x y z [rad/s] (the sigma's draw adds to it)")
      ->expected(3);
  g_imu->add_option("--accel-bias", args->accel_bias, "fixed initial accel bias x y z [m/s^2]")->expected(3);
  g_imu->add_option("--gyro-bias-sigma", c.initial_gyro_bias_sigma, "initial gyro bias std dev per axis [rad/s]")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_imu->add_option("--accel-bias-sigma", c.initial_accel_bias_sigma, "initial accel bias std dev per axis [m/s^2]")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_imu->add_option("--gravity", c.gravity, "gravity magnitude [m/s^2]")->check(CLI::PositiveNumber)->capture_default_str();
  g_imu->add_flag("--no-imu-noise", args->no_imu_noise, "exact IMU readings (no white noise, no bias)");

  // image stress
  auto* g_st = sub->add_option_group("stress", "image stress (all off by default)");
  g_st->add_option("--exposure", c.stress.exposure_s, "exposure time [s] (<= 1/camera rate); blur needs --blur-subframes > 1")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_st->add_option("--blur-subframes", c.stress.blur_subframes, "renders averaged over the exposure [1]")
      ->check(CLI::Range(1, 256))->capture_default_str();
  g_st->add_option("--read-noise", c.stress.read_noise_dn, "Gaussian read noise std dev [DN]")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_st->add_option("--shot-gain", c.stress.shot_noise_gain, "shot noise gain: variance = gain * signal [DN]")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_st->add_option("--exposure-scale", c.stress.exposure_scale, "exposure x gain multiplier [1]")
      ->check(CLI::PositiveNumber)->capture_default_str();
  g_st->add_option("--exposure-jitter", c.stress.exposure_jitter, "per-frame log-normal exposure change std dev [log units]")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  g_st->add_option("--occluded-fraction", c.stress.occluded_fraction, "fraction of frames with an occluder [0..1]")
      ->check(CLI::Range(0.0, 1.0))->capture_default_str();
  g_st->add_option("--dropped-fraction", c.stress.dropped_fraction, "fraction of frames dropped [0..1]")
      ->check(CLI::Range(0.0, 1.0))->capture_default_str();
  g_st->add_option("--vignetting", args->vignetting,
                   "vignetting a2 a4: the image times 1 + a2 r^2 + a4 r^4, r = distance from the principal point / "
                   "distance to the farthest corner")
      ->expected(2);
  g_st->add_option("--black-level", c.stress.black_level_dn, "dark level added before the noise [DN]")
      ->check(CLI::Range(0.0, 128.0))->capture_default_str();
  g_st->add_option("--calib-error", c.calib_error_scale,
                   "write a calibration that is wrong by a Kalibr-typical error times this (drawn from the seed: "
                   "intrinsics, distortion, camera-IMU rotation, translation and time offset, IMU scale and "
                   "misalignment; recorded in sim_metadata.yaml); 0 = the true calibration")
      ->check(CLI::Range(0.0, 100.0))->capture_default_str();

  sub->callback([&action, args, sub] {
    if (!args->vignetting.empty()) {
      args->cfg.stress.vignetting_a2 = args->vignetting[0];
      args->cfg.stress.vignetting_a4 = args->vignetting[1];
    }
    applyCameraProfileUnderOptions(*sub, args->camera_profile, args->cfg.stress, args->cfg.render);
    args->cfg.camera_profile = args->camera_profile;
    action = [args] { return runSimulate(*args); };
  });
}

}  // namespace tagvio::cli
