// tagvio_ros: the estimator as a ROS 1 node. Subscribes to a camera and an IMU topic, publishes
//   /tagvio/odometry      nav_msgs/Odometry per frame, after its update
//   /tagvio/odometry_imu  nav_msgs/Odometry per IMU sample (the low-latency estimate, propagated from the last update)
//   /tf                   ref -> imu, per IMU sample
//   /tagvio/tags          nav_msgs/Odometry per estimated tag after every frame (child frame tag_<id>)
// Poses are T_ref_imu with their 6x6 covariance, rotation part about the parent frame's axes (ROS's convention;
// the filter's own rotation error is body-side: it is rotated here); twists are in the child (IMU) frame.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nav_msgs/Odometry.h>
#include <ros/ros.h>
#include <tf2_msgs/TFMessage.h>

#include "ros_source.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/io/calibration_io.hpp"
#include "tagvio/pipeline.hpp"

namespace {
namespace fs = std::filesystem;
using namespace tagvio;

double wallNow() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// a pose and its covariance in ROS's layout: [dp; dtheta] with dtheta about the parent frame's axes
void fillPose(geometry_msgs::PoseWithCovariance& out, const Pose& T, const Mat6& P_body) {
  out.pose.position.x = T.p.x();
  out.pose.position.y = T.p.y();
  out.pose.position.z = T.p.z();
  out.pose.orientation.w = T.q.w();
  out.pose.orientation.x = T.q.x();
  out.pose.orientation.y = T.q.y();
  out.pose.orientation.z = T.q.z();
  Mat6 J = Mat6::Identity();
  J.bottomRightCorner<3, 3>() = T.R();  // right (body) rotation error -> left (parent) one
  const Mat6 P = J * P_body * J.transpose();
  for (int i = 0; i < 36; ++i) out.covariance[size_t(i)] = P(i / 6, i % 6);
}

nav_msgs::Odometry odometry(int64_t t_ns, const std::string& frame, const std::string& child, const Pose& T,
                            const Mat6& P_pose, const Vec3& v_ref, const Mat3& P_vel, const Vec3& w, double var_w) {
  nav_msgs::Odometry o;
  o.header.stamp.fromNSec(static_cast<uint64_t>(std::max<int64_t>(t_ns, 0)));
  o.header.frame_id = frame;
  o.child_frame_id = child;
  fillPose(o.pose, T, P_pose);
  const Mat3 Rt = T.R().transpose();
  const Vec3 v = Rt * v_ref;
  const Mat3 Pv = Rt * P_vel * Rt.transpose();
  o.twist.twist.linear.x = v.x();
  o.twist.twist.linear.y = v.y();
  o.twist.twist.linear.z = v.z();
  o.twist.twist.angular.x = w.x();
  o.twist.twist.angular.y = w.y();
  o.twist.twist.angular.z = w.z();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) o.twist.covariance[size_t(6 * i + j)] = Pv(i, j);
  for (int i = 3; i < 6; ++i) o.twist.covariance[size_t(7 * i)] = var_w;
  return o;
}

int runNode(int argc, char** argv) {
  ros::init(argc, argv, "tagvio");  // takes the ROS remappings (__name:=, topic:=) out of argv
  CLI::App app{"tagvio_ros: the tagvio estimator as a ROS 1 node"};
  std::string calib, imu_yaml, config, out, image_topic = "/cam0/image_raw", imu_topic = "/imu0", frame = "tagvio_ref";
  int reference = -2;
  double max_image_delay = 0.25;
  app.add_option("--calib", calib,
                 "Kalibr camchain-imucam.yaml (cam0), or an EuRoC folder whose mav0/cam0 and mav0/imu0 sensor.yaml "
                 "files hold the calibration")
      ->required();
  app.add_option("--imu", imu_yaml, "Kalibr imu.yaml (IMU noise and rate), with a Kalibr --calib");
  app.add_option("--config", config, "YAML config with `filter:` and `detector:` sections");
  app.add_option("--image-topic", image_topic, "sensor_msgs/Image topic")->capture_default_str();
  app.add_option("--imu-topic", imu_topic, "sensor_msgs/Imu topic")->capture_default_str();
  app.add_option("--frame", frame, "frame id of the workspace frame (the reference tag's)")->capture_default_str();
  app.add_option("--reference-tag", reference, "id of the tag defining the workspace frame (-1: first seen)");
  app.add_option("--out", out, "also write the `tagvio run` outputs into this folder when the node stops");
  app.add_option("--max-image-delay", max_image_delay,
                 "how long an image may arrive after the IMU samples of its time [s]; a later one is dropped")
      ->capture_default_str();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  Calibration cal;
  if (fs::is_directory(calib)) {
    const fs::path root = fs::is_directory(fs::path(calib) / "mav0") ? fs::path(calib) / "mav0" : fs::path(calib);
    cal = readEurocCalibration((root / "cam0" / "sensor.yaml").string(), (root / "imu0" / "sensor.yaml").string());
  } else {
    cal = readKalibrCamchain(calib, imu_yaml.empty() ? ImuNoise{} : readKalibrImuYaml(imu_yaml));
  }
  RunOptions opts;
  if (!config.empty()) loadRunConfig(config, opts);
  if (reference != -2) opts.filter.tags.reference_id = reference;
  opts.out_dir = out;
  opts.progress = false;
  opts.keep_history = false;

  ros::NodeHandle nh;
  ros::Publisher pub_odom = nh.advertise<nav_msgs::Odometry>("/tagvio/odometry", 100);
  ros::Publisher pub_imu = nh.advertise<nav_msgs::Odometry>("/tagvio/odometry_imu", 1000);
  ros::Publisher pub_tf = nh.advertise<tf2_msgs::TFMessage>("/tf", 1000);
  ros::Publisher pub_tags = nh.advertise<nav_msgs::Odometry>("/tagvio/tags", 1000);
  if (!(max_image_delay > 0.0 && max_image_delay <= 10.0)) throw ConfigError("--max-image-delay must be in (0, 10] s");
  ros_node::RosTopicSource source(nh, image_topic, imu_topic, cal, max_image_delay);
  ros::AsyncSpinner spinner(1);
  spinner.start();
  const double var_w = cal.imu.gyro_noise * cal.imu.gyro_noise * cal.imu.rate_hz;
  const int64_t shift_ns = static_cast<int64_t>(std::llround(cal.timeshift_cam_imu * 1e9));
  std::vector<double> latency;

  opts.on_state = [&](const EstState& e, int) {
    pub_odom.publish(odometry(e.t_ns, frame, "imu", e.T_ref_imu, e.P_pose, e.v_ref, e.P_vel, e.omega_imu, var_w));
  };
  opts.on_frame = [&](const TagEkf& ekf, int64_t t_imu) {
    const double arrived = source.arrival(t_imu - shift_ns);
    if (arrived > 0) latency.push_back(wallNow() - arrived);
    if (!ekf.initialised()) return;
    for (int id : ekf.tagIds()) {
      const auto T = ekf.tagPose(id);
      const auto P = ekf.tagCovariance(id);
      if (!T || !P) continue;
      pub_tags.publish(odometry(t_imu, frame, "tag_" + std::to_string(id), *T, *P, Vec3::Zero(), Mat3::Zero(),
                                Vec3::Zero(), 0.0));
    }
  };
  opts.on_imu = [&](const TagEkf& ekf) {
    const FilterState s = ekf.state();
    pub_imu.publish(odometry(s.t_ns, frame, "imu", s.T_ref_imu, ekf.poseCovariance(), s.v_ref,
                             ekf.velocityCovariance(), s.body_rate, var_w));
    tf2_msgs::TFMessage tf;
    geometry_msgs::TransformStamped t;
    t.header.stamp.fromNSec(static_cast<uint64_t>(std::max<int64_t>(s.t_ns, 0)));
    t.header.frame_id = frame;
    t.child_frame_id = "imu";
    t.transform.translation.x = s.T_ref_imu.p.x();
    t.transform.translation.y = s.T_ref_imu.p.y();
    t.transform.translation.z = s.T_ref_imu.p.z();
    t.transform.rotation.w = s.T_ref_imu.q.w();
    t.transform.rotation.x = s.T_ref_imu.q.x();
    t.transform.rotation.y = s.T_ref_imu.q.y();
    t.transform.rotation.z = s.T_ref_imu.q.z();
    tf.transforms.push_back(t);
    pub_tf.publish(tf);
  };
  ROS_INFO("tagvio: %s -> /tagvio/odometry, /tagvio/odometry_imu, /tf, /tagvio/tags", source.describe().c_str());
  const RunResult r = runEstimator(source, opts);
  spinner.stop();
  std::sort(latency.begin(), latency.end());
  const auto pct = [&](double q) { return latency.empty() ? 0.0 : latency[size_t(q * double(latency.size() - 1))]; };
  std::printf("tagvio_ros: %ld frames (%ld late, dropped) and %ld IMU samples received, %ld estimates; latency from "
              "image arrival to its odometry: median %.2f ms, 95 %% %.2f ms, max %.2f ms\n",
              source.framesReceived(), source.framesLate(), source.imuReceived(), r.n_states, pct(0.5) * 1e3,
              pct(0.95) * 1e3, pct(1.0) * 1e3);
  for (const std::string& w : r.warnings()) std::printf("%s\n", w.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return runNode(argc, argv);
  } catch (const InputError& e) {
    std::cerr << "tagvio_ros: error: " << e.what() << "\n";
    return 2;
  } catch (const ConfigError& e) {
    std::cerr << "tagvio_ros: configuration error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "tagvio_ros: failure: " << e.what() << "\n";
    return 3;
  }
}
