#include "ros_source.hpp"

#include <chrono>

#include <opencv2/imgproc.hpp>

namespace tagvio::ros_node {
namespace {
double wallNow() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

RosTopicSource::RosTopicSource(ros::NodeHandle& nh, const std::string& image_topic, const std::string& imu_topic,
                               Calibration calib, double max_image_delay_s)
    : calib_(std::move(calib)), max_delay_ns_(static_cast<int64_t>(max_image_delay_s * 1e9)), image_topic_(image_topic),
      imu_topic_(imu_topic) {
  calib_.extra_cameras.clear();  // one image topic: cam0's
  // queues deep enough for a bag played faster than real time: nothing may be lost between the two topics
  imu_sub_ = nh.subscribe(imu_topic, 100000, &RosTopicSource::onImu, this, ros::TransportHints().tcpNoDelay());
  image_sub_ = nh.subscribe(image_topic, 1000, &RosTopicSource::onImage, this, ros::TransportHints().tcpNoDelay());
}

std::string RosTopicSource::describe() const {
  return "ROS topics " + image_topic_ + " (sensor_msgs/Image) and " + imu_topic_ + " (sensor_msgs/Imu)";
}

void RosTopicSource::onImu(const sensor_msgs::Imu::ConstPtr& m) {
  ImuSample s;
  s.t_ns = static_cast<int64_t>(m->header.stamp.toNSec());
  s.gyro = Vec3(m->angular_velocity.x, m->angular_velocity.y, m->angular_velocity.z);
  s.accel = Vec3(m->linear_acceleration.x, m->linear_acceleration.y, m->linear_acceleration.z);
  std::lock_guard<std::mutex> lock(mutex_);
  ++n_imu_;
  if (s.t_ns <= last_imu_ns_ || !s.gyro.allFinite() || !s.accel.allFinite()) {
    ++dropped_;  // out of order or not finite: a live stream cannot be refused, the sample is skipped
    return;
  }
  last_imu_ns_ = s.t_ns;
  imu_.push_back(s);
  ready_.notify_one();
}

void RosTopicSource::onImage(const sensor_msgs::Image::ConstPtr& m) {
  CameraFrame f;
  f.t_ns = static_cast<int64_t>(m->header.stamp.toNSec());
  const int w = static_cast<int>(m->width), h = static_cast<int>(m->height);
  if (m->encoding == "mono8" && m->step >= m->width && m->data.size() >= size_t(h) * m->step) {
    f.image = cv::Mat(h, w, CV_8UC1, const_cast<uint8_t*>(m->data.data()), m->step).clone();
  } else if ((m->encoding == "bgr8" || m->encoding == "rgb8") && m->data.size() >= size_t(h) * m->step) {
    cv::Mat c(h, w, CV_8UC3, const_cast<uint8_t*>(m->data.data()), m->step);
    cv::cvtColor(c, f.image, m->encoding == "bgr8" ? cv::COLOR_BGR2GRAY : cv::COLOR_RGB2GRAY);
  } else {
    ROS_WARN_THROTTLE(5.0, "tagvio: image encoding %s not read (mono8, bgr8, rgb8)", m->encoding.c_str());
    return;
  }
  f.source_name = image_topic_ + " stamp " + std::to_string(f.t_ns);
  std::lock_guard<std::mutex> lock(mutex_);
  ++n_frames_;
  if (f.t_ns <= last_frame_ns_) {
    ++dropped_;
    return;
  }
  const int64_t shift_ns = static_cast<int64_t>(std::llround(calib_.timeshift_cam_imu * 1e9));
  if (f.t_ns + shift_ns < last_emitted_imu_ns_) {
    ++late_;  // the filter has gone past it
    return;
  }
  if (last_frame_ns_ != INT64_MIN) frame_interval_ns_ = f.t_ns - last_frame_ns_;
  last_frame_ns_ = f.t_ns;
  arrivals_.emplace_back(f.t_ns, wallNow());
  while (arrivals_.size() > 256) arrivals_.pop_front();
  frames_.push_back(std::move(f));
  ready_.notify_one();
}

std::optional<SensorEvent> RosTopicSource::next() {
  const int64_t shift_ns = static_cast<int64_t>(std::llround(calib_.timeshift_cam_imu * 1e9));
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    // the older of the next IMU sample and the next frame, a frame only once the IMU has reached its time (the
    // IMU topic is in stamp order: every sample before the frame is then here, and at equal times it goes first)
    if (!frames_.empty() && (imu_.empty() || frames_.front().t_ns + shift_ns < imu_.front().t_ns) &&
        last_imu_ns_ >= frames_.front().t_ns + shift_ns) {
      CameraFrame f = std::move(frames_.front());
      frames_.pop_front();
      return SensorEvent(std::move(f));
    }
    // an IMU sample before the next queued frame; with none queued, one in the first half of the interval after
    // the newest frame, or one the IMU is max_image_delay ahead of
    const bool before_next_frame = last_frame_ns_ != INT64_MIN && frame_interval_ns_ > 0 && !imu_.empty() &&
                                   imu_.front().t_ns < last_frame_ns_ + shift_ns + frame_interval_ns_ / 2;
    if (!imu_.empty() && ((!frames_.empty() && imu_.front().t_ns <= frames_.front().t_ns + shift_ns) ||
                          (frames_.empty() && (before_next_frame || imu_.front().t_ns + max_delay_ns_ <= last_imu_ns_)))) {
      const ImuSample s = imu_.front();
      imu_.pop_front();
      last_emitted_imu_ns_ = s.t_ns;
      return SensorEvent(s);
    }
    if (!ros::ok()) return std::nullopt;
    ready_.wait_for(lock, std::chrono::milliseconds(50));
  }
}

double RosTopicSource::arrival(int64_t t_cam_ns) const {
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto it = arrivals_.rbegin(); it != arrivals_.rend(); ++it)
    if (it->first == t_cam_ns) return it->second;
  return -1.0;
}

long RosTopicSource::framesReceived() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return n_frames_;
}

long RosTopicSource::framesLate() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return late_;
}

long RosTopicSource::imuReceived() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return n_imu_;
}

}  // namespace tagvio::ros_node
