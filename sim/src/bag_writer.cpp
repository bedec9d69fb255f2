#include "tagvio/sim/bag_writer.hpp"

#include <algorithm>
#include <filesystem>
#include <map>

#include <rosbag/bag.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>

#include "tagvio/core/errors.hpp"

namespace fs = std::filesystem;

namespace tagvio::sim {
namespace {
ros::Time rosTime(int64_t t_ns) { return ros::Time().fromNSec(static_cast<uint64_t>(std::max<int64_t>(t_ns, 0))); }
// a bag's record times start after 0
ros::Time recordTime(int64_t t_ns) { return rosTime(std::max<int64_t>(t_ns, 1)); }
}  // namespace

struct BagWriter::Bag {
  rosbag::Bag bag;
  uint32_t imu_seq = 0;
  std::map<int, uint32_t> image_seq;  // per camera
};

BagWriter::BagWriter(const std::string& path, bool overwrite, const BagTopics& topics)
    : path_(path), work_(path + ".partial"), topics_(topics), bag_(std::make_unique<Bag>()) {
  std::error_code ec;
  for (const std::string& p : {path_, work_})
    if (fs::exists(p, ec)) {
      if (!overwrite) throw ConfigError(p + " already exists (use --force to replace it)");
      fs::remove(p, ec);
      if (ec) throw RuntimeFailure("cannot remove " + p + ": " + ec.message());
    }
  try {
    bag_->bag.open(work_, rosbag::bagmode::Write);
  } catch (const rosbag::BagException& e) {
    throw RuntimeFailure("cannot create " + work_ + ": " + e.what());
  }
}

BagWriter::~BagWriter() = default;  // without finish() the bag stays <path>.partial

void BagWriter::write(const SimEvent& e) {
  if (finished_) throw RuntimeFailure("BagWriter::write after finish()");
  try {
    if (const auto* imu = std::get_if<SimImu>(&e)) {
      if (imu->dropped) return;
      sensor_msgs::Imu m;
      m.header.seq = bag_->imu_seq++;
      m.header.stamp = rosTime(imu->measured.t_ns);
      m.header.frame_id = "imu0";
      m.orientation_covariance[0] = -1.0;  // no orientation estimate (REP 145)
      m.angular_velocity.x = imu->measured.gyro.x();
      m.angular_velocity.y = imu->measured.gyro.y();
      m.angular_velocity.z = imu->measured.gyro.z();
      m.linear_acceleration.x = imu->measured.accel.x();
      m.linear_acceleration.y = imu->measured.accel.y();
      m.linear_acceleration.z = imu->measured.accel.z();
      bag_->bag.write(topics_.imu, recordTime(imu->measured.t_ns), m);
      return;
    }
    const auto& f = std::get<SimFrame>(e);
    if (f.dropped) return;
    if (f.image.empty() || f.image.type() != CV_8UC1)
      throw RuntimeFailure("BagWriter: frame " + std::to_string(f.index) +
                           " has no grey image (measurement-level simulations cannot be written as bags)");
    sensor_msgs::Image m;
    // cam0 on the image topic, a rig's further cameras on /camK/image_raw (EuRoC's names)
    const std::string cam = "cam" + std::to_string(f.camera);
    m.header.seq = bag_->image_seq[f.camera]++;
    m.header.stamp = rosTime(f.t_cam_ns);
    m.header.frame_id = cam;
    m.height = static_cast<uint32_t>(f.image.rows);
    m.width = static_cast<uint32_t>(f.image.cols);
    m.encoding = "mono8";
    m.is_bigendian = 0;
    m.step = m.width;
    m.data.resize(static_cast<size_t>(m.height) * m.step);
    for (int r = 0; r < f.image.rows; ++r)
      std::copy(f.image.ptr<uint8_t>(r), f.image.ptr<uint8_t>(r) + f.image.cols, m.data.begin() + long(r) * long(m.step));
    bag_->bag.write(f.camera == 0 ? topics_.image : "/" + cam + "/image_raw", recordTime(f.t_cam_ns), m);
  } catch (const rosbag::BagException& ex) {
    throw RuntimeFailure("cannot write " + work_ + ": " + ex.what());
  }
}

void BagWriter::finish() {
  if (finished_) return;
  finished_ = true;
  try {
    bag_->bag.close();
  } catch (const rosbag::BagException& ex) {
    throw RuntimeFailure("cannot write " + work_ + ": " + ex.what());
  }
  std::error_code ec;
  fs::rename(work_, path_, ec);
  if (ec) throw RuntimeFailure("cannot rename " + work_ + " to " + path_ + ": " + ec.message());
}

}  // namespace tagvio::sim
