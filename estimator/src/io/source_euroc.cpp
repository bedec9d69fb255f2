#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>

#include "tagvio/io/calibration_io.hpp"
#include "tagvio/core/csv.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/io/sources.hpp"

namespace fs = std::filesystem;

namespace tagvio {

std::vector<ImuSample> readImuCsv(const std::string& path, std::vector<long>* lines) {
  CsvReader r(path, 7);
  std::vector<ImuSample> out;
  CsvRow row;
  while (r.next(row)) {
    ImuSample s;
    s.t_ns = r.integer(row, 0, "timestamp [ns]");
    static const char* names[6] = {"w_x", "w_y", "w_z", "a_x", "a_y", "a_z"};
    for (int k = 0; k < 3; ++k) s.gyro[k] = r.number(row, 1 + k, names[k]);
    for (int k = 0; k < 3; ++k) s.accel[k] = r.number(row, 4 + k, names[3 + k]);
    if (!out.empty() && s.t_ns <= out.back().t_ns)
      r.fail(row, "timestamp " + std::to_string(s.t_ns) + " does not increase (previous " +
                      std::to_string(out.back().t_ns) + ")");
    out.push_back(s);
    if (lines) lines->push_back(row.line);
  }
  return out;
}

std::vector<ImuSample> readImuWindow(const std::string& path, const SourceOptions& opts, std::vector<long>& lines) {
  std::vector<long> all_lines;
  const std::vector<ImuSample> all = readImuCsv(path, &all_lines);
  std::vector<ImuSample> out;
  lines.clear();
  for (size_t i = 0; i < all.size(); ++i)
    if (all[i].t_ns >= opts.t_begin_ns && all[i].t_ns <= opts.t_end_ns) {
      out.push_back(all[i]);
      lines.push_back(all_lines[i]);
    }
  return out;
}

namespace {
std::string seconds3(int64_t t_ns) {
  char b[48];
  std::snprintf(b, sizeof b, "%.3f", static_cast<double>(t_ns) * 1e-9);
  return b;
}
}  // namespace

void checkStreams(const std::vector<ImuSample>& imu, const std::vector<long>& imu_lines, const std::string& imu_file,
                  const std::vector<int64_t>& frames_imu_ns, const std::string& cam_file, const Calibration& calib,
                  const SourceOptions& opts) {
  auto lineOf = [&](size_t i) { return i < imu_lines.size() ? imu_lines[i] : 0L; };
  if (imu.size() < 2) throw InputError(imu_file, 0, "fewer than two IMU samples (in the time window)");
  if (frames_imu_ns.empty()) throw InputError(cam_file, 0, "no camera frames (in the time window)");
  std::vector<int64_t> dt(imu.size() - 1);
  for (size_t i = 1; i < imu.size(); ++i) dt[i - 1] = imu[i].t_ns - imu[i - 1].t_ns;
  std::vector<int64_t> sorted = dt;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 2), sorted.end());
  const double rate = 1e9 / static_cast<double>(sorted[sorted.size() / 2]);
  const double stated = calib.imu.rate_hz, ratio = rate / stated;
  char msg[256];
  if (std::abs(std::log10(ratio) - 3.0) < 0.3 || std::abs(std::log10(ratio) - 6.0) < 0.3) {
    std::snprintf(msg, sizeof msg,
                  "IMU timestamps step by %.4g ns, a %.4g Hz rate against the stated %.4g Hz: the timestamps look like "
                  "%s, not nanoseconds",
                  1e9 / rate, rate, stated, std::abs(std::log10(ratio) - 3.0) < 0.3 ? "microseconds" : "milliseconds");
    throw InputError(imu_file, lineOf(1), msg);
  }
  if (std::abs(ratio - 1.0) > 0.25) {
    std::snprintf(msg, sizeof msg,
                  "the IMU rate measured from the timestamps is %.4g Hz, the calibration states rate_hz %.4g Hz (the "
                  "noise densities are scaled with it: correct the one that is wrong)",
                  rate, stated);
    throw InputError(imu_file, lineOf(1), msg);
  }
  const int64_t max_gap = static_cast<int64_t>(std::llround(opts.max_imu_gap_s * 1e9));
  for (size_t i = 0; i < dt.size(); ++i)
    if (dt[i] > max_gap) {
      std::snprintf(msg, sizeof msg, "a %.3f s gap in the IMU samples before this one (the limit is %.3f s)",
                    static_cast<double>(dt[i]) * 1e-9, opts.max_imu_gap_s);
      throw InputError(imu_file, lineOf(i + 1), msg);
    }
  const int64_t slack = 500'000'000;
  const int64_t a = imu.front().t_ns - slack, b = imu.back().t_ns + slack;
  const auto outside = std::count_if(frames_imu_ns.begin(), frames_imu_ns.end(),
                                     [&](int64_t t) { return t < a || t > b; });
  if (outside > 0)
    throw InputError(cam_file, 0,
                     std::to_string(outside) + " of " + std::to_string(frames_imu_ns.size()) +
                         " camera frames lie outside the IMU's time span: IMU " + seconds3(imu.front().t_ns) + " to " +
                         seconds3(imu.back().t_ns) + " s, frames " + seconds3(frames_imu_ns.front()) + " to " +
                         seconds3(frames_imu_ns.back()) + " s on the IMU clock (timeshift_cam_imu " +
                         std::to_string(calib.timeshift_cam_imu) + " s); the streams must overlap");
}

int recordingCameras(const std::string& root, const std::function<std::string(int)>& sensor_yaml,
                     const std::string& imu_yaml, const SourceOptions& opts, Calibration& calib) {
  int cameras = 1;
  while (fs::is_directory(fs::path(root) / ("cam" + std::to_string(cameras))) &&
         (opts.max_cameras <= 0 || cameras < opts.max_cameras) &&
         (!opts.calibration || cameras < calib.numCameras()))
    ++cameras;
  if (!opts.calibration) {
    calib.extra_cameras.clear();
    for (int k = 1; k < cameras; ++k) calib.extra_cameras.push_back(readEurocCameraYaml(sensor_yaml(k), imu_yaml));
  } else if (calib.numCameras() > cameras) {
    calib.extra_cameras.resize(static_cast<size_t>(cameras - 1));
  }
  return cameras;
}

EurocSource::EurocSource(const std::string& dataset_dir, const SourceOptions& opts) {
  // accept the folder holding mav0/ or mav0 itself
  fs::path root(dataset_dir);
  if (fs::is_directory(root / "mav0")) root /= "mav0";
  if (!fs::is_directory(root / "imu0") || !fs::is_directory(root / "cam0"))
    throw InputError(dataset_dir, 0, "not an EuRoC/ASL folder (no mav0/imu0 and mav0/cam0)");
  dir_ = root.string();

  const std::string imu_yaml = (root / "imu0" / "sensor.yaml").string();
  calib_ = opts.calibration ? *opts.calibration
                            : readEurocCalibration((root / "cam0" / "sensor.yaml").string(), imu_yaml);
  // the cameras: cam0, cam1, ... while their folders exist
  const int cameras = recordingCameras(
      dir_, [&](int k) { return (root / ("cam" + std::to_string(k)) / "sensor.yaml").string(); }, imu_yaml, opts,
      calib_);

  // imu samples inside the time window
  const std::string imu_csv = (root / "imu0" / "data.csv").string();
  std::vector<long> lines;
  imu_ = readImuWindow(imu_csv, opts, lines);

  // frame lists; images stay on disk until next() reaches them
  const std::string cam0_csv = (root / "cam0" / "data.csv").string();
  for (int k = 0; k < cameras; ++k) {
    const fs::path cam = root / ("cam" + std::to_string(k));
    const int64_t shift_ns =
        static_cast<int64_t>(std::llround(calib_.cameraCalibration(k).timeshift_cam_imu * 1e9));
    CsvReader r((cam / "data.csv").string(), 2);
    CsvRow row;
    int64_t prev = 0;
    bool first = true;
    while (r.next(row)) {
      const int64_t t = r.integer(row, 0, "timestamp [ns]");
      if (!first && t <= prev)
        r.fail(row, "timestamp " + std::to_string(t) + " does not increase (previous " + std::to_string(prev) + ")");
      first = false;
      prev = t;
      if (row.fields[1].empty()) r.fail(row, "empty image file name");
      const int64_t t_imu = t + shift_ns;
      if (t_imu >= opts.t_begin_ns && t_imu <= opts.t_end_ns)
        frames_.push_back({t, t_imu, k, (cam / "data" / row.fields[1]).string()});
    }
  }
  // one stream in IMU-clock order, the cameras of one instant together in camera order
  std::stable_sort(frames_.begin(), frames_.end(), [](const FrameRef& a, const FrameRef& b) {
    return a.t_imu_ns != b.t_imu_ns ? a.t_imu_ns < b.t_imu_ns : a.camera < b.camera;
  });
  std::vector<int64_t> frame_times;
  for (const auto& f : frames_)
    if (f.camera == 0) frame_times.push_back(f.t_imu_ns);
  checkStreams(imu_, lines, imu_csv, frame_times, cam0_csv, calib_, opts);
}

std::optional<SensorEvent> EurocSource::next() {
  const bool have_imu = i_imu_ < imu_.size();
  const bool have_frame = i_frame_ < frames_.size();
  if (!have_imu && !have_frame) return std::nullopt;
  // imu first at equal times
  if (have_imu && (!have_frame || imu_[i_imu_].t_ns <= frames_[i_frame_].t_imu_ns)) return imu_[i_imu_++];
  const size_t i = i_frame_++;
  CameraFrame frame;
  frame.t_ns = frames_[i].t_ns;
  frame.camera = frames_[i].camera;
  frame.source_name = frames_[i].path;
  // this frame's image: the one decoded ahead, or now; then start on the next (a decoding error surfaces here)
  frame.image = ahead_.valid() ? ahead_.get() : readFrame(i);
  if (i_frame_ < frames_.size()) ahead_ = std::async(std::launch::async, &EurocSource::readFrame, this, i_frame_);
  return frame;
}

cv::Mat EurocSource::readFrame(size_t i) const {
  const FrameRef& f = frames_[i];
  cv::Mat image = cv::imread(f.path, cv::IMREAD_GRAYSCALE);
  if (image.empty()) throw InputError(f.path, 0, "cannot read image");
  const CameraModel& cam = f.camera == 0 ? calib_.camera : calib_.extra_cameras[static_cast<size_t>(f.camera - 1)].camera;
  if (image.cols != cam.width || image.rows != cam.height)
    throw InputError(f.path, 0, "image is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                                    ", calibration says " + std::to_string(cam.width) + "x" +
                                    std::to_string(cam.height));
  return image;
}

std::string EurocSource::describe() const {
  return "EuRoC folder " + dir_ + " (" + std::to_string(imu_.size()) + " IMU samples, " +
         std::to_string(frames_.size()) + " frames" +
         (calib_.numCameras() > 1 ? " of " + std::to_string(calib_.numCameras()) + " cameras" : "") + ")";
}

}  // namespace tagvio
