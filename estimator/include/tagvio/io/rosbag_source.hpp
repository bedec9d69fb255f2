#pragma once
/// @file rosbag_source.hpp
/// ROS 1 bags (`.bag`, read with Debian's librosbag-storage, no ROS runtime): `sensor_msgs/Imu` and
/// `sensor_msgs/Image` (mono8; bgr8, rgb8, bgra8, rgba8 and mono16 converted to 8-bit grey) or
/// `sensor_msgs/CompressedImage` on the image topic. Header stamps are the measurement times (the IMU stamp on the IMU
/// clock, the image stamp on the camera clock, t_imu = t_cam + timeshift_cam_imu as for every source); the bag's
/// record times are only its storage order. A bag carries no calibration: SourceOptions::calibration must be set
/// (`tagvio run --calib`, or the EuRoC sensor.yaml files of the folder the bag sits in).
///
/// A rig's further cameras: camera k of the calibration (k >= 1) on `/camK/image_raw`, EuRoC's name, read while the
/// bag has that topic (SourceOptions::max_cameras limits them); the calibration is cut to the cameras read.
///
/// IMU samples are read when the source opens (and checked with checkStreams, like a folder's); images one at a
/// time as next() reaches them. A topic that is missing or of another type is an InputError listing the bag's
/// topics; a stamp that does not increase names the topic and the message's index on it.
#include <memory>
#include <string>
#include <vector>

#include "tagvio/core/sensor.hpp"
#include "tagvio/io/sources.hpp"

namespace tagvio {

/// The topics of a bag (the EuRoC / VI-Sensor names by default).
struct BagTopics {
  std::string image = "/cam0/image_raw";
  std::string imu = "/imu0";
};

class RosbagSource : public SensorSource {
 public:
  RosbagSource(const std::string& bag_path, const SourceOptions& opts, const BagTopics& topics = {});
  ~RosbagSource() override;
  RosbagSource(const RosbagSource&) = delete;
  RosbagSource& operator=(const RosbagSource&) = delete;
  const Calibration& calibration() const override { return calib_; }
  std::optional<SensorEvent> next() override;
  std::string describe() const override;
  long sizeHint() const override { return static_cast<long>(imu_.size()) + frames_; }

 private:
  struct Images;  // the bag and its image view (rosbag types stay out of this header)
  std::string path_;
  BagTopics topics_;
  Calibration calib_;
  SourceOptions opts_;
  std::vector<ImuSample> imu_;
  size_t i_imu_ = 0;
  long frames_ = 0;
  std::unique_ptr<Images> images_;
};

/// Whether a path names a ROS 1 bag (ends in `.bag`).
bool isRosbag(const std::string& path);

}  // namespace tagvio
