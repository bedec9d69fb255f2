#include "tagvio/pipeline.hpp"

#include <algorithm>
#include <chrono>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <future>
#include <memory>
#include <mutex>
#include <sstream>
#include <thread>

#include <yaml-cpp/yaml.h>

#include "tagvio/core/csv.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/out_file.hpp"
#include "tagvio/core/yaml_check.hpp"
#include "tagvio/core/progress.hpp"
#include "tagvio/frontend/pnp.hpp"
#include "tagvio/frontend/tag_family.hpp"

namespace tagvio {
namespace {

using Clock = std::chrono::steady_clock;

// the extrinsics check: the checking filter's prior on T_imu_cam [rad, m] (a calibration a few degrees or
// centimetres off is within it; the rotation error it warns about: health.cpp)
constexpr double kExtrinsicCheckSigmaRot = 0.05, kExtrinsicCheckSigmaPos = 0.01;
// the check settles once its sigma is this small [deg]: a rotation error at the warning angle is then 20 sigma out
// (renders: 2-6 s; the real EuRoC recording: 2.5 s, where the estimate still wanders by 0.2 deg after it, at a
// sigma of 0.005-0.025 deg)
constexpr double kExtrinsicCheckSettledDeg = 0.05;
double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// Detection on its own thread, in the order frames are submitted: while the filter takes frame k, the detector works
// on frame k+1 (what the detector finds does not depend on the filter). One TagDetector, made on the first image and
// used only by this thread (it is not thread-safe); its errors reach the caller through the future.
class DetectionWorker {
 public:
  /// `calib`: the rig, whose cameras' distortion the detector's corner re-fits undo
  DetectionWorker(DetectorConfig cfg, const Calibration& calib) : cfg_(std::move(cfg)) {
    for (int k = 0; k < calib.numCameras(); ++k) cameras_.push_back(calib.cameraCalibration(k).camera);
  }
  ~DetectionWorker() {
    if (!thread_.joinable()) return;
    {
      std::lock_guard<std::mutex> lock(m_);
      stop_ = true;
    }
    cv_.notify_one();
    thread_.join();
  }
  DetectionWorker(const DetectionWorker&) = delete;
  DetectionWorker& operator=(const DetectionWorker&) = delete;

  /// `camera`: the index of the image's camera in the rig
  std::future<std::vector<TagDetection>> submit(cv::Mat image, int camera) {
    if (camera < 0 || camera >= static_cast<int>(cameras_.size()))
      throw ConfigError("a frame of camera " + std::to_string(camera) + ", but the calibration has " +
                        std::to_string(cameras_.size()) + " camera(s)");
    Job job{std::move(image), camera, {}};
    auto fut = job.done.get_future();
    {
      std::lock_guard<std::mutex> lock(m_);
      jobs_.push_back(std::move(job));
    }
    if (!thread_.joinable()) thread_ = std::thread([this] { work(); });
    cv_.notify_one();
    return fut;
  }
  /// time spent detecting [s]; read once the last future has been waited for
  double busySeconds() const {
    std::lock_guard<std::mutex> lock(m_);
    return busy_s_;
  }

 private:
  struct Job {
    cv::Mat image;
    int camera = 0;
    std::promise<std::vector<TagDetection>> done;
  };
  void work() {
    for (;;) {
      Job job;
      {
        std::unique_lock<std::mutex> lock(m_);
        cv_.wait(lock, [this] { return stop_ || !jobs_.empty(); });
        if (stop_) return;  // jobs left behind are abandoned with the run
        job = std::move(jobs_.front());
        jobs_.pop_front();
      }
      const auto t0 = Clock::now();
      try {
        if (!detector_) detector_ = std::make_unique<TagDetector>(cfg_);
        auto dets = detector_->detect(job.image, &cameras_[static_cast<size_t>(job.camera)]);
        addBusy(seconds(Clock::now() - t0));
        job.done.set_value(std::move(dets));
      } catch (...) {
        addBusy(seconds(Clock::now() - t0));
        job.done.set_exception(std::current_exception());
      }
    }
  }
  void addBusy(double s) {
    std::lock_guard<std::mutex> lock(m_);
    busy_s_ += s;
  }

  DetectorConfig cfg_;
  std::vector<CameraModel> cameras_;
  std::unique_ptr<TagDetector> detector_;
  mutable std::mutex m_;
  std::condition_variable cv_;
  std::deque<Job> jobs_;
  bool stop_ = false;
  double busy_s_ = 0;
  std::thread thread_;  // last: started after everything it uses exists, joined first
};

// The extrinsics check's result: the angle between the checking filter's camera-IMU rotation and the
// calibration's, and its sigma along that axis [deg]; false (nothing written) before that filter has started.
bool checkedRotation(const TagEkf& checker, const Calibration& calib, double* deg, double* sigma_deg) {
  if (!checker.initialised()) return false;
  const ekf::EkfState& s = checker.ekfState();
  const int o = s.x.extrinsicsIndex();
  if (o < 0) return false;
  // right perturbation, as every block: R_est = R_calib Exp(d)
  const Vec3 d = logQuat(calib.T_imu_cam.q.conjugate() * s.x.T_imu_cam().q);
  const Mat3 P = s.P.block<3, 3>(o + 3, o + 3);
  const double angle = d.norm();
  const double var = angle > 1e-12 ? d.dot(P * d) / (angle * angle) : P.trace() / 3.0;
  *deg = angle * 180.0 / M_PI;
  *sigma_deg = std::sqrt(std::max(0.0, var)) * 180.0 / M_PI;
  return true;
}

// a covariance in states.csv: row-major, each entry after a comma (writeMatrix), under the column names
// `<prefix>_<i><j>` (matrixNames)
void writeMatrix(std::FILE* f, const Eigen::MatrixXd& M) {
  for (Eigen::Index i = 0; i < M.rows(); ++i)
    for (Eigen::Index j = 0; j < M.cols(); ++j) std::fprintf(f, ",%.9g", M(i, j));
}
std::string matrixNames(const std::string& prefix, int n) {
  std::string h;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) h += "," + prefix + "_" + std::to_string(i) + std::to_string(j);
  return h;
}

void writeStateRow(std::FILE* f, const FilterState& s, const Mat6& Pp, const Mat3& Pv) {
  const Pose& T = s.T_ref_imu;
  std::fprintf(f, "%lld,%.9f,%.9f,%.9f,%.12f,%.12f,%.12f,%.12f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,"
               "%.9f,%.9f,%.9f",
               static_cast<long long>(s.t_ns), T.p.x(), T.p.y(), T.p.z(), T.q.w(), T.q.x(), T.q.y(), T.q.z(), s.v_ref.x(),
               s.v_ref.y(), s.v_ref.z(), s.body_rate.x(), s.body_rate.y(), s.body_rate.z(), s.gyro_bias.x(),
               s.gyro_bias.y(), s.gyro_bias.z(), s.accel_bias.x(), s.accel_bias.y(), s.accel_bias.z(), s.g_ref.x(),
               s.g_ref.y(), s.g_ref.z());
  writeMatrix(f, Pp);
  writeMatrix(f, Pv);
  // online calibration, when estimated: the extrinsics and their covariance, the intrinsics and their sigmas, the
  // time shift and its sigma
  if (s.extrinsics_cov.size() > 0) {
    const Pose& E = s.T_imu_cam;
    std::fprintf(f, ",%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f", E.p.x(), E.p.y(), E.p.z(), E.q.w(), E.q.x(), E.q.y(),
                 E.q.z());
    writeMatrix(f, s.extrinsics_cov);
  }
  if (s.intrinsics_sigma.size() > 0) {
    const Eigen::VectorXd k = s.camera.intrinsics();
    for (int i = 0; i < k.size(); ++i) std::fprintf(f, ",%.12g", k(i));
    for (int i = 0; i < k.size(); ++i) std::fprintf(f, ",%.6g", s.intrinsics_sigma(i));
  }
  if (s.time_offset_sigma_s >= 0.0) std::fprintf(f, ",%.9g,%.6g", s.time_offset_s, s.time_offset_sigma_s);
  if (s.tag_scale_sigma >= 0.0) std::fprintf(f, ",%.9g,%.6g", s.tag_scale, s.tag_scale_sigma);
  std::fputc('\n', f);
}

// names of the intrinsics vector (CameraModel::intrinsics())
std::vector<std::string> intrinsicNames(const CameraModel& cam) {
  std::vector<std::string> n = {"fx", "fy", "cx", "cy"};
  for (size_t i = 0; i < cam.coeffs.size(); ++i) n.push_back("dist_" + std::to_string(i));
  return n;
}

std::string statesHeader(const FilterConfig& cfg, const CameraModel& cam) {
  std::string h = "#t_ns,p_x,p_y,p_z,q_w,q_x,q_y,q_z,v_x,v_y,v_z,w_x,w_y,w_z,bg_x,bg_y,bg_z,ba_x,ba_y,ba_z,g_x,g_y,g_z";
  h += matrixNames("Ppose", 6) + matrixNames("Pvel", 3);
  if (cfg.extrinsics.estimate) h += ",ic_p_x,ic_p_y,ic_p_z,ic_q_w,ic_q_x,ic_q_y,ic_q_z" + matrixNames("Pext", 6);
  if (cfg.intrinsics.estimate) {
    for (const auto& n : intrinsicNames(cam)) h += "," + n;
    for (const auto& n : intrinsicNames(cam)) h += ",sigma_" + n;
  }
  if (cfg.time_offset.estimate) h += ",timeshift_cam_imu,sigma_timeshift_cam_imu";
  if (cfg.tag_size.estimate) h += ",tag_size_scale,sigma_tag_size_scale";
  return h;
}

std::string jsonEscape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) < 0x20) {
      o += ' ';
      continue;
    }
    o += c;
  }
  return o;
}

// a JSON number, or null where there is none (a mean over no updates): JSON has no NaN
std::string jsonNumber(double v) {
  if (!std::isfinite(v)) return "null";
  char b[32];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}

// the online calibration's final values and sigmas, when estimated (else nothing)
std::string calibrationJson(const RunResult& r) {
  if (!r.final_state) return "";
  const FilterState& s = *r.final_state;
  std::string j;
  auto list = [](const Eigen::VectorXd& v) {
    std::string o = "[";
    for (int i = 0; i < v.size(); ++i) o += (i ? ", " : "") + jsonNumber(v(i));
    return o + "]";
  };
  if (s.extrinsics_cov.size() > 0) {
    const Pose& E = s.T_imu_cam;
    const Eigen::VectorXd sd = s.extrinsics_cov.diagonal().cwiseSqrt();
    const Eigen::MatrixXd cov_rows = s.extrinsics_cov.transpose();  // row-major, as states.csv
    const Eigen::VectorXd cov = cov_rows.reshaped();
    j += "  \"extrinsics\": {\"T_imu_cam\": {\"p\": " + list(E.p) + ", \"q_wxyz\": " +
         list(Eigen::Vector4d(E.q.w(), E.q.x(), E.q.y(), E.q.z())) + "}, \"sigma_p_m\": " + list(sd.head<3>()) +
         ", \"sigma_theta_rad\": " + list(sd.tail<3>()) + ", \"cov\": " + list(cov) + "},\n";
  }
  if (s.intrinsics_sigma.size() > 0) {
    std::string names = "[";
    for (const auto& n : intrinsicNames(s.camera)) names += (names.size() > 1 ? ", \"" : "\"") + n + "\"";
    j += "  \"intrinsics\": {\"names\": " + names + "], \"values\": " + list(s.camera.intrinsics()) +
         ", \"sigma\": " + list(s.intrinsics_sigma) + "},\n";
  }
  if (s.time_offset_sigma_s >= 0.0)
    j += "  \"timeshift_cam_imu\": {\"value_s\": " + jsonNumber(s.time_offset_s) +
         ", \"sigma_s\": " + jsonNumber(s.time_offset_sigma_s) + "},\n";
  if (s.tag_scale_sigma >= 0.0)
    j += "  \"tag_size\": {\"scale\": " + jsonNumber(s.tag_scale) + ", \"sigma\": " + jsonNumber(s.tag_scale_sigma) +
         "},\n";
  return j;
}

void writeSummaryTo(const std::string& path, const RunResult& r);

// summary.json of a run that has not ended: written first, so that a run that cannot write its final summary (a full
// disk) still leaves its outputs marked
void writeRunningSummary(const std::string& path, const std::string& source) {
  OutFile f(path);
  std::fprintf(f.f, "{\n  \"source\": \"%s\",\n  \"complete\": false,\n  \"end\": \"%s\"\n}\n",
               jsonEscape(source).c_str(), "running, or ended before it could write its summary");
  f.close();
}

// the final summary.json, written next to it and renamed over it when complete (the running one stays otherwise)
void writeSummary(const std::string& path, const RunResult& r) {
  const std::string tmp = path + ".tmp";
  writeSummaryTo(tmp, r);
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw RuntimeFailure("cannot write " + path + ": " + ec.message());
}

std::string jsonIds(const std::vector<int>& ids) {
  std::string s;
  for (int id : ids) s += (s.empty() ? "" : ", ") + std::to_string(id);
  return s;
}

// summary.json's `time_lag`, `rate_rotation_fit`, `tag_size_scale`, `imu_noise` and `health` (each check: name,
// value, limit, ok, warning)
std::string healthJson(const RunResult& r) {
  const auto& l = r.time_lag;
  std::string j = "  \"time_lag\": ";
  j += l.valid ? "{\"s\": " + jsonNumber(l.lag_s) + ", \"sigma_s\": " + jsonNumber(l.sigma_s) +
                     ", \"pairs\": " + std::to_string(l.pairs) +
                     ", \"residual_radps\": " + jsonNumber(l.residual_radps) +
                     ", \"excitation_radps2\": " + jsonNumber(l.excitation_radps2) + "}"
               : std::string("null");
  // the camera-IMU rotation fitted to the same rate pairs, against the calibration's
  j += ",\n  \"rate_rotation_fit\": ";
  if (l.valid && l.rotation_valid) {
    const Eigen::Quaterniond q(l.R_imu_cam_fit);
    j += "{\"from_calibration_deg\": " + jsonNumber(l.rotation_error_deg) + ", \"q_imu_cam_wxyz\": [" +
         jsonNumber(q.w()) + ", " + jsonNumber(q.x()) + ", " + jsonNumber(q.y()) + ", " + jsonNumber(q.z()) + "]}";
  } else {
    j += "null";
  }
  const auto& z = r.size_scale;
  j += ",\n  \"tag_size_scale\": ";
  j += z.valid ? "{\"scale\": " + jsonNumber(z.scale) + ", \"sigma\": " + jsonNumber(z.sigma) + ", \"tag\": " +
                     std::to_string(z.id) + ", \"views\": " + std::to_string(z.views) +
                     ", \"excitation_m\": " + jsonNumber(z.excitation_m) + "}"
               : std::string("null");
  const auto& m = r.imu_noise;
  j += ",\n  \"imu_noise\": ";
  j += m.valid ? "{\"gyro_density\": " + jsonNumber(m.gyro_density) + ", \"accel_density\": " +
                     jsonNumber(m.accel_density) + ", \"samples\": " + std::to_string(m.samples) + "}"
               : std::string("null");
  j += ",\n  \"health\": [";
  for (size_t i = 0; i < r.health.size(); ++i) {
    const HealthCheck& c = r.health[i];
    j += std::string(i ? ",\n" : "\n") + "    {\"name\": \"" + c.name + "\", \"value\": " + jsonNumber(c.value) +
         ", \"limit\": " + jsonNumber(c.limit) + ", \"ok\": " + (c.ok ? "true" : "false") + ", \"symptom\": " +
         (c.symptom ? "true" : "false") + ", \"warning\": \"" + jsonEscape(c.warning) + "\"}";
  }
  j += r.health.empty() ? "],\n" : "\n  ],\n";
  return j;
}

void writeSummaryTo(const std::string& path, const RunResult& r) {
  OutFile f(path);
  const auto& c = r.counters;
  std::fprintf(f.f,
               "{\n  \"source\": \"%s\",\n  \"reference_tag\": %d,\n  \"frames\": %ld,\n  \"frames_with_detections\": %ld,\n"
               "  \"detections\": %ld,\n  \"imu_samples\": %ld,\n  \"tags\": %zu,\n  \"updates_accepted\": %ld,\n"
               "  \"outliers_gated\": %ld,\n  \"reinitialisations\": %ld,\n  \"frames_skipped\": %ld,\n"
               "  \"disabled_tags\": [%s],\n  \"tags_out\": [%s],\n  \"duplicated_ids\": [%s],\n  \"extrinsic_rotation_check\": %s,\n"
               "  \"mean_nis\": %s,\n  \"states\": %zu,\n  \"start_time_s\": %s,\n  \"anchor_views\": %ld,\n"
               "  \"best_anchor_rot_sigma_rad\": %s,\n  \"anchor_wait_expired\": %s,\n"
               "  \"corner_noise\": {\"scale\": %s, \"measured_px\": %s, \"views\": %ld},\n"
               "%s%s"
               "  \"time_s\": {\"detection\": %.6f, \"filter\": %.6f, \"wait_detection\": %.6f, \"read\": %.6f, \"total\": %.6f},\n  \"failure\": \"%s\",\n"
               "  \"complete\": %s,\n  \"end\": \"%s\"\n}\n",
               jsonEscape(r.source).c_str(), r.reference_tag, c.frames, c.frames_with_detections, c.detections,
               c.imu_samples, r.map.tags.size(), c.updates_accepted, c.outliers_gated, c.reinitialisations,
               c.frames_skipped, jsonIds(r.disabled_tags).c_str(), jsonIds(r.tags_out).c_str(),
               jsonIds(r.duplicated_ids).c_str(),
               r.extrinsic_rotation_deg < 0 ? "null"
                                            : ("{\"deg\": " + jsonNumber(r.extrinsic_rotation_deg) + ", \"sigma_deg\": " +
                                               jsonNumber(r.extrinsic_rotation_sigma_deg) + ", \"settled_s\": " +
                                               (r.extrinsic_check_settled_s < 0 ? std::string("null")
                                                                                : jsonNumber(r.extrinsic_check_settled_s)) +
                                               "}").c_str(),
               jsonNumber(r.meanNis()).c_str(), static_cast<size_t>(r.n_states),
               jsonNumber(c.start_t_ns < 0 || r.first_frame_t_ns < 0
                              ? -1.0
                              : static_cast<double>(c.start_t_ns - r.first_frame_t_ns) * 1e-9)
                   .c_str(),
               c.anchor_views, jsonNumber(c.best_anchor_rot_sigma).c_str(), c.anchor_wait_expired ? "true" : "false",
               jsonNumber(c.corner_noise_scale).c_str(), jsonNumber(c.corner_noise_px).c_str(), c.corner_noise_views,
               calibrationJson(r).c_str(), healthJson(r).c_str(), r.time_detect_s, r.time_filter_s,
               r.time_wait_detection_s, r.time_read_s,
               r.time_total_s, jsonEscape(r.failure).c_str(), r.complete ? "true" : "false",
               jsonEscape(r.complete ? "end of the source" : r.end_reason).c_str());
  f.close();
}

}  // namespace

namespace {
// the median of the first intervals between frames [s] (0 with fewer than two frames)
double medianPeriod(std::vector<int64_t> dt) {
  if (dt.empty()) return 0.0;
  std::nth_element(dt.begin(), dt.begin() + static_cast<long>(dt.size() / 2), dt.end());
  return static_cast<double>(dt[dt.size() / 2]) * 1e-9;
}
}  // namespace

std::string RunResult::startupReport(const FilterConfig& cfg) const {
  const auto& c = counters;
  char buf[768];
  const double t0 = first_frame_t_ns < 0 ? 0.0 : static_cast<double>(first_frame_t_ns) * 1e-9;
  if (c.start_t_ns >= 0) {
    // why it waited after the first detection, if it did (more than a frame period later)
    const double first_det = first_detection_t_ns < 0 ? -1.0 : static_cast<double>(first_detection_t_ns) * 1e-9 - t0;
    const double start = static_cast<double>(c.start_t_ns) * 1e-9 - t0;
    std::string why;
    if (c.anchor_wait_expired) {
      why = " (no anchor view below startup.anchor_max_rot_sigma within startup.anchor_max_wait_s: started from a view "
            "within 1.5x (doubled per further wait) of the best attitude sigma seen)";
    } else if (first_det >= 0 && start > first_det + cfg.startup.window_s + 1.5 * frame_period_s) {
      // (the batch window, if any, is expected: a wait beyond it is for the anchor view)
      char w[400];
      std::snprintf(w, sizeof w,
                    ": waited %.2f s after the first detection for an anchor view whose two planar-pose solutions differ "
                    "by at least new_tags.pnp_ambiguity_px (%.2g px)%s%s",
                    start - first_det - cfg.startup.window_s, cfg.new_tags.pnp_ambiguity_px,
                    cfg.startup.anchor_max_rot_sigma < 1.0 ? ", with a PnP attitude sigma below startup.anchor_max_rot_sigma" : "",
                    cfg.startup.window_s > 0 ? ", then the startup.window_s window of views" : "");
      why = w;
    } else if (cfg.startup.window_s > 0 && first_det >= 0) {
      char w[200];
      std::snprintf(w, sizeof w, ", after the startup.window_s batch window of views (%.2g s)", cfg.startup.window_s);
      why = w;
    }
    std::snprintf(buf, sizeof buf, "started %.3f s after the first frame, reference tag %d%s", start, reference_tag,
                  why.c_str());
  } else if (c.anchor_views == 0) {
    std::snprintf(buf, sizeof buf,
                  "WARNING: the filter never started: no unambiguous view of an eligible anchor tag (tags.reference_id %d; "
                  "a tag too small or too far to tell its two planar-pose solutions apart, or none detected)",
                  cfg.tags.reference_id);
  } else {
    std::snprintf(buf, sizeof buf,
                  "WARNING: the filter never started: %ld anchor views, the best with PnP attitude sigma %.4f rad, none "
                  "below startup.anchor_max_rot_sigma %.4f rad; raise it or set startup.anchor_max_wait_s (now %.3g s)",
                  c.anchor_views, c.best_anchor_rot_sigma, cfg.startup.anchor_max_rot_sigma, cfg.startup.anchor_max_wait_s);
  }
  return buf;
}

namespace {
constexpr size_t kProbeImages = 8;  // the first images kept for the family probe

// no tag of the configured families in the first images: which other family finds the most there ("" if none)
std::pair<std::string, long> probeFamilies(const std::vector<cv::Mat>& images, const DetectorConfig& cfg) {
  std::pair<std::string, long> best{"", 0};
  const std::vector<std::string> have = detectorFamilies(cfg);
  for (const char* f : {"tag36h11", "tag25h9", "tag16h5", "aprilgrid"}) {
    if (std::find(have.begin(), have.end(), f) != have.end()) continue;
    DetectorConfig c = cfg;
    c.family = f;
    TagDetector d(c);
    long n = 0;
    for (const cv::Mat& img : images) n += static_cast<long>(d.detect(img).size());
    if (n > best.second) best = {f, n};
  }
  return best;
}

}  // namespace

std::vector<std::string> RunResult::warnings() const {
  std::vector<std::string> w;
  const auto list = jsonIds;
  if (!disabled_tags.empty()) {
    std::vector<int> back;
    for (int id : disabled_tags)
      if (std::find(tags_out.begin(), tags_out.end(), id) == tags_out.end()) back.push_back(id);
    w.push_back("WARNING: tag(s) " + list(disabled_tags) +
                " taken out of the map: the other tags outvoted them again and again (update.max_tag_reinitialisations)" +
                (tags_out.empty() ? std::string() : "; still out at the end: " + list(tags_out)) +
                (back.empty() ? std::string() : "; back in the map once their views agreed again: " + list(back)) +
                "; check their configured size, that they are fixed, and that no id is printed twice");
  }
  if (!duplicated_ids.empty())
    w.push_back("WARNING: id(s) " + list(duplicated_ids) +
                " detected twice in one frame: two printed tags share an id, and those detections were not used");
  // a measured cause explains the symptoms it brings (a wrong tag size also gates updates): those are not printed
  const bool cause =
      std::any_of(health.begin(), health.end(), [](const HealthCheck& c) { return !c.ok && !c.symptom; });
  for (const HealthCheck& c : health)
    if (!c.ok && !(cause && c.symptom)) w.push_back(c.warning);
  return w;
}

double RunResult::meanNis() const { return nis_count ? nis_sum / static_cast<double>(nis_count) : std::nan(""); }

DetectorConfig parseDetectorConfig(const std::string& yaml_text, const std::string& source_name) {
  DetectorConfig d;
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw InputError(source_name, e.mark.line + 1, std::string("malformed YAML: ") + e.msg);
  }
  rejectDuplicateKeys(root, source_name);
  if (!root.IsMap() || !root["detector"]) return d;
  const YAML::Node n = root["detector"];
  if (!n.IsMap()) throw InputError(source_name, n.Mark().line + 1, "`detector` must be a map");
  for (const auto& kv : n) {
    const std::string key = kv.first.as<std::string>();
    const long line = kv.second.Mark().line + 1;
    try {
      if (key == "family") {
        // one family, or a list of them (detector.hpp: ids of the k-th offset by kFamilyIdStride)
        if (kv.second.IsSequence()) {
          d.family.clear();
          for (const auto& f : kv.second) d.family += (d.family.empty() ? "" : ",") + f.as<std::string>();
        } else {
          d.family = kv.second.as<std::string>();
        }
        try {
          DetectorConfig check;
          check.family = d.family;
          validateDetectorConfig(check);
        } catch (const ConfigError& e) {
          throw InputError(source_name, line, e.what());
        }
      }
      else if (key == "quad_decimate") d.quad_decimate = kv.second.as<double>();
      else if (key == "quad_sigma") d.quad_sigma = kv.second.as<double>();
      else if (key == "refine_edges") d.refine_edges = kv.second.as<bool>();
      else if (key == "subpixel_edges") d.subpixel_edges = kv.second.as<bool>();
      else if (key == "threads") d.threads = kv.second.as<int>();
      else if (key == "max_hamming") d.max_hamming = kv.second.as<int>();
      else if (key == "min_decision_margin") d.min_decision_margin = kv.second.as<double>();
      else if (key == "max_edge_offset_px") d.max_edge_offset_px = kv.second.as<double>();
      else if (key == "grid_spacing") d.grid_spacing = kv.second.as<double>();
      else throw InputError(source_name, line, "unknown detector key `" + key + "`");
      validateDetectorConfig(d);
    } catch (const ConfigError& e) {
      throw InputError(source_name, line, e.what());
    } catch (const YAML::Exception& e) {
      throw InputError(source_name, line, "bad value for detector key `" + key + "`: " + e.msg);
    }
  }
  return d;
}

void loadRunConfig(const std::string& path, RunOptions& opts) {
  std::ifstream in(path);
  if (!in) throw InputError(path, 0, "cannot read config file");
  std::stringstream ss;
  ss << in.rdbuf();
  opts.filter = parseFilterConfig(ss.str(), path);
  opts.detector = parseDetectorConfig(ss.str(), path);
  // a sectioned file has only the two sections a run reads (a misspelt one would be ignored silently)
  const YAML::Node root = YAML::Load(ss.str());
  if (root.IsMap() && (root["filter"] || root["detector"]))
    for (const auto& kv : root) {
      const std::string name = kv.first.as<std::string>();
      if (name != "filter" && name != "detector")
        throw InputError(path, kv.first.Mark().line + 1, "unknown section `" + name + "` (sections: filter, detector)");
    }
}

RunResult runEstimator(SensorSource& source, const RunOptions& opts) {
  const auto t_start = Clock::now();
  RunResult res;
  res.source = source.describe();
  const Calibration& calib = source.calibration();
  TagEkf ekf(calib, opts.filter);
  if (opts.map_prior) ekf.loadMap(*opts.map_prior, opts.map_mode);
  // the extrinsics check: the same filter with the camera-IMU transform in its state
  std::optional<TagEkf> checker;
  if (opts.check_extrinsics && !opts.detect_only && !opts.filter.extrinsics.estimate) {
    FilterConfig c = opts.filter;
    c.extrinsics.estimate = true;
    c.extrinsics.sigma_rot = kExtrinsicCheckSigmaRot;
    c.extrinsics.sigma_pos = kExtrinsicCheckSigmaPos;
    checker.emplace(calib, c);
    if (opts.map_prior) checker->loadMap(*opts.map_prior, opts.map_mode);
  }
  // the time-lag check (vision vs gyro rates) and, while nothing is detected, the first images for a family probe
  RateLagMeter lag_meter(calib.T_imu_cam.R());
  SizeScaleMeter scale_meter(calib.T_imu_cam);
  ImuNoiseMeter noise_meter;
  std::vector<cv::Mat> probe_images;
  // a failure of the checking filter ends the check, not the run
  auto check = [&](const auto& feed) {
    if (!checker) return;
    try {
      feed(*checker);
    } catch (const RuntimeFailure&) {
      checker.reset();
    }
  };

  // outputs
  std::unique_ptr<OutFile> tum, states, imu_rate, updates, frames, tags_time;
  if (!opts.out_dir.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(opts.out_dir, ec);
    if (ec) throw InputError(opts.out_dir, 0, "cannot create output directory: " + ec.message());
    tum = std::make_unique<OutFile>(opts.out_dir + "/trajectory.tum");
    std::fprintf(tum->f, "# timestamp tx ty tz qx qy qz qw  (IMU pose in the reference-tag frame)\n");
    states = std::make_unique<OutFile>(opts.out_dir + "/states.csv");
    std::fprintf(states->f, "%s\n", statesHeader(opts.filter, calib.camera).c_str());
    updates = std::make_unique<OutFile>(opts.out_dir + "/updates.csv");
    std::fprintf(updates->f, "#t_ns,tag_id,nis,accepted,reinitialised\n");
    frames = std::make_unique<OutFile>(opts.out_dir + "/frames.csv");
    std::fprintf(frames->f, "#t_ns,detections,updates_accepted,tag_ids\n");
    writeRunningSummary(opts.out_dir + "/summary.json", res.source);
    tags_time = std::make_unique<OutFile>(opts.out_dir + "/tags_over_time.csv");
    std::fprintf(tags_time->f, "#t_ns,id,p_x,p_y,p_z,q_w,q_x,q_y,q_z,sigma_p,sigma_theta\n");
    if (opts.imu_rate_output) {
      imu_rate = std::make_unique<OutFile>(opts.out_dir + "/imu_rate.csv");
      std::fprintf(imu_rate->f, "#t_ns,p_x,p_y,p_z,q_w,q_x,q_y,q_z,v_x,v_y,v_z,w_x,w_y,w_z\n");
    }
  }

  // one frame in RunResult (its times, and with keep_history its row) and in frames.csv
  std::vector<int64_t> first_intervals;  // for RunResult::frame_period_s
  FilterCounters detected;               // the frame counts of a detection-only run
  int64_t last_frame_t = -1;
  auto frameRow = [&](int64_t t, const std::vector<TagDetection>& dets, int accepted) {
    if (opts.keep_history) res.frames.emplace_back(t, static_cast<int>(dets.size()));
    if (res.first_frame_t_ns < 0) res.first_frame_t_ns = t;
    if (res.first_detection_t_ns < 0 && !dets.empty()) res.first_detection_t_ns = t;
    if (last_frame_t >= 0 && first_intervals.size() < 256) first_intervals.push_back(t - last_frame_t);
    last_frame_t = t;
    if (opts.detect_only) {
      ++detected.frames;
      detected.frames_with_detections += dets.empty() ? 0 : 1;
      detected.detections += static_cast<long>(dets.size());
    }
    if (!frames) return;
    std::fprintf(frames->f, "%lld,%zu,%d,", static_cast<long long>(t), dets.size(), accepted);
    for (size_t i = 0; i < dets.size(); ++i) std::fprintf(frames->f, i ? " %d" : "%d", dets[i].id);
    std::fputc('\n', frames->f);
  };

  // events in the source's order, each frame with its detections (given, or coming from the detection thread)
  struct Pending {
    SensorEvent ev;
    std::optional<std::future<std::vector<TagDetection>>> dets;
  };
  DetectionWorker detection(opts.detector, calib);
  std::deque<Pending> pending;
  int frames_pending = 0;
  bool exhausted = false;

  std::vector<TagDetection> group_dets;  // the frame set being gathered
  int64_t group_t = 0;
  int group_frames = 0;
  // cam0's largest tags of a frame: their PnP poses (both planar solutions) into the time-lag and size checks
  auto feedHealthMeters = [&](int64_t t_imu, const std::vector<TagDetection>& dets) {
    constexpr size_t kTagsPerFrame = 4;
    if (!lag_meter.accepts(t_imu) && !scale_meter.accepts(t_imu)) return;  // past their first minute
    std::vector<std::pair<double, const TagDetection*>> by_size;
    for (const TagDetection& d : dets)
      if (d.camera == 0) by_size.emplace_back(-ekf::tagSidePx(d.corners_px), &d);
    std::sort(by_size.begin(), by_size.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    for (size_t i = 0; i < std::min(kTagsPerFrame, by_size.size()); ++i) {
      const TagDetection& d = *by_size[i].second;
      std::vector<Mat3> R;
      std::vector<Pose> T;
      for (const PnpSolution& p : solveTagPnp(d.corners_px, opts.filter.tags.sizeOf(d.id), calib.camera, 1.0)) {
        R.push_back(p.T_cam_tag.R());
        T.push_back(p.T_cam_tag);
      }
      lag_meter.addView(t_imu, d.id, R);
      scale_meter.addView(t_imu, d.id, T);
    }
  };
  // one frame set (every camera's frame of one time) through the filter and into the outputs
  auto flushGroup = [&]() {
    if (group_frames == 0) return;
    const int64_t t_imu = group_t;
    const std::vector<TagDetection> dets = std::move(group_dets);
    group_dets.clear();
    group_frames = 0;
    if (opts.detect_only) {
      frameRow(t_imu, dets, 0);
      return;
    }
    const auto t1 = Clock::now();
    ekf.addFrame(t_imu, dets);
    check([&](TagEkf& k) { k.addFrame(t_imu, dets); });
    // once settled, the check's result is kept and its filter dropped: it would double the filter's cost
    if (checker && checkedRotation(*checker, calib, &res.extrinsic_rotation_deg, &res.extrinsic_rotation_sigma_deg) &&
        res.extrinsic_rotation_sigma_deg <= kExtrinsicCheckSettledDeg) {
      res.extrinsic_check_settled_s =
          static_cast<double>(t_imu - (res.first_frame_t_ns < 0 ? t_imu : res.first_frame_t_ns)) * 1e-9;
      checker.reset();
    }
    res.time_filter_s += seconds(Clock::now() - t1);
    feedHealthMeters(t_imu, dets);
    if (opts.on_frame) opts.on_frame(ekf, t_imu);
    int accepted = 0;
    for (const auto& u : ekf.lastUpdates()) {
      if (opts.keep_history) res.updates.push_back(u);
      accepted += u.accepted ? 1 : 0;
      if (u.accepted) {
        res.nis_sum += u.nis;
        ++res.nis_count;
      }
      if (updates)
        std::fprintf(updates->f, "%lld,%d,%.6g,%d,%d\n", static_cast<long long>(u.t_ns), u.tag_id, u.nis,
                     u.accepted ? 1 : 0, u.reinitialised ? 1 : 0);
    }
    frameRow(t_imu, dets, accepted);
    if (!ekf.initialised()) return;
    const FilterState& s = ekf.stateAtLastFrame();
    const Mat6 Pp = ekf.poseCovariance();
    const Mat3 Pv = ekf.velocityCovariance();
    EstState e;
    e.t_ns = s.t_ns;
    e.T_ref_imu = s.T_ref_imu;
    e.v_ref = s.v_ref;
    e.omega_imu = s.body_rate;
    e.bg = s.gyro_bias;
    e.ba = s.accel_bias;
    e.g_ref = s.g_ref;
    e.P_pose = Pp;
    e.P_vel = Pv;
    ++res.n_states;
    if (opts.on_state) opts.on_state(e, ekf.referenceTagId());
    if (opts.keep_history) res.states.push_back(e);
    if (tum) {
      const Pose& T = s.T_ref_imu;
      std::fprintf(tum->f, "%.9f %.9f %.9f %.9f %.12f %.12f %.12f %.12f\n", s.t_ns * 1e-9, T.p.x(), T.p.y(), T.p.z(),
                   T.q.x(), T.q.y(), T.q.z(), T.q.w());
      writeStateRow(states->f, s, Pp, Pv);
      // every estimated tag after this frame (the paper's tag-convergence figures)
      for (int id : ekf.tagIds()) {
        const auto T = ekf.tagPose(id);
        const auto P = ekf.tagCovariance(id);
        if (!T || !P) continue;
        std::fprintf(tags_time->f, "%lld,%d,%.9f,%.9f,%.9f,%.12f,%.12f,%.12f,%.12f,%.6g,%.6g\n",
                     static_cast<long long>(s.t_ns), id, T->p.x(), T->p.y(), T->p.z(), T->q.w(), T->q.x(), T->q.y(),
                     T->q.z(), std::sqrt(P->topLeftCorner<3, 3>().trace()), std::sqrt(P->bottomRightCorner<3, 3>().trace()));
      }
    }
  };

  // one IMU sample through the filter(s) and into imu_rate.csv
  auto processImu = [&](const ImuSample& imu) {
    if (opts.detect_only) return;
    lag_meter.addGyro(imu.t_ns, imu.gyro);
    scale_meter.addImu(imu.t_ns, imu.gyro, imu.accel);
    noise_meter.add(imu.t_ns, imu.gyro, imu.accel);
    const auto t0 = Clock::now();
    ekf.addImu(imu);
    check([&](TagEkf& k) { k.addImu(imu); });
    res.time_filter_s += seconds(Clock::now() - t0);
    if (opts.on_imu && ekf.initialised()) opts.on_imu(ekf);
    if (imu_rate && ekf.initialised()) {
      const FilterState s = ekf.state();
      const Pose& T = s.T_ref_imu;
      std::fprintf(imu_rate->f, "%lld,%.9f,%.9f,%.9f,%.12f,%.12f,%.12f,%.12f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f\n",
                   static_cast<long long>(s.t_ns), T.p.x(), T.p.y(), T.p.z(), T.q.w(), T.q.x(), T.q.y(), T.q.z(),
                   s.v_ref.x(), s.v_ref.y(), s.v_ref.z(), s.body_rate.x(), s.body_rate.y(), s.body_rate.z());
    }
  };
  // one camera frame: its detections join the frame set of its instant
  auto processFrame = [&](Pending& p) {
    const auto& frame = std::get<CameraFrame>(p.ev);
    const int64_t t_imu = eventTimeNs(p.ev, calib);
    std::vector<TagDetection> dets;
    if (frame.detections) {
      dets = *frame.detections;
    } else if (p.dets) {
      const auto t0 = Clock::now();
      dets = p.dets->get();
      res.time_wait_detection_s += seconds(Clock::now() - t0);
    }
    for (TagDetection& d : dets) d.camera = frame.camera;
    // the frames of the rig's cameras taken at one time go to the filter together
    if (group_frames > 0 && t_imu != group_t) flushGroup();
    group_t = t_imu;
    group_dets.insert(group_dets.end(), dets.begin(), dets.end());
    if (++group_frames >= calib.numCameras()) flushGroup();
  };
  // one event through the filter and into the outputs
  auto process = [&](Pending& p) {
    if (const auto* imu = std::get_if<ImuSample>(&p.ev)) {
      flushGroup();
      processImu(*imu);
    } else {
      processFrame(p);
    }
  };

  ProgressBar bar(source.sizeHint(), "run", opts.progress ? -1 : 0);
  long events = 0;
  std::exception_ptr input_error;
  try {
    for (;;) {
      if (opts.stop && opts.stop->load()) {
        res.complete = false;
        res.end_reason = "interrupted";
        break;
      }
      if (!exhausted) {
        const auto t0 = Clock::now();
        auto ev = source.next();
        res.time_read_s += seconds(Clock::now() - t0);
        if (ev) {
          ++events;
          if ((events & 255) == 0) bar.update(events);
          Pending p{std::move(*ev), std::nullopt};
          if (const auto* frame = std::get_if<CameraFrame>(&p.ev)) {
            ++frames_pending;
            if (!frame->detections && !frame->image.empty()) p.dets = detection.submit(frame->image, frame->camera);
            if (frame->camera == 0 && !frame->image.empty() && res.first_detection_t_ns < 0 &&
                probe_images.size() < kProbeImages)
              probe_images.push_back(frame->image.clone());
          }
          pending.push_back(std::move(p));
        } else {
          exhausted = true;
        }
      }
      // a frame goes to the filter once its detections are done, or the next frame is with the detector (then
      // waiting for them), or the source has ended: detection and filter overlap, a live source's frame does not
      // wait for the next one, and the events between frames follow in order
      const auto ready = [&](const Pending& p) {
        return !std::holds_alternative<CameraFrame>(p.ev) || frames_pending >= 2 || exhausted || !p.dets ||
               p.dets->wait_for(std::chrono::seconds(0)) == std::future_status::ready;
      };
      while (!pending.empty() && ready(pending.front())) {
        if (std::holds_alternative<CameraFrame>(pending.front().ev)) --frames_pending;
        process(pending.front());
        pending.pop_front();
      }
      if (exhausted && pending.empty()) {
        flushGroup();
        break;
      }
    }
  } catch (const RuntimeFailure& e) {
    res.failure = e.what();
    res.complete = false;
    res.end_reason = std::string("estimator failed: ") + e.what();
  } catch (const InputError& e) {
    // bad input mid-run (an unreadable image, a malformed row): the outputs so far are written and marked, then
    // the error goes on to the caller
    input_error = std::current_exception();
    res.complete = false;
    res.end_reason = std::string("input error: ") + e.what();
  }
  bar.update(events);
  bar.finish();
  res.counters = ekf.counters();
  if (opts.detect_only) {
    res.counters.frames = detected.frames;
    res.counters.frames_with_detections = detected.frames_with_detections;
    res.counters.detections = detected.detections;
  }
  res.frame_period_s = medianPeriod(first_intervals);
  res.reference_tag = ekf.referenceTagId();
  res.map = ekf.map();
  res.disabled_tags = ekf.disabledTags();
  res.tags_out = ekf.tagsOut();
  if (checker) checkedRotation(*checker, calib, &res.extrinsic_rotation_deg, &res.extrinsic_rotation_sigma_deg);
  if (!opts.detect_only) {
    res.time_lag = lag_meter.result();
    scale_meter.setLag(res.time_lag.valid ? res.time_lag.lag_s : 0.0);
    res.size_scale = scale_meter.result();
    res.imu_noise = noise_meter.result();
    const auto probe = res.counters.detections == 0 && !probe_images.empty()
                           ? probeFamilies(probe_images, opts.detector)
                           : std::pair<std::string, long>{"", 0};
    res.health = healthChecks(res, opts, probe_images.size(), probe, calib);
  }
  res.duplicated_ids.assign(ekf.duplicatedIds().begin(), ekf.duplicatedIds().end());
  if (ekf.initialised() &&
      (opts.filter.extrinsics.estimate || opts.filter.intrinsics.estimate || opts.filter.time_offset.estimate ||
       opts.filter.tag_size.estimate))
    res.final_state = ekf.stateAtLastFrame();
  res.time_detect_s = detection.busySeconds();
  res.time_total_s = seconds(Clock::now() - t_start);
  if (!opts.out_dir.empty()) {
    // every file is closed and checked; the first write that failed marks the run incomplete and ends it with
    // exit 3 after the summary (if the disk takes even that: else the running summary stays, marked incomplete)
    std::string write_error;
    auto checked = [&](const auto& write) {
      try {
        write();
      } catch (const RuntimeFailure& e) {
        if (write_error.empty()) write_error = e.what();
      }
    };
    for (auto* f : {&tum, &states, &imu_rate, &updates, &frames, &tags_time})
      if (*f) checked([&] { (*f)->close(); });
    checked([&] { saveTagMap(res.map, opts.out_dir + "/tags.yaml"); });
    if (!write_error.empty() && res.complete) {
      res.complete = false;
      res.end_reason = write_error;
    }
    checked([&] { writeSummary(opts.out_dir + "/summary.json", res); });
    if (!write_error.empty()) {
      std::error_code ec;
      std::filesystem::remove(opts.out_dir + "/summary.json.tmp", ec);
      if (!input_error && res.failure.empty()) throw RuntimeFailure(write_error);
    }
  }
  if (input_error) std::rethrow_exception(input_error);
  if (!res.failure.empty()) throw RuntimeFailure("estimator failed: " + res.failure);
  return res;
}

std::vector<EstState> readStatesCsv(const std::string& path) {
  // 68 columns, more with an online calibration (ignored here); every row as many as the first
  CsvReader rd(path);
  std::vector<EstState> out;
  CsvRow row;
  size_t columns = 0;
  while (rd.next(row)) {
    if (columns == 0) columns = row.fields.size();
    if (row.fields.size() < 23 + 36 + 9)
      rd.fail(row, "expected 68 columns, found " + std::to_string(row.fields.size()));
    if (row.fields.size() != columns)
      rd.fail(row, "expected " + std::to_string(columns) + " columns (as the first row), found " +
                       std::to_string(row.fields.size()));
    EstState e;
    e.t_ns = rd.integer(row, 0, "t_ns");
    auto num = [&](int c) { return rd.number(row, c); };
    e.T_ref_imu = Pose(Quat(num(4), num(5), num(6), num(7)), Vec3(num(1), num(2), num(3)));
    e.v_ref = Vec3(num(8), num(9), num(10));
    e.omega_imu = Vec3(num(11), num(12), num(13));
    e.bg = Vec3(num(14), num(15), num(16));
    e.ba = Vec3(num(17), num(18), num(19));
    e.g_ref = Vec3(num(20), num(21), num(22));
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) e.P_pose(i, j) = num(23 + 6 * i + j);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) e.P_vel(i, j) = num(59 + 3 * i + j);
    if (!out.empty() && e.t_ns <= out.back().t_ns) rd.fail(row, "timestamps not increasing");
    out.push_back(e);
  }
  return out;
}

}  // namespace tagvio
