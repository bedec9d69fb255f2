// The OpenCV line charts of eval/chart.hpp and the ANEES plot drawn with them: ticks, where samples land on the
// linear and the log axis, and clear errors.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "tagvio/core/errors.hpp"
#include "tagvio/eval/chart.hpp"
#include "tagvio/eval/montecarlo.hpp"

namespace tagvio::eval {
namespace {
namespace fs = std::filesystem;

fs::path tempFile(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("tagvio_chart_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d / name;
}

// the row of the line of colour `bgr` in column `col`: anti-aliased pixels are that colour blended with the white
// background, so each pixel whose darkening (255 - p) points the colour's way counts by how dark it is; -1 if none
double rowOf(const cv::Mat& img, int col, const cv::Vec3b& bgr) {
  const cv::Vec3d c(255.0 - bgr[0], 255.0 - bgr[1], 255.0 - bgr[2]);
  double sum = 0, weight = 0;
  for (int r = 0; r < img.rows; ++r) {
    const cv::Vec3b p = img.at<cv::Vec3b>(r, col);
    const cv::Vec3d d(255.0 - p[0], 255.0 - p[1], 255.0 - p[2]);
    if (cv::norm(d) < 0.2 * cv::norm(c) || d.dot(c) < 0.995 * cv::norm(d) * cv::norm(c)) continue;
    sum += r * cv::norm(d);
    weight += cv::norm(d);
  }
  return weight > 0 ? sum / weight : -1.0;
}

const cv::Vec3b kFirst(180, 119, 31), kSecond(14, 127, 255), kThird(44, 160, 44);  // the palette's first three

ChartLine flat(double y) { return {"", {0.0, 10.0}, {y, y}}; }

TEST(Chart, TicksAreRoundStepsInsideTheRange) {
  EXPECT_EQ(niceTicks(-0.9, 30.9, 7), (std::vector<double>{0, 5, 10, 15, 20, 25, 30}));
  EXPECT_EQ(niceTicks(0.0, 18.0, 4), (std::vector<double>{0, 5, 10, 15}));
  const std::vector<double> t = niceTicks(0.0, 0.9, 4);  // 0.2 apart: 0 .. 0.8
  ASSERT_EQ(t.size(), 5u);
  EXPECT_NEAR(t[4], 0.8, 1e-12);
  EXPECT_TRUE(niceTicks(1.0, 1.0).empty());
}

// three levels on a linear axis land evenly spaced; on a log axis, 10 lands midway between 1 and 100
TEST(Chart, SamplesLandWhereTheirAxisPutsThem) {
  ChartPanel lin;
  lin.y_min = 0.0;
  lin.y_max = 10.0;
  lin.lines = {flat(2.0), flat(8.0), flat(5.0)};
  ChartPanel log = lin;
  log.log_y = true;
  log.y_min = 0.1;
  log.y_max = 1000.0;
  log.lines = {flat(1.0), flat(100.0), flat(10.0)};
  const fs::path png = tempFile("levels.png");
  for (const ChartPanel& p : {lin, log}) {
    writeChart({p}, ChartOptions{}, png.string());
    const cv::Mat img = cv::imread(png.string());
    ASSERT_FALSE(img.empty());
    const int col = img.cols / 3;  // clear of the legend (none here) and the axis labels
    const double a = rowOf(img, col, kFirst), b = rowOf(img, col, kSecond), c = rowOf(img, col, kThird);
    ASSERT_GT(a, 0);
    ASSERT_GT(b, 0);
    ASSERT_GT(c, 0);
    EXPECT_GT(a - b, 0.5 * ChartOptions{}.panel_height_px) << "the larger value is higher up";
    EXPECT_NEAR(c, 0.5 * (a + b), 1.0) << (p.log_y ? "log" : "linear") << " axis";
  }
}

TEST(Chart, RejectsAnEmptyRangeAndAnUnwritableFile) {
  ChartPanel p;
  p.y_min = p.y_max = 1.0;
  EXPECT_THROW(writeChart({p}, {}, tempFile("x.png").string()), ConfigError);
  p.y_max = 2.0;
  p.log_y = true;
  p.y_min = 0.0;
  EXPECT_THROW(writeChart({p}, {}, tempFile("x.png").string()), ConfigError);
  p.log_y = false;
  EXPECT_THROW(writeChart({p}, {}, "/nonexistent_dir/x.png"), RuntimeFailure);
}

TEST(AneesPlot, NamesTheLineOfAMalformedRow) {
  const fs::path csv = tempFile("anees.csv");
  {
    std::ofstream f(csv);
    f << "#quantity,dim,t_s,anees,count,band_lo,band_hi\npose,6,0.05,6.1,20,4.5,7.6\npose,6,0.10,nan,20,4.5,7.6\n";
  }
  try {
    plotAnees(csv.string(), tempFile("anees.png").string(), "");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(csv.string() + ":3"), std::string::npos) << e.what();
  }
}

// a study far from consistent (ANEES 40x its dimension) gets a log axis on that panel and is still drawn whole
TEST(AneesPlot, DrawsEveryGroupPresent) {
  const fs::path csv = tempFile("anees2.csv"), png = tempFile("anees2.png");
  {
    std::ofstream f(csv);
    f << "#quantity,dim,t_s,anees,count,band_lo,band_hi\n";
    for (int k = 0; k < 50; ++k) {
      const double t = 0.05 * k;
      f << "pose,6," << t << ",240,20,4.5,7.6\n"
        << "velocity,3," << t << ",3.1,20,2.0,4.1\n"
        << "tag4,6," << t << ",6.0,20,4.5,7.6\n"
        << "nis,8," << t << ",8.2,200,7.6,8.4\n";
    }
  }
  plotAnees(csv.string(), png.string(), "a title");
  const cv::Mat img = cv::imread(png.string());
  ASSERT_FALSE(img.empty());
  // four panels (position / orientation absent): taller than three, shorter than five
  ChartOptions o;
  EXPECT_GT(img.rows, 4 * o.panel_height_px);
  EXPECT_LT(img.rows, 5 * o.panel_height_px + 100);
  EXPECT_EQ(img.cols, o.width_px);
}

}  // namespace
}  // namespace tagvio::eval
