#include "tagvio/io/rosbag_source.hpp"

#include <algorithm>
#include <cmath>
#include <optional>
#include <set>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <sensor_msgs/CompressedImage.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>

#include "tagvio/core/errors.hpp"

namespace tagvio {
namespace {

// the bag's topics and types, for messages about a missing one
std::string topicList(const rosbag::Bag& bag) {
  rosbag::View all(bag);
  std::set<std::string> seen;
  for (const rosbag::ConnectionInfo* c : all.getConnections()) seen.insert(c->topic + " (" + c->datatype + ")");
  std::string s;
  for (const auto& t : seen) s += (s.empty() ? "" : ", ") + t;
  return s.empty() ? "none" : s;
}

// the type of `topic` in the bag, empty if it has none
std::string topicType(const rosbag::Bag& bag, const std::string& topic) {
  rosbag::View v(bag, rosbag::TopicQuery(topic));
  for (const rosbag::ConnectionInfo* c : v.getConnections()) return c->datatype;
  return {};
}

// an Image message as 8-bit grey
cv::Mat toGray(const sensor_msgs::Image& m, const std::string& where) {
  const int w = static_cast<int>(m.width), h = static_cast<int>(m.height);
  const std::string& e = m.encoding;
  const int channels = e == "mono8" ? 1 : e == "mono16" ? 1 : (e == "bgr8" || e == "rgb8") ? 3 : (e == "bgra8" || e == "rgba8") ? 4 : 0;
  if (channels == 0) throw InputError(where, 0, "image encoding '" + e + "' (tagvio reads mono8, mono16, bgr8, rgb8, bgra8, rgba8)");
  const size_t bytes = e == "mono16" ? 2 : static_cast<size_t>(channels);
  if (w <= 0 || h <= 0 || m.step < static_cast<size_t>(w) * bytes || m.data.size() < static_cast<size_t>(h) * m.step)
    throw InputError(where, 0, "image of " + std::to_string(w) + "x" + std::to_string(h) + ", step " +
                                   std::to_string(m.step) + ", with " + std::to_string(m.data.size()) + " bytes of data");
  if (e == "mono16") {
    cv::Mat src(h, w, CV_16UC1, const_cast<uint8_t*>(m.data.data()), m.step), out;
    if (m.is_bigendian) throw InputError(where, 0, "big-endian mono16 images are not read");
    src.convertTo(out, CV_8U, 1.0 / 256.0);
    return out;
  }
  cv::Mat src(h, w, CV_8UC(channels), const_cast<uint8_t*>(m.data.data()), m.step), out;
  if (channels == 1) return src.clone();
  const int code = e == "bgr8" ? cv::COLOR_BGR2GRAY : e == "rgb8" ? cv::COLOR_RGB2GRAY : e == "bgra8" ? cv::COLOR_BGRA2GRAY : cv::COLOR_RGBA2GRAY;
  cv::cvtColor(src, out, code);
  return out;
}

int64_t stampNs(const ros::Time& t) { return static_cast<int64_t>(t.toNSec()); }

}  // namespace

bool isRosbag(const std::string& path) { return path.size() > 4 && path.compare(path.size() - 4, 4, ".bag") == 0; }

namespace {
// one camera's image topic, read one message at a time
struct ImageStream {
  int camera = 0;
  std::string topic;
  bool compressed = false;
  int64_t shift_ns = 0;         // its timeshift_cam_imu
  std::unique_ptr<rosbag::View> view;
  rosbag::View::iterator it;
  long index = 0;               // messages on the topic read so far
  int64_t last_stamp = INT64_MIN;
  std::optional<CameraFrame> ahead;  // the next frame inside the time window, read but not yet given out
};
}  // namespace

struct RosbagSource::Images {
  rosbag::Bag bag;
  std::vector<ImageStream> streams;  // cam0, cam1, ...
};

RosbagSource::RosbagSource(const std::string& bag_path, const SourceOptions& opts, const BagTopics& topics)
    : path_(bag_path), topics_(topics), opts_(opts), images_(std::make_unique<Images>()) {
  if (!opts.calibration)
    throw InputError(bag_path, 0, "a ROS bag carries no calibration: give one (tagvio run --calib camchain-imucam.yaml, "
                                  "or EuRoC mav0/cam0/sensor.yaml and mav0/imu0/sensor.yaml beside the bag)");
  calib_ = *opts.calibration;
  Images& im = *images_;
  try {
    im.bag.open(bag_path, rosbag::bagmode::Read);
  } catch (const rosbag::BagException& e) {
    throw InputError(bag_path, 0, std::string("cannot read the ROS bag: ") + e.what());
  }
  const std::string imu_type = topicType(im.bag, topics.imu), image_type = topicType(im.bag, topics.image);
  if (imu_type != "sensor_msgs/Imu")
    throw InputError(bag_path, 0, "no sensor_msgs/Imu on topic " + topics.imu + " (--imu-topic); the bag has: " + topicList(im.bag));
  if (image_type != "sensor_msgs/Image" && image_type != "sensor_msgs/CompressedImage")
    throw InputError(bag_path, 0, "no sensor_msgs/Image or CompressedImage on topic " + topics.image +
                                      " (--image-topic); the bag has: " + topicList(im.bag));
  // cam0 on the image topic; camera k of the calibration on /camK/image_raw (EuRoC's names) while the bag has it
  auto addStream = [&](int k, const std::string& topic, const std::string& type) {
    ImageStream st;
    st.camera = k;
    st.topic = topic;
    st.compressed = type == "sensor_msgs/CompressedImage";
    st.shift_ns = static_cast<int64_t>(std::llround(calib_.cameraCalibration(k).timeshift_cam_imu * 1e9));
    im.streams.push_back(std::move(st));
  };
  addStream(0, topics.image, image_type);
  const int wanted = opts.max_cameras > 0 ? std::min(opts.max_cameras, calib_.numCameras()) : calib_.numCameras();
  for (int k = 1; k < wanted; ++k) {
    const std::string topic = "/cam" + std::to_string(k) + "/image_raw", type = topicType(im.bag, topic);
    if (type != "sensor_msgs/Image" && type != "sensor_msgs/CompressedImage") break;
    addStream(k, topic, type);
  }
  calib_.extra_cameras.resize(im.streams.size() - 1);

  // every IMU sample in the time window, in stamp order
  std::vector<long> lines;
  try {
    rosbag::View v(im.bag, rosbag::TopicQuery(topics.imu));
    long index = 0;
    for (const rosbag::MessageInstance& m : v) {
      ++index;
      const auto msg = m.instantiate<sensor_msgs::Imu>();
      if (!msg) continue;
      ImuSample s;
      s.t_ns = stampNs(msg->header.stamp);
      s.gyro = Vec3(msg->angular_velocity.x, msg->angular_velocity.y, msg->angular_velocity.z);
      s.accel = Vec3(msg->linear_acceleration.x, msg->linear_acceleration.y, msg->linear_acceleration.z);
      const std::string where = bag_path + " " + topics.imu + " message " + std::to_string(index);
      if (!s.gyro.allFinite() || !s.accel.allFinite()) throw InputError(where, 0, "a sample that is not finite");
      if (!imu_.empty() && s.t_ns <= imu_.back().t_ns)
        throw InputError(where, 0, "stamp " + std::to_string(s.t_ns) + " ns does not increase (previous " +
                                       std::to_string(imu_.back().t_ns) + ")");
      if (s.t_ns < opts.t_begin_ns || s.t_ns > opts.t_end_ns) continue;
      imu_.push_back(s);
      lines.push_back(index);
    }
    // the frames' times for the stream checks: their record times (reading the stamps would read every image)
    std::vector<int64_t> frame_times;
    for (ImageStream& st : im.streams) {
      rosbag::View frames(im.bag, rosbag::TopicQuery(st.topic));
      for (const rosbag::MessageInstance& m : frames) {
        const int64_t t = stampNs(m.getTime()) + st.shift_ns;
        if (t < opts.t_begin_ns || t > opts.t_end_ns) continue;
        ++frames_;
        if (st.camera == 0) frame_times.push_back(t);
      }
      st.view = std::make_unique<rosbag::View>(im.bag, rosbag::TopicQuery(st.topic));
      st.it = st.view->begin();
    }
    checkStreams(imu_, lines, bag_path + " " + topics.imu + " message", frame_times, bag_path + " " + topics.image, calib_, opts);
  } catch (const rosbag::BagException& e) {
    throw InputError(bag_path, 0, std::string("cannot read the ROS bag: ") + e.what());
  }
}

RosbagSource::~RosbagSource() = default;

std::string RosbagSource::describe() const {
  std::string topics;
  for (const ImageStream& st : images_->streams) topics += (topics.empty() ? "" : ", ") + st.topic;
  return "ROS bag " + path_ + " (" + std::to_string(imu_.size()) + " IMU samples on " + topics_.imu + ", " +
         std::to_string(frames_) + " frames on " + topics + ")";
}

namespace {
// the stream's next frame inside the time window into st.ahead (if it has one left)
void readAhead(ImageStream& st, const std::string& path, const SourceOptions& opts) {
  while (!st.ahead && st.it != st.view->end()) {
    const rosbag::MessageInstance m = *st.it;  // a copy: the iterator owns the one it points at
    ++st.it;
    ++st.index;
    const std::string where = path + " " + st.topic + " message " + std::to_string(st.index);
    CameraFrame f;
    f.camera = st.camera;
    if (st.compressed) {
      const auto msg = m.instantiate<sensor_msgs::CompressedImage>();
      if (!msg) continue;
      f.t_ns = stampNs(msg->header.stamp);
      f.image = cv::imdecode(msg->data, cv::IMREAD_GRAYSCALE);
      if (f.image.empty()) throw InputError(where, 0, "cannot decode the " + msg->format + " image");
    } else {
      const auto msg = m.instantiate<sensor_msgs::Image>();
      if (!msg) continue;
      f.t_ns = stampNs(msg->header.stamp);
      f.image = toGray(*msg, where);
    }
    if (f.t_ns <= st.last_stamp)
      throw InputError(where, 0, "stamp " + std::to_string(f.t_ns) + " ns does not increase (previous " +
                                     std::to_string(st.last_stamp) + ")");
    st.last_stamp = f.t_ns;
    if (f.t_ns + st.shift_ns < opts.t_begin_ns || f.t_ns + st.shift_ns > opts.t_end_ns) continue;
    f.source_name = where;
    st.ahead = std::move(f);
  }
}
}  // namespace

std::optional<SensorEvent> RosbagSource::next() {
  Images& im = *images_;
  // every camera's next frame, read ahead so that the IMU samples before them go first; then the earliest event, the
  // IMU first at equal times and the cameras of one instant in camera order
  ImageStream* first = nullptr;
  try {
    for (ImageStream& st : im.streams) {
      readAhead(st, path_, opts_);
      if (st.ahead && (!first || st.ahead->t_ns + st.shift_ns < first->ahead->t_ns + first->shift_ns)) first = &st;
    }
  } catch (const rosbag::BagException& e) {
    throw InputError(path_, 0, std::string("cannot read the ROS bag: ") + e.what());
  }
  const bool have_imu = i_imu_ < imu_.size();
  if (!have_imu && !first) return std::nullopt;
  if (have_imu && (!first || imu_[i_imu_].t_ns <= first->ahead->t_ns + first->shift_ns)) return imu_[i_imu_++];
  CameraFrame f = std::move(*first->ahead);
  first->ahead.reset();
  return f;
}

}  // namespace tagvio
