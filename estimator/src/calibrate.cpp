// Camera + IMU calibration from a board recording (calibrate.hpp).
#include "tagvio/calibrate.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <variant>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/frontend/pnp.hpp"
#include "tagvio/io/calibration_io.hpp"

namespace tagvio {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;
constexpr int kMinIntrinsicsFrames = 10;
// auto takes the equidistant model when its fit's RMS is below this times the radtan one: 5 % over tens of thousands of
// corners is far beyond chance (the real VI-Sensor: 0.433 against 0.471 px, and 0.31 against 0.49 px after the
// joint refinement; renders of a radtan lens: 0.126 against 0.123)
constexpr double kEquidistantGain = 0.95;

void say(const CalibrateOptions& o, const std::string& s) {
  if (o.log) o.log(s);
}

std::string fmt(const char* f, double a, double b = 0, double c = 0, double d = 0, double e = 0, double g = 0) {
  char buf[512];
  std::snprintf(buf, sizeof buf, f, a, b, c, d, e, g);
  return buf;
}

// the recording, read once: its IMU samples and each frame's cam0 detections at its IMU-clock time
struct Frame {
  int64_t t_ns = 0;
  std::vector<TagDetection> detections;
};
struct Recording {
  std::vector<ImuSample> imu;
  std::vector<Frame> frames;
};

Recording readRecording(SensorSource& source, const DetectorConfig& detector) {
  Recording in;
  const Calibration& calib = source.calibration();
  std::unique_ptr<TagDetector> det;
  while (auto e = source.next()) {
    if (const auto* imu = std::get_if<ImuSample>(&*e)) {
      in.imu.push_back(*imu);
      continue;
    }
    const CameraFrame& f = std::get<CameraFrame>(*e);
    if (f.camera != 0) continue;
    Frame r;
    r.t_ns = eventTimeNs(*e, calib);
    if (f.detections) {
      r.detections = *f.detections;
    } else if (!f.image.empty()) {
      if (!det) det = std::make_unique<TagDetector>(detector);
      r.detections = det->detect(f.image, nullptr);  // no camera model yet: raw quads
    }
    in.frames.push_back(std::move(r));
  }
  return in;
}

// the board's corners in the board frame, by tag id
using BoardCorners = std::map<int, std::array<Vec3, 4>>;
BoardCorners boardCorners(const TagMap& map) {
  BoardCorners b;
  for (const TagMapEntry& e : map.tags)
    for (int k = 0; k < 4; ++k) b[e.id][size_t(k)] = e.T_ref_tag * tagCornerInTag(k, e.size);
  return b;
}

int boardTags(const Frame& f, const BoardCorners& b) {
  int n = 0;
  for (const TagDetection& d : f.detections) n += b.count(d.id) ? 1 : 0;
  return n;
}

// the board's pose in the camera from every board corner of a frame (solvePointsPnp with `cam`), and the residuals
bool boardPose(const Frame& f, const BoardCorners& b, const CameraModel& cam, Pose* T_cam_board,
               BoardFrameResidual* res = nullptr) {
  std::vector<Vec3> obj;
  std::vector<Vec2> px;
  for (const TagDetection& d : f.detections) {
    if (!b.count(d.id)) continue;
    for (int k = 0; k < 4; ++k) {
      obj.push_back(b.at(d.id)[size_t(k)]);
      px.push_back(d.corners_px[size_t(k)]);
    }
  }
  if (obj.size() < 8) return false;
  const auto sol = solvePointsPnp(obj, px, cam, 1.0);
  if (!sol) return false;
  *T_cam_board = sol->T_cam_tag;
  if (res) {
    res->t_ns = f.t_ns;
    res->tags = static_cast<int>(obj.size() / 4);
    double ss = 0;
    for (size_t i = 0; i < obj.size(); ++i) {
      const Vec2 r = px[i] - cam.project(*T_cam_board * obj[i]);
      res->corners_px.push_back(px[i]);
      res->residuals_px.push_back(r);
      ss += r.squaredNorm();
    }
    res->rms_px = std::sqrt(ss / (2.0 * double(obj.size())));
  }
  return true;
}

// stage 1: OpenCV's planar calibration, radtan and equidistant, on evenly spread board frames
CameraModel fitIntrinsics(const std::vector<const Frame*>& frames, const BoardCorners& b, int width,
                          int height, const CalibrateOptions& o, CalibrationReport& rep) {
  const int n = std::min<int>(o.intrinsics_frames, static_cast<int>(frames.size()));
  std::vector<std::vector<cv::Point3f>> obj;
  std::vector<std::vector<cv::Point2f>> img;
  for (int i = 0; i < n; ++i) {
    const Frame& f = *frames[size_t(i * static_cast<int>(frames.size()) / n)];
    std::vector<cv::Point3f> ob;
    std::vector<cv::Point2f> im;
    for (const TagDetection& d : f.detections) {
      if (!b.count(d.id)) continue;
      for (int k = 0; k < 4; ++k) {
        const Vec3& X = b.at(d.id)[size_t(k)];
        ob.emplace_back(float(X.x()), float(X.y()), float(X.z()));
        im.emplace_back(float(d.corners_px[size_t(k)].x()), float(d.corners_px[size_t(k)].y()));
      }
    }
    obj.push_back(std::move(ob));
    img.push_back(std::move(im));
  }
  rep.intrinsics_frames = n;
  const cv::Size size(width, height);
  cv::Mat K = cv::initCameraMatrix2D(obj, img, size), D;
  std::vector<cv::Mat> rv, tv;
  const cv::TermCriteria crit(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-12);
  rep.rms_radtan_px = cv::calibrateCamera(obj, img, size, K, D, rv, tv, cv::CALIB_USE_INTRINSIC_GUESS | cv::CALIB_FIX_K3,
                                          crit);
  CameraModel radtan;
  radtan.width = width;
  radtan.height = height;
  radtan.fx = K.at<double>(0, 0);
  radtan.fy = K.at<double>(1, 1);
  radtan.cx = K.at<double>(0, 2);
  radtan.cy = K.at<double>(1, 2);
  radtan.model = DistortionModel::RadTan;
  radtan.coeffs = {D.at<double>(0), D.at<double>(1), D.at<double>(2), D.at<double>(3)};
  say(o, fmt("intrinsics, pinhole-radtan: RMS %.3f px over %.0f frames: fx %.2f fy %.2f cx %.2f cy %.2f", rep.rms_radtan_px,
             n, radtan.fx, radtan.fy, radtan.cx, radtan.cy));

  CameraModel equi = radtan;
  if (o.model != "radtan") {
    std::vector<std::vector<cv::Point3d>> objd;
    std::vector<std::vector<cv::Point2d>> imgd;
    for (size_t i = 0; i < obj.size(); ++i) {
      objd.emplace_back(obj[i].begin(), obj[i].end());
      imgd.emplace_back(img[i].begin(), img[i].end());
    }
    cv::Matx33d Kf(radtan.fx, 0, radtan.cx, 0, radtan.fy, radtan.cy, 0, 0, 1);
    cv::Vec4d Df(0, 0, 0, 0);
    std::vector<cv::Vec3d> rvf, tvf;
    try {
      rep.rms_equidistant_px = cv::fisheye::calibrate(
          objd, imgd, size, Kf, Df, rvf, tvf,
          cv::fisheye::CALIB_RECOMPUTE_EXTRINSIC | cv::fisheye::CALIB_FIX_SKEW | cv::fisheye::CALIB_USE_INTRINSIC_GUESS,
          crit);
      equi.fx = Kf(0, 0);
      equi.fy = Kf(1, 1);
      equi.cx = Kf(0, 2);
      equi.cy = Kf(1, 2);
      equi.model = DistortionModel::Equidistant;
      equi.coeffs = {Df[0], Df[1], Df[2], Df[3]};
      say(o, fmt("intrinsics, pinhole-equidistant: RMS %.3f px: fx %.2f fy %.2f cx %.2f cy %.2f", rep.rms_equidistant_px,
                 equi.fx, equi.fy, equi.cx, equi.cy));
    } catch (const cv::Exception& e) {
      rep.rms_equidistant_px = -1.0;
      if (o.model == "equidistant")
        throw CalibrationUndetermined(std::string("the pinhole-equidistant fit failed: ") + e.what());
      say(o, "intrinsics, pinhole-equidistant: the fit failed (" + std::string(e.err) + "); radtan kept");
    }
  }
  const bool use_equi = o.model == "equidistant" ||
                        (o.model == "auto" && rep.rms_equidistant_px > 0 && rep.rms_equidistant_px < kEquidistantGain * rep.rms_radtan_px);
  return use_equi ? equi : radtan;
}

// the recording again, as a source: its IMU and its frames' detections, with another calibration
class RecordedSource : public SensorSource {
 public:
  RecordedSource(const Recording& in, Calibration calib, double recorded_shift_s)
      : in_(in), calib_(std::move(calib)), shift_ns_(std::llround(recorded_shift_s * 1e9)) {}
  const Calibration& calibration() const override { return calib_; }
  std::string describe() const override { return "the recording, with the calibration of the first two stages"; }
  long sizeHint() const override { return static_cast<long>(in_.imu.size() + in_.frames.size()); }
  std::optional<SensorEvent> next() override {
    // frames at their recorded IMU-clock times: their camera stamps are those times minus the recording's shift
    const bool imu_left = i_ < in_.imu.size(), frame_left = f_ < in_.frames.size();
    if (!imu_left && !frame_left) return std::nullopt;
    const int64_t t_frame = frame_left ? in_.frames[f_].t_ns - shift_ns_ + std::llround(calib_.timeshift_cam_imu * 1e9)
                                       : INT64_MAX;
    if (imu_left && in_.imu[i_].t_ns <= t_frame) return SensorEvent(in_.imu[i_++]);
    CameraFrame c;
    c.t_ns = in_.frames[f_].t_ns - shift_ns_;
    c.detections = in_.frames[f_].detections;
    ++f_;
    return SensorEvent(std::move(c));
  }

 private:
  const Recording& in_;
  Calibration calib_;
  int64_t shift_ns_;
  size_t i_ = 0, f_ = 0;
};

std::string jsonNum(double v) {
  if (!std::isfinite(v)) return "null";
  char b[32];
  std::snprintf(b, sizeof b, "%.9g", v);
  return b;
}

}  // namespace

CalibrationReport calibrateRig(SensorSource& source, const CalibrateOptions& o) {
  if (o.model != "auto" && o.model != "radtan" && o.model != "equidistant")
    throw ConfigError("calibrate: model must be auto, radtan or equidistant, got '" + o.model + "'");
  if (o.intrinsics_frames < kMinIntrinsicsFrames)
    throw ConfigError("calibrate: intrinsics_frames must be at least " + std::to_string(kMinIntrinsicsFrames));
  if (!(o.sigma_translation_m > 0)) throw ConfigError("calibrate: sigma_translation_m must be > 0");
  const TagMap board = aprilGridMap(o.board);
  const BoardCorners corners = boardCorners(board);
  CalibrationReport rep;

  DetectorConfig det = o.run.detector;
  det.family = "aprilgrid";
  const Recording in = readRecording(source, det);
  const Calibration& given = source.calibration();
  rep.frames = static_cast<long>(in.frames.size());
  std::vector<const Frame*> board_frames;
  for (const auto& f : in.frames)
    if (boardTags(f, corners) >= o.min_board_tags) board_frames.push_back(&f);
  rep.board_frames = static_cast<long>(board_frames.size());
  say(o, fmt("%.0f frames, %.0f with at least %.0f board tags, %.0f IMU samples", double(rep.frames),
             double(rep.board_frames), o.min_board_tags, double(in.imu.size())));
  if (static_cast<int>(board_frames.size()) < kMinIntrinsicsFrames)
    throw CalibrationUndetermined("only " + std::to_string(board_frames.size()) + " frames show at least " +
                                  std::to_string(o.min_board_tags) + " tags of the " + std::to_string(o.board.rows) +
                                  "x" + std::to_string(o.board.cols) + " board (at least " +
                                  std::to_string(kMinIntrinsicsFrames) +
                                  " needed): check --board (rows, cols, first id) and that the board is in view");
  if (in.imu.size() < 100) throw CalibrationUndetermined("the recording has no IMU data to calibrate against");

  // 1. intrinsics
  rep.initial_camera = fitIntrinsics(board_frames, corners, given.camera.width, given.camera.height, o, rep);

  // 2. rotation and lag from the rates
  RateLagMeter meter(Mat3::Identity());
  for (const ImuSample& s : in.imu) meter.addGyro(s.t_ns, s.gyro);
  for (const Frame* f : board_frames) {
    Pose T_cam_board;
    if (meter.accepts(f->t_ns) && boardPose(*f, corners, rep.initial_camera, &T_cam_board))
      meter.addView(f->t_ns, 0, {T_cam_board.R()});
  }
  rep.rates = meter.result();
  if (!rep.rates.valid)
    throw CalibrationUndetermined(
        "too little rotation in the first minute to read the camera-IMU rotation and time offset from the rates ("
        "needs >= 50 rate pairs and a rate RMS of at least 0.2 rad/s): turn the rig about every axis while filming "
        "the board");
  if (!rep.rates.rotation_valid)
    throw CalibrationUndetermined(
        "the recording turns about fewer than two axes: the camera-IMU rotation cannot be told from the rates; turn "
        "the rig about every axis while filming the board");
  rep.initial_timeshift_s = given.timeshift_cam_imu + rep.rates.lag_s;
  say(o, fmt("camera-IMU rotation from the rates (%.0f pairs, residual %.4f rad/s); images %.2f +- %.2f ms behind "
             "their stamps",
             double(rep.rates.pairs), rep.rates.residual_radps, 1e3 * rep.rates.lag_s, 1e3 * rep.rates.sigma_s));

  // 3. the filter against the board, with intrinsics, extrinsics and time offset in its state
  Calibration start = given;
  start.camera = rep.initial_camera;
  start.T_imu_cam = Pose(rep.rates.R_imu_cam_fit, Vec3::Zero());
  start.timeshift_cam_imu = rep.initial_timeshift_s;
  start.extra_cameras.clear();
  RunOptions run = o.run;
  run.out_dir.clear();
  run.progress = false;
  run.keep_history = false;
  run.check_extrinsics = false;
  run.map_prior = board;
  run.map_mode = MapPriorMode::Fixed;
  run.detector.family = "aprilgrid";
  run.filter.tags.default_size = o.board.tag_size;
  run.filter.intrinsics.estimate = true;
  run.filter.extrinsics.estimate = true;
  run.filter.extrinsics.sigma_pos = o.sigma_translation_m;
  run.filter.extrinsics.sigma_rot = std::max(run.filter.extrinsics.sigma_rot, 0.02);
  run.filter.time_offset.estimate = true;
  run.filter.time_offset.sigma_s = std::max(0.005, 3.0 * rep.rates.sigma_s);
  if (!(run.filter.startup.window_s > 0)) run.filter.startup.window_s = 0.5;
  RecordedSource again(in, start, given.timeshift_cam_imu);
  const RunResult r = runEstimator(again, run);
  if (!r.final_state) throw CalibrationUndetermined("the filter never started on the board: no usable board views");
  const FilterState& s = *r.final_state;
  rep.mean_nis = r.meanNis();
  rep.calib = start;
  rep.calib.camera = s.camera;
  rep.calib.T_imu_cam = s.T_imu_cam;
  rep.calib.timeshift_cam_imu = s.time_offset_s;
  rep.intrinsics_sigma = s.intrinsics_sigma;
  if (s.extrinsics_cov.rows() == 6) rep.extrinsics_cov = s.extrinsics_cov;
  rep.timeshift_sigma_s = s.time_offset_sigma_s;
  say(o, fmt("joint refinement (filter, %.0f frames, mean NIS %.2f): fx %.3f fy %.3f cx %.3f cy %.3f", double(r.counters.frames),
             rep.mean_nis, s.camera.fx, s.camera.fy, s.camera.cx, s.camera.cy));

  // residuals with the result
  for (const Frame* f : board_frames) {
    BoardFrameResidual res;
    Pose T;
    if (boardPose(*f, corners, rep.calib.camera, &T, &res)) rep.residuals.push_back(std::move(res));
  }
  return rep;
}

CalibrationDifference compareCalibrations(const Calibration& a, const Calibration& b) {
  CalibrationDifference d;
  const CameraModel& ca = a.camera;
  // a pixel's ray in the IMU frame through a, seen by b: intrinsics and camera-IMU rotation together (a principal
  // point and a small rotation of the camera move the image alike)
  const Mat3 R_b_a = b.T_imu_cam.q.conjugate().toRotationMatrix() * a.T_imu_cam.q.toRotationMatrix();
  double ss = 0;
  long n = 0;
  for (int v = 0; v < ca.height; v += 16)
    for (int u = 0; u < ca.width; u += 16) {
      const Vec2 px(u, v);
      const Vec3 ray = R_b_a * ca.unprojectNormalized(px).homogeneous();
      if (!(ray.z() > 0)) continue;
      const double e = (b.camera.normalizedToPixel(ray.hnormalized()) - px).norm();
      if (!std::isfinite(e)) continue;
      ss += e * e, ++n;
      d.ray_max_px = std::max(d.ray_max_px, e);
    }
  d.ray_rms_px = n ? std::sqrt(ss / double(n)) : 0.0;
  d.lever_arm_m = (a.T_imu_cam.p - b.T_imu_cam.p).norm();
  d.rotation_deg = kRadToDeg * Eigen::AngleAxisd(a.T_imu_cam.q.conjugate() * b.T_imu_cam.q).angle();
  d.timeshift_s = a.timeshift_cam_imu - b.timeshift_cam_imu;
  return d;
}

void writeCalibrationReport(const CalibrationReport& rep, const std::string& dir) {
  namespace fs = std::filesystem;
  fs::create_directories(dir);
  writeKalibrCamchain(dir + "/camchain-imucam.yaml", rep.calib);
  writeEurocCameraYaml(dir + "/cam0_sensor.yaml", rep.calib, 0);
  writeEurocImuYaml(dir + "/imu0_sensor.yaml", rep.calib);

  const CameraModel& c = rep.calib.camera;
  std::ostringstream js;
  js << "{\n  \"model\": \"" << toString(c.model) << "\",\n  \"resolution\": [" << c.width << ", " << c.height
     << "],\n  \"intrinsics\": [";
  const Eigen::VectorXd k = c.intrinsics();
  for (int i = 0; i < k.size(); ++i) js << (i ? ", " : "") << jsonNum(k(i));
  js << "],\n  \"intrinsics_sigma\": [";
  for (int i = 0; i < rep.intrinsics_sigma.size(); ++i) js << (i ? ", " : "") << jsonNum(rep.intrinsics_sigma(i));
  const Pose& T = rep.calib.T_imu_cam;
  const Eigen::Quaterniond q = T.q;
  js << "],\n  \"T_imu_cam\": {\"p\": [" << jsonNum(T.p.x()) << ", " << jsonNum(T.p.y()) << ", " << jsonNum(T.p.z())
     << "], \"q_wxyz\": [" << jsonNum(q.w()) << ", " << jsonNum(q.x()) << ", " << jsonNum(q.y()) << ", "
     << jsonNum(q.z()) << "], \"sigma_p_m\": [";
  for (int i = 0; i < 3; ++i) js << (i ? ", " : "") << jsonNum(std::sqrt(rep.extrinsics_cov(i, i)));
  js << "], \"sigma_rot_deg\": [";
  for (int i = 3; i < 6; ++i) js << (i > 3 ? ", " : "") << jsonNum(kRadToDeg * std::sqrt(rep.extrinsics_cov(i, i)));
  js << "]},\n  \"timeshift_cam_imu\": {\"s\": " << jsonNum(rep.calib.timeshift_cam_imu)
     << ", \"sigma_s\": " << jsonNum(rep.timeshift_sigma_s) << "},\n";
  js << "  \"stages\": {\"intrinsics_frames\": " << rep.intrinsics_frames
     << ", \"rms_radtan_px\": " << jsonNum(rep.rms_radtan_px)
     << ", \"rms_equidistant_px\": " << (rep.rms_equidistant_px > 0 ? jsonNum(rep.rms_equidistant_px) : "null")
     << ", \"rates_pairs\": " << rep.rates.pairs << ", \"rates_lag_s\": " << jsonNum(rep.rates.lag_s)
     << ", \"rates_lag_sigma_s\": " << jsonNum(rep.rates.sigma_s)
     << ", \"frames\": " << rep.frames << ", \"board_frames\": " << rep.board_frames
     << ", \"mean_nis\": " << jsonNum(rep.mean_nis) << "},\n";
  double ss = 0;
  long n = 0;
  for (const auto& f : rep.residuals)
    for (const Vec2& r : f.residuals_px) ss += r.squaredNorm(), n += 2;
  js << "  \"residual_rms_px\": " << jsonNum(n ? std::sqrt(ss / double(n)) : NAN);
  if (const auto& d = rep.against_recording)
    js << ",\n  \"against_recording\": {\"ray_rms_px\": " << jsonNum(d->ray_rms_px)
       << ", \"ray_max_px\": " << jsonNum(d->ray_max_px) << ", \"lever_arm_m\": " << jsonNum(d->lever_arm_m)
       << ", \"rotation_deg\": " << jsonNum(d->rotation_deg) << ", \"timeshift_s\": " << jsonNum(d->timeshift_s)
       << "}";
  js << "\n}\n";
  {
    std::ofstream f(dir + "/calibration.json");
    f << js.str();
    if (!f) throw InputError(dir + "/calibration.json", 0, "cannot write");
  }
  {
    std::ofstream f(dir + "/residuals.csv");
    f << "#t_ns,tags,rms_px\n";
    for (const auto& r : rep.residuals) f << r.t_ns << "," << r.tags << "," << jsonNum(r.rms_px) << "\n";
    if (!f) throw InputError(dir + "/residuals.csv", 0, "cannot write");
  }
  // the residuals over the image, in 32 px cells: the cell shaded by its RMS (white 0, dark red >= 1 px) and an
  // arrow of its mean residual, 100x (a systematic pattern is a model misfit; noise averages away)
  const int cell = 32, gx = (c.width + cell - 1) / cell, gy = (c.height + cell - 1) / cell;
  std::vector<Vec2> sum(size_t(gx * gy), Vec2::Zero());
  std::vector<double> ss2(size_t(gx * gy), 0.0);
  std::vector<long> cnt(size_t(gx * gy), 0);
  for (const auto& f : rep.residuals)
    for (size_t i = 0; i < f.corners_px.size(); ++i) {
      const int cx = std::clamp(int(f.corners_px[i].x() / cell), 0, gx - 1);
      const int cy = std::clamp(int(f.corners_px[i].y() / cell), 0, gy - 1);
      const size_t k = size_t(cy * gx + cx);
      sum[k] += f.residuals_px[i];
      ss2[k] += f.residuals_px[i].squaredNorm();
      ++cnt[k];
    }
  const double gain = 100.0;
  cv::Mat img(c.height + 24, c.width, CV_8UC3, cv::Scalar(255, 255, 255));
  for (int y = 0; y < gy; ++y)
    for (int x = 0; x < gx; ++x) {
      const size_t k = size_t(y * gx + x);
      if (cnt[k] == 0) continue;
      const double rms = std::sqrt(ss2[k] / (2.0 * double(cnt[k])));
      const double t = std::min(1.0, rms);  // 0 .. 1 px
      cv::rectangle(img, cv::Rect(x * cell, y * cell, cell, cell),
                    cv::Scalar(255 * (1 - t), 255 * (1 - 0.85 * t), 255), cv::FILLED);
      if (cnt[k] < 20) continue;  // too few corners for a mean: the shade only
      const Vec2 m = sum[k] / double(cnt[k]);
      const cv::Point2d a((x + 0.5) * cell, (y + 0.5) * cell), b(a.x + gain * m.x(), a.y + gain * m.y());
      cv::arrowedLine(img, a, b, cv::Scalar(90, 40, 0), 1, cv::LINE_AA, 0, 0.2);
    }
  cv::rectangle(img, cv::Rect(0, 0, c.width, c.height), cv::Scalar(120, 120, 120), 1);
  cv::line(img, {8, c.height + 12}, {8 + int(0.1 * gain), c.height + 12}, cv::Scalar(90, 40, 0), 2);
  cv::putText(img, "0.1 px: mean residual per 32 px cell (of >= 20 corners); shade: RMS, white 0 to red 1 px", {24, c.height + 16},
              cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  if (!cv::imwrite(dir + "/residuals.png", img)) throw InputError(dir + "/residuals.png", 0, "cannot write");
}

}  // namespace tagvio
