#pragma once
/// @file bag_writer.hpp
/// A simulation as a ROS 1 bag (`tagvio simulate --bag`): every delivered IMU sample as `sensor_msgs/Imu` and every
/// delivered frame as a mono8 `sensor_msgs/Image`, on the EuRoC topic names (a stereo rig's cam1 on /cam1/image_raw), stamped like the EuRoC folder's rows
/// (IMU clock for the IMU, camera clock for the images) and recorded in stamp order. No ground truth and no
/// calibration: those stay in the EuRoC folder written beside it. Written as `<path>.partial`, renamed when finished.
#include <memory>
#include <string>

#include "tagvio/io/rosbag_source.hpp"
#include "tagvio/sim/simulator.hpp"

namespace tagvio::sim {

class BagWriter {
 public:
  /// Throws ConfigError if the bag exists and !overwrite, RuntimeFailure if it cannot be created.
  BagWriter(const std::string& path, bool overwrite, const BagTopics& topics = {});
  ~BagWriter();
  BagWriter(const BagWriter&) = delete;
  BagWriter& operator=(const BagWriter&) = delete;
  /// Append one event (dropped samples and frames are not written). Throws RuntimeFailure on I/O errors.
  void write(const SimEvent& e);
  /// Close the bag and rename it into place (idempotent).
  void finish();

 private:
  struct Bag;
  std::string path_, work_;
  BagTopics topics_;
  std::unique_ptr<Bag> bag_;
  bool finished_ = false;
};

}  // namespace tagvio::sim
