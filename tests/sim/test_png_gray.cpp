// The simulator's grey PNG encoder: OpenCV (libpng) decodes every file it writes to exactly the input pixels.
#include <gtest/gtest.h>

#include <random>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"
#include "tagvio/sim/png_gray.hpp"

using namespace tagvio;

namespace {

// a frame like a render: smooth shading, hard tag edges, noise, every value 0..255 somewhere
cv::Mat testImage(int w, int h, uint32_t seed) {
  cv::Mat img(h, w, CV_8UC1);
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> noise(-6, 6);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      int x = (u * 255) / std::max(1, w - 1);
      if ((u / 7 + v / 5) % 3 == 0) x = 255 - x;
      img.at<uint8_t>(v, u) = cv::saturate_cast<uint8_t>(x + noise(rng));
    }
  return img;
}

}  // namespace

TEST(PngGray, DecodesToTheSamePixelsAtEveryLevelAndSize) {
  for (const cv::Size sz : {cv::Size(752, 480), cv::Size(1, 1), cv::Size(3, 7), cv::Size(641, 2)})
    for (const int level : {0, 1, 3, 9})
      for (const bool huffman : {true, false}) {
        const cv::Mat img = testImage(sz.width, sz.height, 7u + static_cast<uint32_t>(level));
        const std::vector<unsigned char> png = sim::encodePngGray(img, level, huffman);
        const cv::Mat back = cv::imdecode(png, cv::IMREAD_UNCHANGED);
        ASSERT_FALSE(back.empty()) << sz << " level " << level;
        ASSERT_EQ(back.type(), CV_8UC1);
        ASSERT_EQ(back.size(), img.size());
        EXPECT_EQ(cv::norm(back, img, cv::NORM_INF), 0.0) << sz << " level " << level << " huffman " << huffman;
      }
}

// a view into a larger image (a row stride wider than the row) is encoded as the view
TEST(PngGray, EncodesARegionOfInterest) {
  const cv::Mat big = testImage(100, 60, 3);
  const cv::Mat roi = big(cv::Rect(13, 9, 41, 23));
  const cv::Mat back = cv::imdecode(sim::encodePngGray(roi, 1, true), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(back.size(), roi.size());
  EXPECT_EQ(cv::norm(back, roi, cv::NORM_INF), 0.0);
}

TEST(PngGray, RefusesOtherImagesAndLevelsAndNamesAnUnwritableFile) {
  EXPECT_THROW(sim::encodePngGray(cv::Mat(4, 4, CV_8UC3, cv::Scalar(1, 2, 3)), 1, true), ConfigError);
  EXPECT_THROW(sim::encodePngGray(cv::Mat(), 1, true), ConfigError);
  EXPECT_THROW(sim::encodePngGray(cv::Mat(4, 4, CV_8UC1, cv::Scalar(9)), 10, true), ConfigError);
  try {
    sim::writePngGray("/nonexistent-dir/frame.png", cv::Mat(4, 4, CV_8UC1, cv::Scalar(9)), 1, true);
    FAIL() << "expected a RuntimeFailure";
  } catch (const RuntimeFailure& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir/frame.png"), std::string::npos) << e.what();
  }
  // a full disk: the write or the close fails, and says which file
  EXPECT_THROW(sim::writePngGray("/dev/full", testImage(64, 64, 1), 0, true), RuntimeFailure);
}
