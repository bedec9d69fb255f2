// tagvio_ros against `tagvio run`: a simulated dataset (written as a ROS bag) is replayed through a rosmaster on
// the loopback interface into the node, which must publish, frame for frame, the estimates `tagvio run` makes on
// the same bag. The test starts and stops rosmaster and the node itself.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <mutex>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nav_msgs/Odometry.h>
#include <ros/ros.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>

#include "cli_helpers.hpp"

namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

int sh(const std::string& cmd) {
  const int s = std::system(cmd.c_str());
  return WIFEXITED(s) ? WEXITSTATUS(s) : -1;
}

// a child process running `argv` with its output in `log`
pid_t spawn(const std::vector<std::string>& argv, const std::string& log) {
  const pid_t pid = fork();
  if (pid == 0) {
    FILE* f = std::fopen(log.c_str(), "w");
    if (f) {
      dup2(fileno(f), 1);
      dup2(fileno(f), 2);
    }
    std::vector<char*> a;
    for (const auto& s : argv) a.push_back(const_cast<char*>(s.c_str()));
    a.push_back(nullptr);
    execvp(a[0], a.data());
    _exit(127);
  }
  return pid;
}

bool portOpen(int port) {
  const int s = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  const bool ok = connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  close(s);
  return ok;
}

int waitExit(pid_t pid, double timeout_s) {
  const auto end = Clock::now() + std::chrono::duration<double>(timeout_s);
  int status = 0;
  while (Clock::now() < end) {
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  return -2;
}

using tagvio::test::csvRows;
using tagvio::test::slurp;

}  // namespace

TEST(RosNode, PublishesTheEstimatesOfTagvioRun) {
  const fs::path d = fs::temp_directory_path() / ("tagvio_ros_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d / "home");
  const std::string tagvio = TAGVIO_BINARY;
  ASSERT_EQ(sh(tagvio + " simulate --scene " + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml --duration 3 " +
               "--seed 6 --quiet --bag --out " + (d / "D").string() + " > " + (d / "sim.log").string() + " 2>&1"), 0);
  // the printed tag sizes, as a user configures them (the node has no scene description to take them from)
  {
    std::ifstream tags(d / "D" / "mav0" / "tags_groundtruth" / "data.csv");
    std::ofstream cfg(d / "tags.yaml");
    cfg << "filter:\n  tags:\n    sizes: {";
    bool first = true;
    for (std::string line; std::getline(tags, line);) {
      if (line.empty() || line[0] == '#') continue;
      std::stringstream ss(line);
      std::string id, family, size;
      std::getline(ss, id, ',');
      std::getline(ss, family, ',');
      std::getline(ss, size, ',');
      cfg << (first ? "" : ", ") << id << ": " << size;
      first = false;
    }
    cfg << "}\n";
  }
  const std::string config = (d / "tags.yaml").string();
  ASSERT_EQ(sh(tagvio + " run " + (d / "D" / "data.bag").string() + " --config " + config + " --out " +
               (d / "E").string() + " > " + (d / "run.log").string() + " 2>&1"), 0);

  // rosmaster on a port of its own, on loopback
  const int port = 20000 + ::getpid() % 20000;
  const std::string master = "http://127.0.0.1:" + std::to_string(port);
  setenv("ROS_MASTER_URI", master.c_str(), 1);
  setenv("ROS_IP", "127.0.0.1", 1);
  setenv("ROS_HOME", (d / "home").c_str(), 1);
  setenv("ROS_LOG_DIR", (d / "home").c_str(), 1);
  const pid_t master_pid = spawn({"rosmaster", "--core", "-p", std::to_string(port)}, (d / "master.log").string());
  const auto t0 = Clock::now();
  while (!portOpen(port) && Clock::now() - t0 < std::chrono::seconds(20)) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  ASSERT_TRUE(portOpen(port)) << slurp(d / "master.log");

  // a generous image delay: a loaded CI machine must not drop a frame the recording has
  const pid_t node = spawn({TAGVIO_ROS_BINARY, "--calib", (d / "D").string(), "--config", config, "--out", (d / "N").string(),
                            "--max-image-delay", "2"},
                           (d / "node.log").string());

  // the test's own node: replays the bag, listens to the odometry
  int argc = 1;
  char name[] = "tagvio_test";
  char* argv[] = {name, nullptr};
  ros::init(argc, argv, "tagvio_test_player", ros::init_options::NoSigintHandler | ros::init_options::AnonymousName);
  std::vector<nav_msgs::Odometry> odom;
  std::mutex odom_mutex;
  {
    ros::NodeHandle nh;
    ros::Subscriber sub = nh.subscribe<nav_msgs::Odometry>("/tagvio/odometry", 10000, [&](const nav_msgs::Odometry::ConstPtr& m) {
      std::lock_guard<std::mutex> lock(odom_mutex);
      odom.push_back(*m);
    });
    ros::Publisher pub_imu = nh.advertise<sensor_msgs::Imu>("/imu0", 100000);
    ros::Publisher pub_img = nh.advertise<sensor_msgs::Image>("/cam0/image_raw", 1000);
    ros::AsyncSpinner spinner(1);
    spinner.start();
    const auto t1 = Clock::now();
    while ((pub_imu.getNumSubscribers() == 0 || pub_img.getNumSubscribers() == 0 || sub.getNumPublishers() == 0) &&
           Clock::now() - t1 < std::chrono::seconds(30))
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    ASSERT_GT(pub_imu.getNumSubscribers(), 0u) << slurp(d / "node.log");
    ASSERT_GT(pub_img.getNumSubscribers(), 0u);
    // a connection counts on the publisher's side before the subscriber's side has finished it: give it time
    std::this_thread::sleep_for(std::chrono::seconds(1));

    // every message in record order, in real time (as a sensor, or `rosbag play`, sends them)
    rosbag::Bag bag((d / "D" / "data.bag").string(), rosbag::bagmode::Read);
    rosbag::View view(bag);
    long frames = 0;
    const auto start = Clock::now();
    const ros::Time first = view.getBeginTime();
    for (const rosbag::MessageInstance& m : view) {
      std::this_thread::sleep_until(start + std::chrono::nanoseconds((m.getTime() - first).toNSec()));
      if (auto i = m.instantiate<sensor_msgs::Imu>()) pub_imu.publish(*i);
      if (auto i = m.instantiate<sensor_msgs::Image>()) {
        pub_img.publish(*i);
        ++frames;
      }
    }
    // every frame's estimate (the last frame's, if the IMU ends before it, never comes)
    const auto t2 = Clock::now();
    const auto expected = csvRows(d / "E" / "states.csv");
    ASSERT_EQ(static_cast<long>(expected.size()), frames);
    for (;;) {
      {
        std::lock_guard<std::mutex> lock(odom_mutex);
        if (static_cast<long>(odom.size()) >= frames - 1) break;
      }
      if (Clock::now() - t2 > std::chrono::seconds(60)) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    spinner.stop();
    std::lock_guard<std::mutex> lock(odom_mutex);
    ASSERT_GE(static_cast<long>(odom.size()), frames - 1) << slurp(d / "node.log");
    // frame for frame the estimates of `tagvio run` on the bag
    double worst = 0;
    for (size_t k = 0; k < odom.size(); ++k) {
      const auto& o = odom[k];
      EXPECT_EQ(static_cast<int64_t>(o.header.stamp.toNSec()), static_cast<int64_t>(expected[k][0])) << k;
      worst = std::max({worst, std::abs(o.pose.pose.position.x - expected[k][1]),
                        std::abs(o.pose.pose.position.y - expected[k][2]), std::abs(o.pose.pose.position.z - expected[k][3])});
      EXPECT_NEAR(o.pose.pose.orientation.w, expected[k][4], 1e-9) << k;
      EXPECT_GT(o.pose.covariance[0], 0.0);
    }
    EXPECT_LT(worst, 1e-9) << "positions differ by " << worst << " m";
    ASSERT_FALSE(odom.empty());
    EXPECT_EQ(odom.front().header.frame_id, "tagvio_ref");
    EXPECT_EQ(odom.front().child_frame_id, "imu");
  }
  ros::shutdown();
  kill(node, SIGINT);
  EXPECT_EQ(waitExit(node, 30), 0) << slurp(d / "node.log");
  const std::string log = slurp(d / "node.log");
  EXPECT_NE(log.find("latency from image arrival to its odometry"), std::string::npos) << log;
  std::printf("%s", log.substr(log.find("tagvio_ros:") == std::string::npos ? 0 : log.find("tagvio_ros:")).c_str());
  kill(master_pid, SIGINT);
  waitExit(master_pid, 10);
  fs::remove_all(d);
}
