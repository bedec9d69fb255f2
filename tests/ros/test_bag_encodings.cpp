// The bag source reads what cameras publish besides mono8: a bgr8 image and a PNG CompressedImage of the same grey
// pixels give `tagvio run` the estimates of the mono8 bag, byte for byte.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <sensor_msgs/CompressedImage.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/Imu.h>

#include "cli_helpers.hpp"

namespace {
namespace fs = std::filesystem;
using tagvio::test::runCli;
using tagvio::test::slurp;

// the bag again, its images as bgr8 (compressed = false) or as PNG CompressedImage
void rewrite(const fs::path& in, const fs::path& out, bool compressed) {
  rosbag::Bag src(in.string(), rosbag::bagmode::Read), dst(out.string(), rosbag::bagmode::Write);
  rosbag::View view(src);
  for (const rosbag::MessageInstance& m : view) {
    if (auto imu = m.instantiate<sensor_msgs::Imu>()) dst.write(m.getTopic(), m.getTime(), *imu);
    auto img = m.instantiate<sensor_msgs::Image>();
    if (!img) continue;
    const cv::Mat gray(static_cast<int>(img->height), static_cast<int>(img->width), CV_8UC1, img->data.data(), img->step);
    if (compressed) {
      sensor_msgs::CompressedImage c;
      c.header = img->header;
      c.format = "mono8; png compressed";
      cv::imencode(".png", gray, c.data);
      dst.write(m.getTopic(), m.getTime(), c);
    } else {
      sensor_msgs::Image b = *img;
      cv::Mat bgr;
      cv::cvtColor(gray, bgr, cv::COLOR_GRAY2BGR);
      b.encoding = "bgr8";
      b.step = b.width * 3;
      b.data.assign(bgr.data, bgr.data + bgr.total() * 3);
      dst.write(m.getTopic(), m.getTime(), b);
    }
  }
}
}  // namespace

TEST(BagEncodings, ColourAndCompressedImagesGiveTheMono8Estimates) {
  const fs::path d = fs::temp_directory_path() / ("tagvio_bagenc_" + std::to_string(::getpid()));
  fs::remove_all(d);
  const auto sim = runCli("simulate --scene " + std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml --duration 2 " +
                          "--seed 8 --quiet --bag --out " + d.string());
  ASSERT_EQ(sim.code, 0) << sim.output;
  rewrite(d / "data.bag", d / "bgr.bag", false);
  rewrite(d / "data.bag", d / "png.bag", true);
  const auto mono = runCli("run " + (d / "data.bag").string() + " --out " + (d / "M").string());
  ASSERT_EQ(mono.code, 0) << mono.output;
  ASSERT_FALSE(slurp(d / "M" / "states.csv").empty());
  for (const char* name : {"bgr", "png"}) {
    const auto r = runCli("run " + (d / (std::string(name) + ".bag")).string() + " --out " + (d / name).string());
    ASSERT_EQ(r.code, 0) << r.output;
    EXPECT_EQ(slurp(d / name / "states.csv"), slurp(d / "M" / "states.csv")) << name;
    EXPECT_EQ(slurp(d / name / "frames.csv"), slurp(d / "M" / "frames.csv")) << name;
  }
  fs::remove_all(d);
}
