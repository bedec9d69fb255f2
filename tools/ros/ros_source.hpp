#pragma once
/// @file ros_source.hpp
/// Live ROS 1 topics as a SensorSource: subscriber callbacks queue sensor_msgs/Imu and sensor_msgs/Image messages,
/// next() hands them out in stamp order. A frame is handed out once the IMU has reached its stamp (so the filter
/// has propagated up to it, as with a recording); two topics arrive over two connections, so the order between
/// them is restored here. next() blocks until an event is ready, and returns nothing once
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
  RosTopicSource(ros::NodeHandle& nh, const std::string& image_topic, const std::string& imu_topic, Calibration calib);
  const Calibration& calibration() const override { return calib_; }
  std::optional<SensorEvent> next() override;
  std::string describe() const override;
  /// Wall-clock time [s] at which the frame stamped t_cam_ns arrived (for the latency figure), -1 if unknown.
  double arrival(int64_t t_cam_ns) const;
  long framesReceived() const;
  long imuReceived() const;

 private:
  void onImu(const sensor_msgs::Imu::ConstPtr& m);
  void onImage(const sensor_msgs::Image::ConstPtr& m);
  Calibration calib_;
  std::string image_topic_, imu_topic_;
  ros::Subscriber imu_sub_, image_sub_;
  mutable std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<ImuSample> imu_;
  std::deque<CameraFrame> frames_;
  std::deque<std::pair<int64_t, double>> arrivals_;  // (t_cam_ns, wall time) of recent frames
  int64_t last_imu_ns_ = INT64_MIN, last_frame_ns_ = INT64_MIN;
  long n_imu_ = 0, n_frames_ = 0, dropped_ = 0;
};

}  // namespace tagvio::ros_node
