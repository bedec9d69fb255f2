#pragma once
/// @file simulator.hpp
/// The simulation generator: a scene, a prescribed motion and a VI-Sensor-like rig produce, lazily and in time
/// order (IMU clock), IMU samples (exact + noise), camera frames (rendered, stamped mid-exposure, stressed) and
/// the ground truth that goes with them. The ground truth travels in separate fields of the events; the in-process
/// source (sim_source.hpp) and the EuRoC writer (euroc_writer.hpp) strip it before anything reaches an estimator.
///
/// Timing (all int64 ns):
///  - IMU sample k (k = 0 .. N_imu-1, N_imu = round(duration * imu_rate)) at t = start + k / imu_rate.
///  - frame k (k = 0 .. N_cam-1, N_cam = round(duration * camera_rate)) has its mid-exposure instant at
///    t_imu = start + (k + 1/2) / camera_rate on the IMU clock, and is stamped on the camera clock
///    t_cam = t_imu - timeshift_cam_imu (Kalibr: t_imu = t_cam + timeshift_cam_imu). The exposure window
///    [t_imu - exposure/2, t_imu + exposure/2] lies inside the trajectory because exposure <= 1 / camera_rate;
///    the timeshift only changes the written stamps (motion is evaluated on the IMU clock).
///  - frames are dropped, occluded and exposure-scaled per frame from their own seed streams; a dropped frame is
///    still emitted by next() (SimFrame::dropped, no image) so truth consumers see it, but never delivered by
///    SimSource nor written by EurocWriter.
///  - events come out in non-decreasing IMU-clock time; at equal times the IMU sample comes first.
///
/// Seeds: one seed per noise stream, derived from the master seed with splitmix64 (Steele, Lea, Flood 2014;
/// the generator of java.util.SplittableRandom):
///     seed(stream) = mix64(master + id(stream) * 0x9E3779B97F4A7C15),
///     mix64(z): z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9; z = (z ^ (z >> 27)) * 0x94D049BB133111EB; z ^ (z >> 31)
/// with id as in SeedStream (1 = IMU gyro, ...). This is the id-th output of a splitmix64 generator seeded with
/// `master`. Per-frame streams (pixel noise, occluders, drops, detection noise, exposure changes) use
/// frameSeed(seed(stream), k) = mix64(seed(stream) + (k + 1) * 0x9E3779B97F4A7C15), so frame k's randomness does
/// not depend on which other frames were rendered.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include <opencv2/core.hpp>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/geometry.hpp"
#include "tagvio/core/sensor.hpp"
#include "tagvio/sim/calibration_error.hpp"
#include "tagvio/sim/renderer.hpp"
#include "tagvio/sim/scene.hpp"
#include "tagvio/sim/trajectory.hpp"

namespace tagvio::sim {

/// Noise streams with their own seed; the value is the splitmix64 stream id (never renumber: files depend on it).
enum class SeedStream : uint64_t {
  ImuGyro = 1,      ///< gyroscope white noise and bias random walk
  ImuAccel = 2,     ///< accelerometer white noise and bias random walk
  Pixel = 3,        ///< read and shot noise of the images
  Occluder = 4,     ///< which frames are occluded and where the occluder sits
  Drop = 5,         ///< which frames are dropped
  InitialBias = 6,  ///< initial gyro and accel biases
  Detection = 7,    ///< measurement-level mode: white Gaussian corner noise
  Exposure = 8,     ///< per-frame exposure/gain changes
  MotionOffset = 9, ///< Monte Carlo: where in the motion a run starts (tagvio montecarlo --vary-offset)
  Calibration = 10, ///< the drawn calibration error (SimConfig::calib_error_scale)
};
/// splitmix64 finaliser (mix64 above).
uint64_t mix64(uint64_t z);
/// Seed of one noise stream derived from the master seed (formula in the file comment).
uint64_t streamSeed(uint64_t master_seed, SeedStream stream);
/// Seed of frame k within a per-frame stream (formula in the file comment).
uint64_t frameSeed(uint64_t stream_seed, int64_t frame_index);

/// Image stress options. Every option off by default (a clean, sharp, noise-free image).
struct StressConfig {
  double exposure_s = 0.0;       ///< exposure time [s]; motion blur integrates the motion over it (<= 1/camera rate)
  int blur_subframes = 1;        ///< renders averaged over the exposure (1 = no blur, one render at mid-exposure)
  double read_noise_dn = 0.0;    ///< Gaussian read noise, standard deviation [DN, 8-bit digital numbers]
  double shot_noise_gain = 0.0;  ///< shot noise: variance = gain * signal [DN^2 per DN]; 0 = off
  double exposure_scale = 1.0;   ///< exposure x gain multiplier applied to every frame [1]
  double exposure_jitter = 0.0;  ///< per-frame exposure/gain change: scale *= exp(N(0, jitter^2)) [log-units]
  double occluded_fraction = 0.0;///< fraction of frames with an occluder over a tag [0..1]
  double dropped_fraction = 0.0; ///< fraction of frames dropped (not delivered, not written) [0..1]
  /// Vignetting: the image is multiplied by 1 + a2 r^2 + a4 r^4, r = distance from the principal point over the
  /// distance to the farthest image corner [-] (0, 0 = none).
  double vignetting_a2 = 0.0, vignetting_a4 = 0.0;
  double black_level_dn = 0.0;   ///< offset added before the noise (the sensor's dark level) [DN]
};

/// Faults in the sensor data, for reliability tests (docs/reliability.md). All off by default; times are seconds
/// from the start of the simulation, on the IMU clock.
struct FaultConfig {
  /// An accelerometer spike: samples in [imu_spike_at_s, + imu_spike_s) read imu_spike_accel more along IMU x
  /// [s, s, m/s^2] (a knock, or a glitch of the sensor bus).
  double imu_spike_at_s = -1.0, imu_spike_s = 0.005, imu_spike_accel = 50.0 * 9.81;
  /// An IMU dropout: samples in [imu_dropout_at_s, + imu_dropout_s) are not delivered (their truth still is) [s].
  double imu_dropout_at_s = -1.0, imu_dropout_s = 0.5;
  /// Tag moved_tag_id is moved by moved_tag_offset (world frame) [m] at moved_tag_at_s (bumped). Measurement level.
  int moved_tag_id = -1;
  double moved_tag_at_s = 0.0;
  Vec3 moved_tag_offset = Vec3(0.05, 0.0, 0.0);
  /// Tag duplicate_of is detected with the id duplicate_as: one id printed twice, at two places. Measurement level.
  int duplicate_of = -1, duplicate_as = -1;
  /// The first frame at or after bad_stamp_at_s is stamped bad_stamp_error_s late [s] (and delivered in stamp
  /// order, as a driver would).
  double bad_stamp_at_s = -1.0, bad_stamp_error_s = 0.03;
  bool any() const {
    return imu_spike_at_s >= 0 || imu_dropout_at_s >= 0 || moved_tag_id >= 0 || duplicate_of >= 0 || bad_stamp_at_s >= 0;
  }
};

/// Every parameter of a simulation, with units and defaults (the default is a clean EuRoC-like VI-Sensor).
struct SimConfig {
  std::string scene_path = "scenes/table.xml";  ///< MJCF scene (see scene.hpp)
  std::string motion = "handheld";              ///< motion preset (presetTrajectoryNames()), used when tum_path is empty
  std::string tum_path;                         ///< TUM waypoint file; when set it replaces the preset
  double duration_s = 60.0;                     ///< simulated time [s], at most a day; <= 0 with a TUM file: the whole file
  /// Start this far into the preset motion [s]: the run sees the motion of [offset, offset + duration]
  /// (Monte Carlo runs with different offsets see different geometry; presets only, not TUM files).
  double motion_offset_s = 0.0;
  uint64_t seed = 1;                            ///< master seed of every noise stream
  int64_t start_time_ns = 0;                    ///< IMU-clock time of the first IMU sample [ns]

  CameraModel camera = eurocCam0Camera(false);  ///< cam0 intrinsics/distortion (default EuRoC cam0, no distortion)
  double camera_rate_hz = 20.0;                 ///< frame rate [Hz]
  Pose T_imu_cam = eurocCam0Extrinsics();       ///< camera in IMU frame (default EuRoC cam0 T_BS)
  double timeshift_cam_imu_s = 0.0;             ///< t_imu = t_cam + shift [s] (Kalibr)
  /// Further cameras of the rig (cam1, cam2, ...), true calibration: each renders at cam0's instants (one trigger)
  /// and stamps them on its own clock (its timeshift_cam_imu). Empty: a monocular rig. The stress and the faults
  /// apply to every camera; pixel noise and occluders are drawn for each camera, frame drops and exposure changes
  /// are the rig's (the same instants for all).
  std::vector<CameraCalibration> extra_cameras;
  /// A calibration that is wrong the way a real one is (calibration_error.hpp): the written calibration differs
  /// from the true camera and IMU the simulator uses by calib_error plus, when calib_error_scale > 0, an error drawn
  /// from N(0, (calib_error_scale x CalibrationError::kalibrTypical())^2) with the Calibration seed stream (the
  /// sum is Simulator::calibrationError() and sim_metadata.yaml's `calibration_error`). Ground truth is the truth.
  CalibrationError calib_error;
  double calib_error_scale = 0.0;               ///< multiple of the Kalibr-typical error drawn [-]; 0 = none
  /// cam0's calibration as written, when it is another camera than the one rendered (`camera`, `T_imu_cam` and
  /// `timeshift_cam_imu_s` are then the truth): a calibration error that is a whole other lens model, as when a
  /// recording's twin renders with the best calibration measured of it and writes the recording's own. The
  /// calibration error above, if any, is added to it. Same resolution as `camera`.
  std::optional<CameraCalibration> written_cam0;
  FaultConfig faults;                           ///< sensor faults (reliability tests); none by default

  ImuNoise imu;                                 ///< densities and rate (default ADIS16448 at 200 Hz)
  bool imu_noise = true;                        ///< add white noise and bias random walks
  Vec3 initial_gyro_bias = Vec3::Zero();        ///< fixed part of the initial gyro bias [rad/s]
  Vec3 initial_accel_bias = Vec3::Zero();       ///< fixed part of the initial accel bias [m/s^2]
  double initial_gyro_bias_sigma = 0.0;         ///< initial gyro bias += N(0, sigma^2) per axis [rad/s]
  double initial_accel_bias_sigma = 0.0;        ///< initial accel bias ~ N(0, sigma^2) per axis [m/s^2]
  double gravity = 9.81007;                     ///< magnitude of gravity [m/s^2], world z up

  std::string camera_profile = "ideal";         ///< the camera profile stress and render came from (metadata only)
  StressConfig stress;                          ///< image stress
  RenderOptions render;                         ///< renderer options (supersampling, MSAA, lights)

  bool render_images = true;                    ///< false: measurement-level mode (no rendering, no OSMesa)
  double detection_noise_px = 0.5;              ///< measurement-level corner noise, standard deviation [px]
  double detection_margin_px = 0.0;             ///< measurement-level: corners must be this far inside [px]

  /// The VI-Sensor cam0 of EuRoC: 752x480, [458.654, 457.296, 367.215, 248.375]; with `radtan` its
  /// radial-tangential coefficients [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05].
  static CameraModel eurocCam0Camera(bool radtan);
  /// EuRoC cam0 T_BS (camera in IMU/body frame).
  static Pose eurocCam0Extrinsics();
  /// The VI-Sensor cam1 of EuRoC (11 cm from cam0): 752x480, [457.587, 456.134, 379.999, 255.238], with `radtan`
  /// its coefficients [-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05], and its T_BS.
  static CameraCalibration eurocCam1(bool radtan);
  /// cam0 and EuRoC's cam1 (eurocCam1, distorted when cam0 is): the VI-Sensor's stereo rig.
  void addEurocCam1();
  /// Pinhole camera with square pixels from a vertical field of view [deg], principal point at the centre
  /// ((W-1)/2, (H-1)/2), fx = fy = (H/2) / tan(fovy/2).
  static CameraModel pinholeFromFovy(int width, int height, double fovy_deg);

  /// Throws ConfigError naming the first bad parameter (non-positive rates, exposure longer than a frame,
  /// fractions outside [0, 1], negative noise, ...).
  void validate() const;
};

/// The error of the calibration a simulation of `cfg` writes: cfg.calib_error plus the draw of
/// cfg.calib_error_scale (the Calibration seed stream of cfg.seed). Simulator::calibrationError() returns the same.
CalibrationError writtenCalibrationError(const SimConfig& cfg);

/// Exact state at one IMU-clock instant, with the true biases.
struct GroundTruthSample {
  int64_t t_ns = 0;               ///< IMU clock [ns]
  TrajectorySample state;         ///< pose, velocity, acceleration, body rates of the IMU frame
  Vec3 gyro_bias = Vec3::Zero();  ///< true gyro bias [rad/s]
  Vec3 accel_bias = Vec3::Zero(); ///< true accel bias [m/s^2]
};

/// One IMU sample: the measurement, the noise-free value and the truth.
struct SimImu {
  ImuSample measured;      ///< what the sensor reports (exact + bias + white noise)
  ImuSample exact;         ///< exact specific force and angular rate
  GroundTruthSample truth;
  bool dropped = false;    ///< lost (FaultConfig::imu_dropout_at_s): its truth is emitted, the sample not delivered
};

/// One camera frame.
struct SimFrame {
  int64_t index = 0;          ///< frame number (dropped frames count)
  int camera = 0;             ///< camera of the rig (0 = cam0, k = SimConfig::extra_cameras[k-1])
  int64_t t_cam_ns = 0;       ///< stamp on the camera clock, mid-exposure [ns]
  int64_t t_imu_ns = 0;       ///< the same instant on the IMU clock [ns]
  bool dropped = false;       ///< dropped: no image, not delivered
  bool occluded = false;      ///< an occluder covers one tag in view (drawn; measurement level: detection removed)
  double exposure_scale = 1;  ///< exposure x gain applied [1]
  cv::Mat image;              ///< CV_8UC1; empty when dropped or in measurement-level mode
  std::optional<std::vector<TagDetection>> detections;  ///< measurement-level mode only
  Pose T_world_imu;           ///< truth: IMU pose at mid-exposure
  Pose T_world_cam;           ///< truth: camera pose at mid-exposure
};

using SimEvent = std::variant<SimImu, SimFrame>;

/// The generator. Not copyable; not thread-safe (owns a Scene and an OSMesa renderer).
class Simulator {
 public:
  /// Validates the config, loads the scene, builds the trajectory and (unless measurement-level) the renderer.
  /// Throws ConfigError / InputError / RuntimeFailure.
  explicit Simulator(SimConfig cfg);
  ~Simulator();
  Simulator(Simulator&&) noexcept;
  Simulator& operator=(Simulator&&) noexcept;
  Simulator(const Simulator&) = delete;
  Simulator& operator=(const Simulator&) = delete;

  /// Next event in IMU-clock order, std::nullopt at the end.
  std::optional<SimEvent> next();

  const SimConfig& config() const;
  /// The rig calibration an estimator may know (no ground truth in it; calibrationError() away from the truth).
  const Calibration& calibration() const;
  /// The written calibration's error: SimConfig::calib_error plus the drawn one.
  const CalibrationError& calibrationError() const;
  const Scene& scene() const;
  const Trajectory& trajectory() const;
  /// Ground-truth tags of the scene.
  const std::vector<TagInfo>& tags() const;
  int64_t numImuSamples() const;
  int64_t numFrames() const;  ///< frame instants, dropped ones included (each gives numCameras() frames)
  int64_t numDeliveredFrames() const;  ///< instants not dropped (decided at construction from the drop stream)
  int numCameras() const { return 1 + static_cast<int>(config().extra_cameras.size()); }
  /// numImuSamples() + numFrames() * numCameras().
  int64_t numEvents() const { return numImuSamples() + numFrames() * numCameras(); }
  /// Events returned so far.
  int64_t eventsDone() const;
  /// Measurement-level detections of camera `camera` for the rig pose (tags fully in view, in front, facing the
  /// camera), noise-free.
  std::vector<TagDetection> projectTags(const Pose& T_world_imu, int camera = 0) const;
  /// Human-readable summary ("table.xml / handheld / seed 1").
  std::string describe() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace tagvio::sim
