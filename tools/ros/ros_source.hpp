#pragma once
/// @file ros_source.hpp
/// Live ROS 1 topics as a SensorSource: subscriber callbacks queue sensor_msgs/Imu and sensor_msgs/Image messages,
/// next() hands them out in stamp order. Two topics arrive over two connections, and an image (large, and stamped
/// at its exposure) comes later than the IMU samples of its time, so the order is restored here: a frame is handed
/// out once the IMU has reached its stamp; an IMU sample once a frame stamped at or after it is queued, or while it
/// lies in the first half of the interval after the newest frame (the next frame, one interval on, cannot be
/// before it), or once the IMU is max_image_delay_s ahead of it (a frame arriving later than that, or none, is
/// given up: it would reach the filter out of order and be skipped). So the filter sees what it would see from a
/// recording, and the IMU-rate estimate trails the newest IMU sample by up to half a frame interval. next() blocks until an event is ready, and returns nothing once
/// ros::ok() turns false (SIGINT, rosnode kill) and the queue is drained.
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <string>

#include <ros/ros.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>

#include "tagvio/core/sensor.hpp"

namespace tagvio::ros_node {

class RosTopicSource : public SensorSource {
 public:
  RosTopicSource(ros::NodeHandle& nh, const std::string& image_topic, const std::string& imu_topic, Calibration calib,
                 double max_image_delay_s);
  const Calibration& calibration() const override { return calib_; }
  std::optional<SensorEvent> next() override;
  std::string describe() const override;
  /// Wall-clock time [s] at which the frame stamped t_cam_ns arrived (for the latency figure), -1 if unknown.
  double arrival(int64_t t_cam_ns) const;
  long framesReceived() const;
  long imuReceived() const;
  long framesLate() const;  ///< frames that came more than max_image_delay_s after the IMU of their time

 private:
  void onImu(const sensor_msgs::Imu::ConstPtr& m);
  void onImage(const sensor_msgs::Image::ConstPtr& m);
  Calibration calib_;
  int64_t max_delay_ns_;
  std::string image_topic_, imu_topic_;
  ros::Subscriber imu_sub_, image_sub_;
  mutable std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<ImuSample> imu_;
  std::deque<CameraFrame> frames_;
  std::deque<std::pair<int64_t, double>> arrivals_;  // (t_cam_ns, wall time) of recent frames
  int64_t last_imu_ns_ = INT64_MIN, last_frame_ns_ = INT64_MIN;
  long n_imu_ = 0, n_frames_ = 0, dropped_ = 0, late_ = 0;
  int64_t last_emitted_imu_ns_ = INT64_MIN;
  int64_t frame_interval_ns_ = 0;  // between the last two frames received
};

}  // namespace tagvio::ros_node
