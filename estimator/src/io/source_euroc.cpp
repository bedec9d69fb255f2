#include <cmath>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>

#include "tagvio/io/calibration_io.hpp"
#include "tagvio/core/csv.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/io/sources.hpp"

namespace fs = std::filesystem;

namespace tagvio {

std::vector<ImuSample> readImuCsv(const std::string& path) {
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
  }
  return out;
}

EurocSource::EurocSource(const std::string& dataset_dir, const SourceOptions& opts) {
  // accept the folder holding mav0/ or mav0 itself
  fs::path root(dataset_dir);
  if (fs::is_directory(root / "mav0")) root /= "mav0";
  if (!fs::is_directory(root / "imu0") || !fs::is_directory(root / "cam0"))
    throw InputError(dataset_dir, 0, "not an EuRoC/ASL folder (no mav0/imu0 and mav0/cam0)");
  dir_ = root.string();

  calib_ = opts.calibration ? *opts.calibration
                            : readEurocCalibration((root / "cam0" / "sensor.yaml").string(),
                                                   (root / "imu0" / "sensor.yaml").string());
  const int64_t shift_ns = static_cast<int64_t>(std::llround(calib_.timeshift_cam_imu * 1e9));

  // imu samples inside the time window
  for (const auto& s : readImuCsv((root / "imu0" / "data.csv").string()))
    if (s.t_ns >= opts.t_begin_ns && s.t_ns <= opts.t_end_ns) imu_.push_back(s);

  // frame list; images stay on disk until next() reaches them
  const std::string cam_csv = (root / "cam0" / "data.csv").string();
  CsvReader r(cam_csv, 2);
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
      frames_.push_back({t, (root / "cam0" / "data" / row.fields[1]).string()});
  }
}

std::optional<SensorEvent> EurocSource::next() {
  const int64_t shift_ns = static_cast<int64_t>(std::llround(calib_.timeshift_cam_imu * 1e9));
  const bool have_imu = i_imu_ < imu_.size();
  const bool have_frame = i_frame_ < frames_.size();
  if (!have_imu && !have_frame) return std::nullopt;
  // imu first at equal times
  if (have_imu && (!have_frame || imu_[i_imu_].t_ns <= frames_[i_frame_].t_ns + shift_ns)) return imu_[i_imu_++];
  const size_t i = i_frame_++;
  CameraFrame frame;
  frame.t_ns = frames_[i].t_ns;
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
  if (image.cols != calib_.camera.width || image.rows != calib_.camera.height)
    throw InputError(f.path, 0, "image is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                                    ", calibration says " + std::to_string(calib_.camera.width) + "x" +
                                    std::to_string(calib_.camera.height));
  return image;
}

std::string EurocSource::describe() const {
  return "EuRoC folder " + dir_ + " (" + std::to_string(imu_.size()) + " IMU samples, " +
         std::to_string(frames_.size()) + " frames)";
}

}  // namespace tagvio
