#include "tagvio/sim/euroc_writer.hpp"

#include <cerrno>
#include <cinttypes>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <filesystem>
#include <mutex>
#include <thread>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "tagvio/io/calibration_io.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/out_file.hpp"
#include "tagvio/sim/png_gray.hpp"

#ifndef TAGVIO_VERSION_STRING
#define TAGVIO_VERSION_STRING "0.1.0"
#endif

namespace fs = std::filesystem;

namespace tagvio::sim {
namespace {


// %.17g: shortest fixed-width-free exact double round trip
std::string num(double x) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}
std::string i64(int64_t x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%" PRId64, x);
  return buf;
}
void appendVec(std::string& s, const Vec3& v) {
  for (int i = 0; i < 3; ++i) s += "," + num(v[i]);
}
void appendQuatWxyz(std::string& s, const Quat& q) {
  s += "," + num(q.w()) + "," + num(q.x()) + "," + num(q.y()) + "," + num(q.z());
}
std::string yamlList(const std::vector<double>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + num(v[i]);
  return s + "]";
}
std::string yamlStr(const std::string& s) {
  // double-quoted YAML scalar with the two characters that need escaping
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    o += c;
  }
  return o + "\"";
}
std::string hex64(uint64_t x) {
  char buf[24];
  std::snprintf(buf, sizeof buf, "0x%016" PRIx64, x);
  return buf;
}

// the calibration error's components, two-space indented, units in the comments
std::string calibrationErrorYaml(const CalibrationError& e) {
  auto v3 = [](const Vec3& v) { return yamlList({v.x(), v.y(), v.z()}); };
  std::string y;
  y += "  focal: " + num(e.focal) + "  # written fx, fy = (1 + focal) x true [-]\n";
  y += "  principal_point_px: " + yamlList({e.principal_point_px.x(), e.principal_point_px.y()}) +
       "  # written cx, cy - true [px]\n";
  y += "  distortion: " + yamlList({e.distortion[0], e.distortion[1], e.distortion[2], e.distortion[3]}) +
       "  # written - true coefficients [-]\n";
  y += "  extrinsic_rotation: " + v3(e.extrinsic_rotation) + "  # written R_imu_cam = true R_imu_cam Exp(e) [rad]\n";
  y += "  extrinsic_translation: " + v3(e.extrinsic_translation) + "  # written p_imu_cam - true [m]\n";
  y += "  time_offset_s: " + num(e.time_offset_s) + "  # image taken this long after its stamp [s]\n";
  y += "  gyro_scale: " + v3(e.gyro_scale) + "  # true gyro reads (I + diag(scale) + N) w [-]\n";
  y += "  gyro_misalignment: " + v3(e.gyro_misalignment) + "  # N(1,0), N(2,0), N(2,1) [rad]\n";
  y += "  accel_scale: " + v3(e.accel_scale) + "  # [-]\n";
  y += "  accel_misalignment: " + v3(e.accel_misalignment) + "  # [rad]\n";
  return y;
}

std::string metadataYaml(const Simulator& sim, const EurocWriteSummary& sum, const EurocWriterOptions& opts) {
  const SimConfig& c = sim.config();
  const CameraModel& cam = c.camera;
  std::string y;
  y += "# tagvio simulation metadata: every parameter of the run (units in brackets)\n";
  y += "tagvio_version: " + yamlStr(tagvioVersion()) + "\n";
  y += "scene: " + yamlStr(c.scene_path) + "\n";
  y += "motion: " + yamlStr(c.tum_path.empty() ? c.motion : std::string("tum")) + "\n";
  y += "tum_path: " + yamlStr(c.tum_path) + "\n";
  y += "trajectory_name: " + yamlStr(sim.trajectory().name()) + "\n";
  y += "duration_s: " + num(c.duration_s) + "  # [s]\n";
  y += "seed: " + std::to_string(c.seed) + "\n";
  y += "start_time_ns: " + i64(c.start_time_ns) + "  # [ns], IMU clock of the first IMU sample\n";
  y += "seeds:  # splitmix64: seed(stream) = mix64(master + id * 0x9E3779B97F4A7C15); per frame k:\n";
  y += "        #   mix64(seed(stream) + (k + 1) * 0x9E3779B97F4A7C15) (pixel, occluder, drop, detection, exposure)\n";
  const std::pair<const char*, SeedStream> streams[] = {
      {"imu_gyro", SeedStream::ImuGyro},   {"imu_accel", SeedStream::ImuAccel}, {"pixel", SeedStream::Pixel},
      {"occluder", SeedStream::Occluder},  {"drop", SeedStream::Drop},          {"initial_bias", SeedStream::InitialBias},
      {"detection", SeedStream::Detection}, {"exposure", SeedStream::Exposure}};
  for (const auto& [name, s] : streams)
    y += std::string("  ") + name + ": {id: " + std::to_string(static_cast<uint64_t>(s)) +
         ", seed: " + hex64(streamSeed(c.seed, s)) + "}\n";
  y += "camera:\n";
  y += "  resolution: [" + std::to_string(cam.width) + ", " + std::to_string(cam.height) + "]  # [px]\n";
  y += "  intrinsics: " + yamlList({cam.fx, cam.fy, cam.cx, cam.cy}) + "  # fu fv cu cv [px], pixel centres at integers\n";
  y += "  distortion_model: " + yamlStr(toString(cam.model)) + "\n";
  y += "  distortion_coefficients: " + yamlList(cam.coeffs) + "\n";
  y += "  rate_hz: " + num(c.camera_rate_hz) + "  # [Hz]\n";
  y += "  timeshift_cam_imu: " + num(c.timeshift_cam_imu_s) + "  # [s], t_imu = t_cam + shift\n";
  y += "  frame_stamp: mid_exposure\n";
  const Eigen::Matrix4d T = c.T_imu_cam.matrix();
  std::vector<double> Td;
  for (int r = 0; r < 4; ++r)
    for (int k = 0; k < 4; ++k) Td.push_back(T(r, k));
  y += "  T_imu_cam: " + yamlList(Td) + "  # row-major 4x4, p_imu = T * p_cam\n";
  // the further cameras of the rig (true calibration, as in their camN/sensor.yaml)
  y += "extra_cameras: " + std::to_string(c.extra_cameras.size()) + "  # cam1.. (pixel and occluder draws: seed "
       "mix64(stream seed + camera index))\n";
  y += "imu:\n";
  y += "  rate_hz: " + num(c.imu.rate_hz) + "  # [Hz]\n";
  y += "  noise_enabled: " + std::string(c.imu_noise ? "true" : "false") + "\n";
  y += "  gyroscope_noise_density: " + num(c.imu.gyro_noise) + "  # [rad/s/sqrt(Hz)]\n";
  y += "  gyroscope_random_walk: " + num(c.imu.gyro_walk) + "  # [rad/s^2/sqrt(Hz)]\n";
  y += "  accelerometer_noise_density: " + num(c.imu.accel_noise) + "  # [m/s^2/sqrt(Hz)]\n";
  y += "  accelerometer_random_walk: " + num(c.imu.accel_walk) + "  # [m/s^3/sqrt(Hz)]\n";
  y += "  initial_gyro_bias: " + yamlList({c.initial_gyro_bias.x(), c.initial_gyro_bias.y(), c.initial_gyro_bias.z()}) +
       "  # [rad/s], fixed part\n";
  y += "  initial_accel_bias: " +
       yamlList({c.initial_accel_bias.x(), c.initial_accel_bias.y(), c.initial_accel_bias.z()}) +
       "  # [m/s^2], fixed part\n";
  y += "  initial_gyro_bias_sigma: " + num(c.initial_gyro_bias_sigma) + "  # [rad/s]\n";
  y += "  initial_accel_bias_sigma: " + num(c.initial_accel_bias_sigma) + "  # [m/s^2]\n";
  y += "  gravity: " + num(c.gravity) + "  # [m/s^2], world z up\n";
  if (c.written_cam0) {
    // cam0 as sensor.yaml has it before the calibration error: another camera than the one rendered (camera:)
    const CameraModel& w = c.written_cam0->camera;
    const Eigen::Matrix4d Tw = c.written_cam0->T_imu_cam.matrix();
    std::vector<double> Twd;
    for (int r = 0; r < 4; ++r)
      for (int k = 0; k < 4; ++k) Twd.push_back(Tw(r, k));
    y += "written_camera:  # cam0 as written, before the calibration error (the images are rendered with camera:)\n";
    y += "  intrinsics: " + yamlList({w.fx, w.fy, w.cx, w.cy}) + "  # fu fv cu cv [px]\n";
    y += "  distortion_model: " + yamlStr(toString(w.model)) + "\n";
    y += "  distortion_coefficients: " + yamlList(w.coeffs) + "\n";
    y += "  timeshift_cam_imu: " + num(c.written_cam0->timeshift_cam_imu) + "  # [s]\n";
    y += "  T_imu_cam: " + yamlList(Twd) + "  # row-major 4x4\n";
  }
  y += std::string("calibration_error:  # the written calibration (sensor.yaml) minus ") +
       (c.written_cam0 ? "written_camera" : "the truth the simulator used") + "\n";
  y += "  drawn_scale: " + num(c.calib_error_scale) + "  # x Kalibr-typical sigmas, seed stream calibration (id " +
       std::to_string(static_cast<uint64_t>(SeedStream::Calibration)) + ", seed " +
       hex64(streamSeed(c.seed, SeedStream::Calibration)) + ")\n";
  y += calibrationErrorYaml(sim.calibrationError());
  y += "camera_profile: " + yamlStr(c.camera_profile) + "\n";
  const StressConfig& s = c.stress;
  y += "stress:\n";
  y += "  exposure_s: " + num(s.exposure_s) + "  # [s]\n";
  y += "  blur_subframes: " + std::to_string(s.blur_subframes) + "\n";
  y += "  read_noise_dn: " + num(s.read_noise_dn) + "  # [DN]\n";
  y += "  shot_noise_gain: " + num(s.shot_noise_gain) + "  # [DN^2 per DN]\n";
  y += "  exposure_scale: " + num(s.exposure_scale) + "  # [1]\n";
  y += "  exposure_jitter: " + num(s.exposure_jitter) + "  # [log units]\n";
  y += "  occluded_fraction: " + num(s.occluded_fraction) + "\n";
  y += "  dropped_fraction: " + num(s.dropped_fraction) + "\n";
  y += "  vignetting: " + yamlList({s.vignetting_a2, s.vignetting_a4}) + "  # a2 a4: x (1 + a2 r^2 + a4 r^4)\n";
  y += "  black_level_dn: " + num(s.black_level_dn) + "  # [DN]\n";
  y += "render:\n";
  y += "  supersample: " + std::to_string(c.render.supersample) + "\n";
  y += "  msaa_samples: " + std::to_string(c.render.msaa_samples) + "\n";
  y += "  optics_blur_px: " + std::to_string(c.render.optics_blur_px) + "\n";
  y += "  fov_margin: " + num(c.render.fov_margin) + "\n";
  y += "  headlight_diffuse: " + num(c.render.headlight_diffuse) + "\n";
  y += "  headlight_ambient: " + num(c.render.headlight_ambient) + "\n";
  y += "  render_images: " + std::string(c.render_images ? "true" : "false") + "\n";
  y += "  detection_noise_px: " + num(c.detection_noise_px) + "  # [px], measurement-level mode only\n";
  y += "  detection_margin_px: " + num(c.detection_margin_px) + "  # [px], measurement-level mode only\n";
  y += "  png_compression: " + std::to_string(opts.png_compression) + "\n";
  y += "  png_huffman_only: " + std::string(opts.png_huffman_only ? "true" : "false") + "\n";
  y += "counts:\n";
  y += "  imu_samples: " + i64(sum.imu_rows) + "\n";
  y += "  groundtruth_rows: " + i64(sum.gt_rows) + "\n";
  y += "  frames_total: " + i64(sim.numFrames()) + "\n";
  y += "  frames_written: " + i64(sum.frames_written) + "\n";
  y += "  frames_dropped: " + i64(sum.frames_dropped) + "\n";
  y += "  frames_occluded: " + i64(sum.frames_occluded) + "\n";
  y += "  tags: " + std::to_string(sim.tags().size()) + "\n";
  y += "conventions:\n";
  y += "  world: \"MuJoCo world, z up, gravity (0, 0, -g)\"\n";
  y += "  imu_frame: \"body frame S of the EuRoC files; the IMU pose in world is p_RS_R, q_RS (Hamilton, wxyz)\"\n";
  y += "  camera_frame: \"x right, y down, z forward; T_world_cam = T_world_imu * T_imu_cam\"\n";
  y += "  pixels: \"OpenCV: centre of the top-left pixel at (0, 0)\"\n";
  y += "  tag_frame: \"x right, y up, z out of the face; corner i = (-s,-s),(+s,-s),(+s,+s),(-s,+s), s = size/2\"\n";
  return y;
}

}  // namespace

const char* tagvioVersion() { return TAGVIO_VERSION_STRING; }

namespace {

// one frame to disk: tagvio's grey PNG encoder (png_gray.hpp), OpenCV's for any other image type
void writeFramePng(const std::string& path, const cv::Mat& img, const EurocWriterOptions& opts) {
  if (img.type() == CV_8UC1) return writePngGray(path, img, opts.png_compression, opts.png_huffman_only);
  std::vector<int> params{cv::IMWRITE_PNG_COMPRESSION, opts.png_compression};
  if (opts.png_huffman_only) params.insert(params.end(), {cv::IMWRITE_PNG_STRATEGY, cv::IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY});
  if (!cv::imwrite(path, img, params)) throw RuntimeFailure("cannot write " + path);
}

}  // namespace

// bounded queue of (path, image) encoded and written by worker threads; the first error is kept and rethrown
struct EurocWriter::PngQueue {
  EurocWriterOptions opts;
  std::mutex mu;
  std::condition_variable cv_push, cv_pop;
  std::deque<std::pair<std::string, cv::Mat>> q;
  std::vector<std::thread> workers;
  bool stop = false;
  std::string error;
  static constexpr size_t kMaxQueued = 8;

  PngQueue(const EurocWriterOptions& o, int threads) : opts(o) {
    for (int i = 0; i < threads; ++i) workers.emplace_back([this] { work(); });
  }
  ~PngQueue() { close(); }
  void push(std::string path, cv::Mat img) {
    std::unique_lock<std::mutex> lk(mu);
    cv_push.wait(lk, [this] { return q.size() < kMaxQueued || !error.empty(); });
    if (!error.empty()) throw RuntimeFailure(error);
    q.emplace_back(std::move(path), std::move(img));
    cv_pop.notify_one();
  }
  void work() {
    for (;;) {
      std::pair<std::string, cv::Mat> job;
      {
        std::unique_lock<std::mutex> lk(mu);
        cv_pop.wait(lk, [this] { return stop || !q.empty(); });
        if (q.empty()) return;
        job = std::move(q.front());
        q.pop_front();
        cv_push.notify_one();
      }
      try {
        writeFramePng(job.first, job.second, opts);
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> lk(mu);
        if (error.empty()) error = e.what();
        cv_push.notify_all();
      }
    }
  }
  /// Drain, join, and report the first error (empty when none).
  std::string close() {
    {
      std::lock_guard<std::mutex> lk(mu);
      stop = true;
      cv_pop.notify_all();
    }
    for (auto& t : workers)
      if (t.joinable()) t.join();
    workers.clear();
    return error;
  }
};

struct EurocWriter::Files {
  OutFile imu_csv, gt_csv, rates_csv;
  std::vector<OutFile> cam_csv, cam_gt_csv;  // per camera
  std::vector<std::string> cam_data_dir;
};

EurocWriter::EurocWriter(const std::string& out_dir, const Simulator& sim, const EurocWriterOptions& opts)
    : sim_(sim), opts_(opts), mav0_((fs::path(out_dir) / "mav0").string()), work_(mav0_ + ".partial") {
  if (opts.png_compression < 0 || opts.png_compression > 9)
    throw ConfigError("png compression must be in [0, 9], got " + std::to_string(opts.png_compression));
  // folder layout; refuse to mix with an earlier run's files
  std::error_code ec;
  for (const std::string& d : {mav0_, work_})
    if (fs::exists(d)) {
      if (!opts.overwrite)
        throw ConfigError(d + " already exists" + (d == work_ ? " (an earlier simulation that did not finish)" : "") +
                          " (use --force to replace it)");
      fs::remove_all(d, ec);
      if (ec) throw RuntimeFailure("cannot remove " + d + ": " + ec.message());
    }
  // written as mav0.partial, renamed to mav0 by finish(): a folder named mav0 is always complete
  const fs::path m(work_);
  std::vector<std::string> dirs{"imu0", "state_groundtruth_estimate0", "tags_groundtruth"};
  for (int k = 0; k < sim.numCameras(); ++k) dirs.push_back("cam" + std::to_string(k) + "/data");
  for (const std::string& d : dirs) {
    fs::create_directories(m / d, ec);
    if (ec) throw InputError((m / d).string(), 0, "cannot create the output folder: " + ec.message());  // a bad --out
  }
  files_ = std::make_unique<Files>();
  if (opts.png_threads < 0 || opts.png_threads > 16) throw ConfigError("png threads must be in [0, 16]");
  png_ = std::make_unique<PngQueue>(opts, opts.png_threads);

  // calibration files through the shared EuRoC yaml writer (the reader is its inverse)
  for (int k = 0; k < sim.numCameras(); ++k)
    writeEurocCameraYaml((m / ("cam" + std::to_string(k)) / "sensor.yaml").string(), sim.calibration(), k);
  writeEurocImuYaml((m / "imu0" / "sensor.yaml").string(), sim.calibration());

  // tags ground truth, written once
  {
    OutFile t((m / "tags_groundtruth" / "data.csv").string());
    t.write("#id,family,size [m],p_WT_x [m],p_WT_y [m],p_WT_z [m],q_WT_w [],q_WT_x [],q_WT_y [],q_WT_z []\n");
    for (const TagInfo& tag : sim.tags()) {
      std::string row = std::to_string(tag.id) + "," + tag.family + "," + num(tag.size);
      appendVec(row, tag.T_world_tag.p);
      appendQuatWxyz(row, tag.T_world_tag.q);
      t.write(row + "\n");
    }
    t.close();
  }

  // streamed CSVs with their headers
  for (int k = 0; k < sim.numCameras(); ++k) {
    const fs::path cam = m / ("cam" + std::to_string(k));
    files_->cam_data_dir.push_back((cam / "data").string());
    files_->cam_csv.emplace_back((cam / "data.csv").string());
    files_->cam_csv.back().write("#timestamp [ns],filename\n");
    files_->cam_gt_csv.emplace_back((cam / "groundtruth.csv").string());
    files_->cam_gt_csv.back().write(
        "#timestamp [ns],t_imu [ns],p_WC_x [m],p_WC_y [m],p_WC_z [m],q_WC_w [],q_WC_x [],q_WC_y [],q_WC_z [],"
        "occluded,exposure_scale\n");
  }
  files_->imu_csv = OutFile((m / "imu0" / "data.csv").string());
  files_->imu_csv.write(
      "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
      "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n");
  files_->gt_csv = OutFile((m / "state_groundtruth_estimate0" / "data.csv").string());
  files_->gt_csv.write(
      "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
      "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
      "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n");
  files_->rates_csv = OutFile((m / "state_groundtruth_estimate0" / "body_rates.csv").string());
  files_->rates_csv.write(
      "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
      "alpha_RS_S_x [rad s^-2],alpha_RS_S_y [rad s^-2],alpha_RS_S_z [rad s^-2],"
      "a_RS_R_x [m s^-2],a_RS_R_y [m s^-2],a_RS_R_z [m s^-2],"
      "w_exact_x [rad s^-1],w_exact_y [rad s^-1],w_exact_z [rad s^-1],"
      "f_exact_x [m s^-2],f_exact_y [m s^-2],f_exact_z [m s^-2]\n");
}

// without finish() (an error, an interrupted run) the files are closed and the folder stays mav0.partial
EurocWriter::~EurocWriter() = default;

void EurocWriter::write(const SimEvent& e) {
  if (finished_) throw RuntimeFailure("EurocWriter::write after finish()");
  if (const auto* imu = std::get_if<SimImu>(&e)) {
    // measured IMU row (unless the sample was lost)
    std::string row = i64(imu->measured.t_ns);
    appendVec(row, imu->measured.gyro);
    appendVec(row, imu->measured.accel);
    if (!imu->dropped) {
      files_->imu_csv.write(row + "\n");
      ++summary_.imu_rows;
    }
    // ground truth row: pose, velocity, true biases
    const GroundTruthSample& g = imu->truth;
    row = i64(g.t_ns);
    appendVec(row, g.state.T_world_imu.p);
    appendQuatWxyz(row, g.state.T_world_imu.q);
    appendVec(row, g.state.v_world);
    appendVec(row, g.gyro_bias);
    appendVec(row, g.accel_bias);
    files_->gt_csv.write(row + "\n");
    ++summary_.gt_rows;
    // body rates and the noise-free IMU
    row = i64(g.t_ns);
    appendVec(row, g.state.omega_imu);
    appendVec(row, g.state.alpha_imu);
    appendVec(row, g.state.a_world);
    appendVec(row, imu->exact.gyro);
    appendVec(row, imu->exact.accel);
    files_->rates_csv.write(row + "\n");
    return;
  }
  const auto& f = std::get<SimFrame>(e);
  if (f.dropped) {
    if (f.camera == 0) ++summary_.frames_dropped;
    return;
  }
  const size_t cam = static_cast<size_t>(f.camera);
  if (f.image.empty())
    throw RuntimeFailure("EurocWriter: frame " + std::to_string(f.index) +
                         " has no image (measurement-level simulations cannot be written as EuRoC folders)");
  const std::string name = i64(f.t_cam_ns) + ".png";
  const std::string path = (fs::path(files_->cam_data_dir[cam]) / name).string();
  if (opts_.png_threads > 0) {
    png_->push(path, f.image.clone());  // own copy: the caller may reuse its buffer
  } else {
    writeFramePng(path, f.image, opts_);
  }
  files_->cam_csv[cam].write(i64(f.t_cam_ns) + "," + name + "\n");
  std::string row = i64(f.t_cam_ns) + "," + i64(f.t_imu_ns);
  appendVec(row, f.T_world_cam.p);
  appendQuatWxyz(row, f.T_world_cam.q);
  row += std::string(",") + (f.occluded ? "1" : "0") + "," + num(f.exposure_scale);
  files_->cam_gt_csv[cam].write(row + "\n");
  ++summary_.frames_written;
  if (f.occluded) ++summary_.frames_occluded;
}

void EurocWriter::finish() {
  if (finished_) return;
  finished_ = true;
  const std::string png_error = png_->close();
  if (!png_error.empty()) throw RuntimeFailure(png_error);
  for (auto& f : files_->cam_csv) f.close();
  for (auto& f : files_->cam_gt_csv) f.close();
  files_->imu_csv.close();
  files_->gt_csv.close();
  files_->rates_csv.close();
  OutFile meta((fs::path(work_) / "sim_metadata.yaml").string());
  meta.write(metadataYaml(sim_, summary_, opts_));
  meta.close();
  std::error_code ec;
  fs::rename(work_, mav0_, ec);
  if (ec) throw RuntimeFailure("cannot rename " + work_ + " to " + mav0_ + ": " + ec.message());
}

EurocWriteSummary writeEurocDataset(Simulator& sim, const std::string& out_dir, const EurocWriterOptions& opts,
                                    const std::function<void(int64_t, int64_t)>& progress) {
  EurocWriter w(out_dir, sim, opts);
  const int64_t total = sim.numEvents();
  while (auto e = sim.next()) {
    w.write(*e);
    if (progress) progress(sim.eventsDone(), total);
  }
  w.finish();
  return w.summary();
}

}  // namespace tagvio::sim
