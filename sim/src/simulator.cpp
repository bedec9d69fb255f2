#include "tagvio/sim/simulator.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <random>
#include <sstream>
#include <utility>

#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"
#include "tagvio/sim/image_stress.hpp"
#include "tagvio/sim/imu_model.hpp"

namespace tagvio::sim {

// ---------------------------------------------------------------------------------------------------------------
// seeds

namespace {
constexpr uint64_t kGolden = 0x9E3779B97F4A7C15ULL;

// portable seeded generator (splitmix64 stream) for the decisions made here: drops, occluder flags, detection
// noise and exposure changes; identical on every platform and standard library
class SplitMix {
 public:
  explicit SplitMix(uint64_t seed) : state_(seed) {}
  uint64_t next() {
    state_ += kGolden;
    return mix64(state_);
  }
  /// uniform in [0, 1) with 53 random bits
  double uniform() { return double(next() >> 11) * 0x1.0p-53; }
  /// standard normal (Box-Muller, both values used)
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u1 = uniform();
    while (u1 <= 0.0) u1 = uniform();
    const double u2 = uniform();
    const double r = std::sqrt(-2.0 * std::log(u1));
    spare_ = r * std::sin(2.0 * M_PI * u2);
    has_spare_ = true;
    return r * std::cos(2.0 * M_PI * u2);
  }

 private:
  uint64_t state_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};
}  // namespace

uint64_t mix64(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

uint64_t streamSeed(uint64_t master_seed, SeedStream stream) {
  return mix64(master_seed + static_cast<uint64_t>(stream) * kGolden);
}

uint64_t frameSeed(uint64_t stream_seed, int64_t frame_index) {
  return mix64(stream_seed + static_cast<uint64_t>(frame_index + 1) * kGolden);
}

// ---------------------------------------------------------------------------------------------------------------
// config

CameraModel SimConfig::eurocCam0Camera(bool radtan) {
  CameraModel c;
  c.width = 752;
  c.height = 480;
  c.fx = 458.654;
  c.fy = 457.296;
  c.cx = 367.215;
  c.cy = 248.375;
  if (radtan) {
    c.model = DistortionModel::RadTan;
    c.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  }
  return c;
}

Pose SimConfig::eurocCam0Extrinsics() {
  Eigen::Matrix4d T;
  T << 0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,  //
      0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,       //
      -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,   //
      0.0, 0.0, 0.0, 1.0;
  return Pose::fromMatrix(T);
}

CameraCalibration SimConfig::eurocCam1(bool radtan) {
  CameraCalibration c;
  c.camera.width = 752;
  c.camera.height = 480;
  c.camera.fx = 457.587;
  c.camera.fy = 456.134;
  c.camera.cx = 379.999;
  c.camera.cy = 255.238;
  if (radtan) {
    c.camera.model = DistortionModel::RadTan;
    c.camera.coeffs = {-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05};
  }
  Eigen::Matrix4d T;
  T << 0.0125552670891, -0.999755099723, 0.0182237714554, -0.0198435579556,  //
      0.999598781151, 0.0130119051815, 0.0251588363115, 0.0453689425024,      //
      -0.0253898008918, 0.0179005838253, 0.999517347078, 0.00786212447038,    //
      0.0, 0.0, 0.0, 1.0;
  c.T_imu_cam = Pose::fromMatrix(T);
  return c;
}

void SimConfig::addEurocCam1() { extra_cameras.push_back(eurocCam1(camera.model == DistortionModel::RadTan)); }

CameraModel SimConfig::pinholeFromFovy(int width, int height, double fovy_deg) {
  if (width <= 0 || height <= 0) throw ConfigError("camera size must be positive");
  if (!(fovy_deg > 0.0 && fovy_deg < 180.0)) throw ConfigError("fovy must be in (0, 180) deg");
  CameraModel c;
  c.width = width;
  c.height = height;
  c.fx = c.fy = (height / 2.0) / std::tan(fovy_deg * M_PI / 360.0);
  c.cx = (width - 1) / 2.0;
  c.cy = (height - 1) / 2.0;
  c.model = DistortionModel::None;
  c.coeffs.clear();
  return c;
}

// the longest simulation (a day): what a run precomputes grows with it, and is checked before anything is allocated
constexpr double kMaxDurationS = 86400.0;

void SimConfig::validate() const {
  auto fail = [](const std::string& m) { throw ConfigError(m); };
  auto finite = [](double x) { return std::isfinite(x); };
  if (scene_path.empty()) fail("scene path is empty");
  if (tum_path.empty() && motion.empty()) fail("no motion: give a preset name or a TUM file");
  if (!finite(motion_offset_s) || motion_offset_s < 0.0 || motion_offset_s > 3600.0)
    fail("motion offset must be in [0, 3600] s, got " + std::to_string(motion_offset_s));
  if (motion_offset_s > 0.0 && !tum_path.empty()) fail("a motion offset applies to presets, not to TUM files");
  if (!finite(duration_s) || (tum_path.empty() && duration_s <= 0.0) || duration_s > kMaxDurationS)
    fail("duration must be in (0, " + std::to_string(static_cast<int>(kMaxDurationS)) + "] s, got " +
         std::to_string(duration_s));
  if (camera.width <= 0 || camera.height <= 0) fail("camera resolution must be positive");
  if (!(camera.fx > 0 && camera.fy > 0 && finite(camera.cx) && finite(camera.cy)))
    fail("camera focal lengths must be > 0 and the principal point finite");
  if (camera.model != DistortionModel::None && camera.coeffs.size() < 4)
    fail("distortion model " + toString(camera.model) + " needs 4 coefficients");
  if (extra_cameras.size() > 7) fail("at most 8 cameras");
  for (size_t k = 0; k < extra_cameras.size(); ++k) {
    const CameraCalibration& e = extra_cameras[k];
    const std::string name = "cam" + std::to_string(k + 1);
    if (e.camera.width <= 0 || e.camera.height <= 0) fail(name + ": resolution must be positive");
    if (!(e.camera.fx > 0 && e.camera.fy > 0 && finite(e.camera.cx) && finite(e.camera.cy)))
      fail(name + ": focal lengths must be > 0 and the principal point finite");
    if (e.camera.model != DistortionModel::None && e.camera.coeffs.size() < 4)
      fail(name + ": distortion model " + toString(e.camera.model) + " needs 4 coefficients");
    if (!finite(e.timeshift_cam_imu) || std::abs(e.timeshift_cam_imu) > 1.0)
      fail(name + ": timeshift_cam_imu must be within +-1 s");
  }
  if (!(camera_rate_hz > 0 && camera_rate_hz <= 1000.0)) fail("camera rate must be in (0, 1000] Hz");
  if (!(imu.rate_hz > 0 && imu.rate_hz <= 10000.0)) fail("IMU rate must be in (0, 10000] Hz");
  if (!finite(timeshift_cam_imu_s) || std::abs(timeshift_cam_imu_s) > 1.0)
    fail("timeshift_cam_imu must be within +-1 s");
  calib_error.validate();
  if (written_cam0) {
    const CameraModel& w = written_cam0->camera;
    if (w.width != camera.width || w.height != camera.height)
      fail("the written cam0 calibration must have the rendered camera's resolution");
    if (!(w.fx > 0 && w.fy > 0 && finite(w.cx) && finite(w.cy)))
      fail("written cam0: focal lengths must be > 0 and the principal point finite");
    if (w.model != DistortionModel::None && w.coeffs.size() < 4)
      fail("written cam0: distortion model " + toString(w.model) + " needs 4 coefficients");
    if (!finite(written_cam0->timeshift_cam_imu) || std::abs(written_cam0->timeshift_cam_imu) > 1.0)
      fail("written cam0: timeshift_cam_imu must be within +-1 s");
  }
  if (!(calib_error_scale >= 0 && calib_error_scale <= 100)) fail("calibration error scale must be in [0, 100]");
  for (double x : {imu.gyro_noise, imu.gyro_walk, imu.accel_noise, imu.accel_walk, initial_gyro_bias_sigma,
                   initial_accel_bias_sigma})
    if (!(x >= 0 && finite(x))) fail("IMU noise densities and bias sigmas must be >= 0");
  if (!(gravity > 0 && finite(gravity))) fail("gravity must be > 0 m/s^2");
  if (!(initial_gyro_bias.allFinite() && initial_gyro_bias.norm() < 1.0 && initial_accel_bias.allFinite() &&
        initial_accel_bias.norm() < 2.0))
    fail("initial biases must be finite, gyro below 1 rad/s and accel below 2 m/s^2");
  const StressConfig& s = stress;
  if (!(s.exposure_s >= 0 && s.exposure_s <= 1.0 / camera_rate_hz + 1e-12))
    fail("exposure must be in [0, 1/camera rate] s, got " + std::to_string(s.exposure_s));
  if (s.blur_subframes < 1 || s.blur_subframes > 256) fail("blur sub-frames must be in [1, 256]");
  if (!(s.read_noise_dn >= 0 && finite(s.read_noise_dn))) fail("read noise must be >= 0 DN");
  if (!(s.shot_noise_gain >= 0 && finite(s.shot_noise_gain))) fail("shot noise gain must be >= 0");
  if (!(s.exposure_scale > 0 && finite(s.exposure_scale))) fail("exposure scale must be > 0");
  if (!(s.exposure_jitter >= 0 && finite(s.exposure_jitter))) fail("exposure jitter must be >= 0");
  if (!(s.occluded_fraction >= 0 && s.occluded_fraction <= 1)) fail("occluded fraction must be in [0, 1]");
  if (!(s.dropped_fraction >= 0 && s.dropped_fraction <= 1)) fail("dropped fraction must be in [0, 1]");
  if (!(finite(s.vignetting_a2) && finite(s.vignetting_a4) && 1 + std::min(0.0, s.vignetting_a2) + std::min(0.0, s.vignetting_a4) >= 0))
    fail("vignetting: 1 + a2 r^2 + a4 r^4 must stay >= 0 for r in [0, 1]");
  if (!(s.black_level_dn >= 0 && s.black_level_dn <= 128)) fail("black level must be in [0, 128] DN");
  if (!(detection_noise_px >= 0 && finite(detection_noise_px))) fail("detection noise must be >= 0 px");
  if (render.supersample < 1) fail("supersample must be >= 1");
  const FaultConfig& f = faults;
  if (!(finite(f.imu_spike_s) && f.imu_spike_s > 0 && f.imu_spike_s <= 10)) fail("IMU spike length must be in (0, 10] s");
  if (!(finite(f.imu_spike_accel) && std::abs(f.imu_spike_accel) <= 1e4)) fail("IMU spike must be at most 1e4 m/s^2");
  if (!(finite(f.imu_dropout_s) && f.imu_dropout_s > 0 && f.imu_dropout_s <= 60)) fail("IMU dropout must be in (0, 60] s");
  if (!f.moved_tag_offset.allFinite() || f.moved_tag_offset.norm() > 10) fail("tag move must be at most 10 m");
  if ((f.duplicate_of >= 0) != (f.duplicate_as >= 0)) fail("a duplicated tag id needs both duplicate_of and duplicate_as");
  if (!(finite(f.bad_stamp_error_s) && std::abs(f.bad_stamp_error_s) < 1.0 / camera_rate_hz))
    fail("a bad frame stamp must be off by less than a frame period");
  if ((f.moved_tag_id >= 0 || f.duplicate_of >= 0) && render_images)
    fail("a moved or duplicated tag is a measurement-level fault (measurement=1)");
  for (double at : {f.imu_spike_at_s, f.imu_dropout_at_s, f.moved_tag_at_s, f.bad_stamp_at_s})
    if (!finite(at)) fail("fault times must be finite");
}

// ---------------------------------------------------------------------------------------------------------------
// simulator

struct Simulator::Impl {
  SimConfig cfg;
  std::optional<Scene> scene;
  std::unique_ptr<Trajectory> traj;
  // per camera: its true calibration, and (when rendering) a scene whose camera sits where it does, and a renderer
  std::vector<CameraCalibration> cams;
  std::vector<std::unique_ptr<Scene>> cam_scenes;  // cameras 1.. (camera 0 renders `scene`)
  std::vector<std::unique_ptr<Renderer>> renderers;
  std::optional<ImuNoiseGenerator> noise;
  Calibration calib;
  CalibrationError calib_error;  // written calibration - truth
  Mat3 M_gyro = Mat3::Identity(), M_accel = Mat3::Identity();  // the true IMU's reading matrices
  double duration = 0;           // [s]
  int64_t n_imu = 0, n_cam = 0;  // counts
  int64_t k_imu = 0, k_cam = 0;  // next indices
  int k_sub = 0;                 // next camera of frame instant k_cam
  std::vector<char> dropped;     // per frame
  int64_t n_delivered = 0;
  uint64_t seed_pixel = 0, seed_occ = 0, seed_det = 0, seed_exp = 0;
  int64_t bad_stamp_frame = -1;  // FaultConfig::bad_stamp_at_s
  int64_t imuTimeNs(int64_t k) const { return cfg.start_time_ns + std::llround(double(k) * 1e9 / cfg.imu.rate_hz); }
  int64_t frameTimeNs(int64_t k) const {
    return cfg.start_time_ns + std::llround((double(k) + 0.5) * 1e9 / cfg.camera_rate_hz);
  }
  // the IMU-clock time a frame is stamped with (its true time, but for a frame given a bad stamp)
  int64_t frameStampNs(int64_t k) const {
    return frameTimeNs(k) + (k == bad_stamp_frame ? std::llround(cfg.faults.bad_stamp_error_s * 1e9) : 0);
  }
  bool within(double at_s, double length_s, int64_t t_ns) const {
    const double t = double(t_ns - cfg.start_time_ns) * 1e-9;
    return at_s >= 0.0 && t >= at_s && t < at_s + length_s;
  }
  double trajTime(int64_t t_ns) const {
    // clamp the last ulp so round-off never leaves the trajectory's domain
    return std::min(std::max(double(t_ns - cfg.start_time_ns) * 1e-9, 0.0), duration);
  }

  SimImu makeImu(int64_t k);
  SimFrame makeFrame(int64_t k, int cam);
  cv::Mat renderExposure(double t_mid, int cam);
  // of camera `cam` at IMU-clock time t_ns
  std::vector<TagDetection> project(const Pose& T_world_imu, int64_t t_ns, int cam) const;
  // the seed of camera `cam`'s draws in a per-camera stream (camera 0: the stream's own)
  static uint64_t cameraSeed(uint64_t stream_seed, int cam) {
    return cam == 0 ? stream_seed : mix64(stream_seed + static_cast<uint64_t>(cam));
  }
};

SimImu Simulator::Impl::makeImu(int64_t k) {
  SimImu out;
  const int64_t t_ns = imuTimeNs(k);
  const TrajectorySample s = traj->sample(trajTime(t_ns));
  // exact reading from the derivatives, then bias + white noise
  ImuMeasurement exact = exactImu(s, cfg.gravity);
  // the true IMU's scale factors and axis misalignment (CalibrationError): part of what it "exactly" reads
  exact.gyro = M_gyro * exact.gyro;
  exact.accel = M_accel * exact.accel;
  out.exact.t_ns = t_ns;
  out.exact.gyro = exact.gyro;
  out.exact.accel = exact.accel;
  out.measured = out.exact;
  out.truth.t_ns = t_ns;
  out.truth.state = s;
  if (noise) {
    const ImuMeasurement n = noise->next(exact);
    out.measured.gyro = n.gyro;
    out.measured.accel = n.accel;
    out.truth.gyro_bias = noise->gyroBias();
    out.truth.accel_bias = noise->accelBias();
  }
  const FaultConfig& fc = cfg.faults;
  if (within(fc.imu_spike_at_s, fc.imu_spike_s, t_ns)) out.measured.accel.x() += fc.imu_spike_accel;
  out.dropped = within(fc.imu_dropout_at_s, fc.imu_dropout_s, t_ns);
  return out;
}

cv::Mat Simulator::Impl::renderExposure(double t_mid, int cam) {
  const StressConfig& s = cfg.stress;
  // box-filter the motion over the exposure: renders at the centres of n equal sub-intervals (image_stress.hpp)
  Renderer& renderer = *renderers[static_cast<size_t>(cam)];
  const auto render_at = [this, &renderer](double t) {
    return renderer.render(traj->sample(std::min(std::max(t, 0.0), duration)).T_world_imu);
  };
  return motionBlur(render_at, t_mid, s.exposure_s, s.exposure_s > 0.0 ? s.blur_subframes : 1);
}

std::vector<TagDetection> Simulator::Impl::project(const Pose& T_world_imu, int64_t t_ns, int cam) const {
  std::vector<TagDetection> dets;
  const CameraModel& camera = cams[static_cast<size_t>(cam)].camera;
  const Pose T_world_cam = T_world_imu * cams[static_cast<size_t>(cam)].T_imu_cam;
  const Pose T_cam_world = T_world_cam.inverse();
  const FaultConfig& fc = cfg.faults;
  const bool moved = fc.moved_tag_id >= 0 && within(fc.moved_tag_at_s, 1e18, t_ns);
  for (TagInfo tag : scene->tags()) {
    if (moved && tag.id == fc.moved_tag_id) tag.T_world_tag.p += fc.moved_tag_offset;
    if (tag.id == fc.duplicate_of) tag.id = fc.duplicate_as;
    // facing: the camera centre lies on the +z side of the tag face
    const Vec3 n_world = tag.T_world_tag.q * Vec3::UnitZ();
    if (n_world.dot(T_world_cam.p - tag.T_world_tag.p) <= 0.0) continue;
    TagDetection d;
    d.id = tag.id;
    d.camera = cam;
    bool ok = true;
    for (int i = 0; i < 4 && ok; ++i) {
      const Vec3 pc = T_cam_world * tag.corner(i);
      if (pc.z() <= 1e-3) {
        ok = false;
        break;
      }
      const Vec2 xn(pc.x() / pc.z(), pc.y() / pc.z());
      const Vec2 px = camera.project(pc);
      // inside the image, and not a fold-back of the distortion polynomial (it must invert to the same ray)
      ok = camera.inImage(px, cfg.detection_margin_px) &&
           (camera.unprojectNormalized(px) - xn).norm() < 1e-6 * (1.0 + xn.norm());
      d.corners_px[i] = px;
    }
    if (ok) dets.push_back(d);
  }
  return dets;
}

SimFrame Simulator::Impl::makeFrame(int64_t k, int cam) {
  SimFrame f;
  f.index = k;
  f.camera = cam;
  const CameraCalibration& cc = cams[static_cast<size_t>(cam)];
  f.t_imu_ns = frameTimeNs(k);
  f.t_cam_ns = frameStampNs(k) - std::llround(cc.timeshift_cam_imu * 1e9);
  // the image is taken calib_error.time_offset_s after its stamp says
  const double t_mid = trajTime(f.t_imu_ns + std::llround(calib_error.time_offset_s * 1e9));
  f.T_world_imu = traj->sample(t_mid).T_world_imu;
  f.T_world_cam = f.T_world_imu * cc.T_imu_cam;
  f.dropped = dropped[size_t(k)] != 0;
  if (f.dropped) return f;

  // per-frame decisions from their own streams
  const StressConfig& s = cfg.stress;
  SplitMix occ_rng(frameSeed(cameraSeed(seed_occ, cam), k));
  f.occluded = s.occluded_fraction > 0.0 && occ_rng.uniform() < s.occluded_fraction;
  SplitMix exp_rng(frameSeed(seed_exp, k));
  f.exposure_scale = s.exposure_scale * (s.exposure_jitter > 0.0 ? std::exp(s.exposure_jitter * exp_rng.normal()) : 1.0);

  if (!cfg.render_images) {
    // measurement level: projected ground-truth corners + Gaussian pixel noise
    SplitMix det_rng(frameSeed(cameraSeed(seed_det, cam), k));
    std::vector<TagDetection> dets = project(f.T_world_imu, f.t_imu_ns, cam);
    for (TagDetection& d : dets)
      for (Vec2& c : d.corners_px) {
        const double nx = det_rng.normal(), ny = det_rng.normal();
        c += cfg.detection_noise_px * Vec2(nx, ny);
      }
    // an occluder hides one tag in view (chosen by the occluder stream)
    if (f.occluded) {
      f.occluded = !dets.empty();
      if (f.occluded) dets.erase(dets.begin() + long(occ_rng.next() % dets.size()));
    }
    f.detections = std::move(dets);
    return f;
  }

  // render (with blur), then photometric stress, occluder and pixel noise
  cv::Mat img = renderExposure(t_mid, cam);
  if (s.vignetting_a2 != 0.0 || s.vignetting_a4 != 0.0) {
    const CameraModel& cm = cams[static_cast<size_t>(cam)].camera;
    img = applyVignetting(img, s.vignetting_a2, s.vignetting_a4, Vec2(cm.cx, cm.cy));
  }
  if (f.exposure_scale != 1.0 || s.black_level_dn != 0.0) img = scaleExposure(img, f.exposure_scale, s.black_level_dn);
  if (f.occluded) {
    // cover one tag in view (chosen by the occluder stream) over 30..100 % of its extent
    std::vector<TagDetection> in_view = project(f.T_world_imu, f.t_imu_ns, cam);
    f.occluded = !in_view.empty();
    if (f.occluded) {
      std::mt19937_64 rng(occ_rng.next());
      const auto& corners = in_view[size_t(occ_rng.next() % in_view.size())].corners_px;
      drawOccluder(img, makeTagOccluder(corners, 0.3 + 0.7 * occ_rng.uniform(), rng));
    }
  }
  if (s.read_noise_dn > 0.0 || s.shot_noise_gain > 0.0) {
    std::mt19937_64 rng(frameSeed(cameraSeed(seed_pixel, cam), k));
    PixelNoise pn;
    pn.gain_dn_per_e = s.shot_noise_gain;
    pn.read_noise_dn = s.read_noise_dn;
    img = addPixelNoise(img, pn, rng);
  }
  f.image = img;
  return f;
}

CalibrationError writtenCalibrationError(const SimConfig& c) {
  if (c.calib_error_scale <= 0) return c.calib_error;
  // the configured error plus a Kalibr-typical draw
  std::mt19937_64 rng(streamSeed(c.seed, SeedStream::Calibration));
  const CalibrationError e = c.calib_error + CalibrationError::draw(c.calib_error_scale, rng);
  e.validate();
  return e;
}

Simulator::Simulator(SimConfig cfg) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  cfg.validate();
  m.cfg = std::move(cfg);
  const SimConfig& c = m.cfg;
  m.calib_error = writtenCalibrationError(c);

  // scene and rig
  m.scene.emplace(Scene::fromFile(c.scene_path));
  m.scene->setCameraExtrinsics(c.T_imu_cam);

  // motion: a preset around the scene's anchor, or a TUM file
  if (!c.tum_path.empty()) {
    m.traj = loadTumTrajectory(c.tum_path);
    m.duration = c.duration_s > 0.0 ? c.duration_s : m.traj->duration();
    if (m.duration > m.traj->duration() + 1e-9)
      throw ConfigError("duration " + std::to_string(m.duration) + " s is longer than the TUM trajectory (" +
                        std::to_string(m.traj->duration()) + " s)");
  } else {
    m.traj = makePresetTrajectory(c.motion, m.scene->anchor(c.T_imu_cam), c.duration_s + c.motion_offset_s);
    if (c.motion_offset_s > 0.0) m.traj = std::make_unique<OffsetTrajectory>(std::move(m.traj), c.motion_offset_s);
    m.duration = c.duration_s;
  }
  m.n_imu = std::llround(m.duration * c.imu.rate_hz);
  m.n_cam = std::llround(m.duration * c.camera_rate_hz);
  // keep every sample (and every exposure window) inside the trajectory
  while (m.n_imu > 0 && double(m.imuTimeNs(m.n_imu - 1) - c.start_time_ns) * 1e-9 > m.duration + 1e-12) --m.n_imu;
  while (m.n_cam > 0 &&
         double(m.frameTimeNs(m.n_cam - 1) - c.start_time_ns) * 1e-9 + c.stress.exposure_s / 2 +
                 std::max(0.0, m.calib_error.time_offset_s) >
             m.duration + 1e-9)
    --m.n_cam;

  // calibration the estimator may know
  const CalibrationError& e = m.calib_error;
  const CameraCalibration written = c.written_cam0.value_or(CameraCalibration{c.camera, c.T_imu_cam, c.timeshift_cam_imu_s});
  m.calib.camera = written.camera;
  m.calib.camera.fx *= 1.0 + e.focal;
  m.calib.camera.fy *= 1.0 + e.focal;
  m.calib.camera.cx += e.principal_point_px.x();
  m.calib.camera.cy += e.principal_point_px.y();
  if (written.camera.model != DistortionModel::None)
    for (size_t i = 0; i < 4; ++i) m.calib.camera.coeffs[i] += e.distortion[i];
  m.calib.T_imu_cam = Pose(written.T_imu_cam.q * expQuat(e.extrinsic_rotation), written.T_imu_cam.p + e.extrinsic_translation);
  m.M_gyro = CalibrationError::imuMatrix(e.gyro_scale, e.gyro_misalignment);
  m.M_accel = CalibrationError::imuMatrix(e.accel_scale, e.accel_misalignment);
  m.calib.timeshift_cam_imu = written.timeshift_cam_imu;
  m.calib.camera_rate_hz = c.camera_rate_hz;
  m.calib.extra_cameras = c.extra_cameras;
  m.cams.push_back(CameraCalibration{c.camera, c.T_imu_cam, c.timeshift_cam_imu_s});
  m.cams.insert(m.cams.end(), c.extra_cameras.begin(), c.extra_cameras.end());
  m.calib.imu = c.imu;
  m.calib.gravity = c.gravity;

  // noise streams
  m.seed_pixel = streamSeed(c.seed, SeedStream::Pixel);
  m.seed_occ = streamSeed(c.seed, SeedStream::Occluder);
  m.seed_det = streamSeed(c.seed, SeedStream::Detection);
  m.seed_exp = streamSeed(c.seed, SeedStream::Exposure);
  if (c.imu_noise) {
    ImuBiasInit init;
    init.gyro = c.initial_gyro_bias;
    init.accel = c.initial_accel_bias;
    init.gyro_sigma = c.initial_gyro_bias_sigma;
    init.accel_sigma = c.initial_accel_bias_sigma;
    init.seed = streamSeed(c.seed, SeedStream::InitialBias);
    m.noise.emplace(c.imu, streamSeed(c.seed, SeedStream::ImuGyro), streamSeed(c.seed, SeedStream::ImuAccel), init);
  }
  const uint64_t seed_drop = streamSeed(c.seed, SeedStream::Drop);
  m.dropped.assign(size_t(m.n_cam), 0);
  for (int64_t k = 0; k < m.n_cam; ++k) {
    std::mt19937_64 r(frameSeed(seed_drop, k));
    m.dropped[size_t(k)] = c.stress.dropped_fraction > 0.0 && dropFrame(c.stress.dropped_fraction, r);
    m.n_delivered += m.dropped[size_t(k)] ? 0 : 1;
  }

  if (c.faults.bad_stamp_at_s >= 0.0)
    for (int64_t k = 0; k < m.n_cam && m.bad_stamp_frame < 0; ++k)
      if (double(m.frameTimeNs(k) - c.start_time_ns) * 1e-9 >= c.faults.bad_stamp_at_s) m.bad_stamp_frame = k;

  // renderer last (the expensive part), only when images are wanted
  if (c.render_images) {
    m.renderers.push_back(std::make_unique<Renderer>(*m.scene, c.camera, c.render));
    for (const CameraCalibration& e : c.extra_cameras) {
      m.cam_scenes.push_back(std::make_unique<Scene>(Scene::fromFile(c.scene_path)));
      m.cam_scenes.back()->setCameraExtrinsics(e.T_imu_cam);
      m.renderers.push_back(std::make_unique<Renderer>(*m.cam_scenes.back(), e.camera, c.render));
    }
  }
}

Simulator::~Simulator() = default;
Simulator::Simulator(Simulator&&) noexcept = default;
Simulator& Simulator::operator=(Simulator&&) noexcept = default;

std::optional<SimEvent> Simulator::next() {
  Impl& m = *impl_;
  const bool imu_left = m.k_imu < m.n_imu, cam_left = m.k_cam < m.n_cam;
  if (!imu_left && !cam_left) return std::nullopt;
  // merge by IMU-clock time; the IMU sample first at equal times, then every camera's frame of one instant
  if (imu_left && m.k_sub == 0 && (!cam_left || m.imuTimeNs(m.k_imu) <= m.frameStampNs(m.k_cam)))
    return SimEvent(m.makeImu(m.k_imu++));
  SimEvent e(m.makeFrame(m.k_cam, m.k_sub));
  if (++m.k_sub == static_cast<int>(m.cams.size())) {
    m.k_sub = 0;
    ++m.k_cam;
  }
  return e;
}

const SimConfig& Simulator::config() const { return impl_->cfg; }
const Calibration& Simulator::calibration() const { return impl_->calib; }
const CalibrationError& Simulator::calibrationError() const { return impl_->calib_error; }
const Scene& Simulator::scene() const { return *impl_->scene; }
const Trajectory& Simulator::trajectory() const { return *impl_->traj; }
const std::vector<TagInfo>& Simulator::tags() const { return impl_->scene->tags(); }
int64_t Simulator::numImuSamples() const { return impl_->n_imu; }
int64_t Simulator::numFrames() const { return impl_->n_cam; }
int64_t Simulator::numDeliveredFrames() const { return impl_->n_delivered; }
int64_t Simulator::eventsDone() const {
  return impl_->k_imu + impl_->k_cam * static_cast<int64_t>(impl_->cams.size()) + impl_->k_sub;
}
std::vector<TagDetection> Simulator::projectTags(const Pose& T_world_imu, int camera) const {
  if (camera < 0 || camera >= numCameras()) throw ConfigError("no camera " + std::to_string(camera) + " in the rig");
  return impl_->project(T_world_imu, impl_->cfg.start_time_ns - 1, camera);  // before any fault
}

std::string Simulator::describe() const {
  const SimConfig& c = impl_->cfg;
  std::ostringstream o;
  o << c.scene_path << " / " << (c.tum_path.empty() ? c.motion : c.tum_path) << " / seed " << c.seed << " / "
    << impl_->duration << " s" << (c.render_images ? "" : " / measurement-level");
  return o.str();
}

}  // namespace tagvio::sim
