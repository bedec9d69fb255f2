// Printable tag sheets and AprilGrid boards: rendered pages decode back to what was asked for, bad options throw.
#include <gtest/gtest.h>

#include <algorithm>
#include <functional>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/frontend/tag_sheet.hpp"

using tagvio::AprilGridOptions;
using tagvio::AprilGridSheet;
using tagvio::ConfigError;
using tagvio::DetectorConfig;
using tagvio::TagDetection;
using tagvio::TagDetector;
using tagvio::TagSheet;
using tagvio::TagSheetOptions;
using tagvio::Vec2;

namespace {

std::vector<TagDetection> detect(const cv::Mat& page, const std::string& family) {
  DetectorConfig cfg;
  cfg.family = family;
  cfg.quad_decimate = 1.0;
  return TagDetector(cfg).detect(page);
}

Vec2 centre(const TagDetection& d) {
  return (d.corners_px[0] + d.corners_px[1] + d.corners_px[2] + d.corners_px[3]) / 4.0;
}

bool inside(const cv::Rect& r, const Vec2& p) {
  return p.x() >= r.x && p.x() <= r.x + r.width && p.y() >= r.y && p.y() <= r.y + r.height;
}

// runs f, expects a ConfigError whose message contains every one of `parts`
void expectConfigError(const std::function<void()>& f, const std::vector<std::string>& parts) {
  try {
    f();
    ADD_FAILURE() << "no ConfigError; expected one mentioning '" << parts.front() << "'";
  } catch (const ConfigError& e) {
    const std::string what = e.what();
    for (const auto& p : parts) EXPECT_NE(what.find(p), std::string::npos) << "'" << p << "' not in: " << what;
  }
}

}  // namespace

TEST(TagSheet, ParseIdsExpandsRangesInOrder) {
  EXPECT_EQ(tagvio::parseIds("0-5,7"), (std::vector<int>{0, 1, 2, 3, 4, 5, 7}));
  EXPECT_EQ(tagvio::parseIds("9,3-4,12"), (std::vector<int>{9, 3, 4, 12}));
  EXPECT_EQ(tagvio::parseIds("42"), (std::vector<int>{42}));
}

TEST(TagSheet, BadIdRangesThrowNamingTheProblem) {
  expectConfigError([] { tagvio::parseIds("5-3"); }, {"5-3", "end before start"});
  expectConfigError([] { tagvio::parseIds("1,2,1"); }, {"tag id 1", "twice"});
  expectConfigError([] { tagvio::parseIds("0-3,2-4"); }, {"tag id 2", "twice"});
  expectConfigError([] { tagvio::parseIds("1,x"); }, {"'x'", "not a non-negative integer"});
  expectConfigError([] { tagvio::parseIds("-3"); }, {"not a non-negative integer"});
  expectConfigError([] { tagvio::parseIds("1,,2"); }, {"not a non-negative integer"});
  expectConfigError([] { tagvio::parseIds("1,"); }, {"trailing comma"});
  expectConfigError([] { tagvio::parseIds(""); }, {"empty"});
}

TEST(TagSheet, RenderedSheetDecodesBackToTheRequestedIds) {
  // 150 dpi: a 30 mm tag is 177 px across, 22 px per cell for tag36h11
  const std::map<std::string, std::vector<int>> cases = {
      {"tag36h11", {0, 1, 2, 3, 4, 5, 7, 586}}, {"tag25h9", {3, 4, 5, 6, 9}}, {"aprilgrid", {10, 0, 35}}};
  for (const auto& [family, ids] : cases) {
    SCOPED_TRACE(family);
    TagSheetOptions o;
    o.family = family;
    o.ids = ids;
    o.size_m = 0.03;
    o.dpi = 150.0;
    const TagSheet sheet = tagvio::renderTagSheet(o);
    ASSERT_EQ(sheet.image.type(), CV_8UC1);
    // A4 portrait at 150 dpi
    EXPECT_EQ(sheet.image.cols, 1240);
    EXPECT_EQ(sheet.image.rows, 1754);
    EXPECT_EQ(sheet.family, family);
    EXPECT_EQ(sheet.ids, ids);
    EXPECT_DOUBLE_EQ(sheet.tag_size_mm, 30.0);
    EXPECT_NEAR(sheet.px_per_mm, 150.0 / 25.4, 1e-12);
    ASSERT_EQ(sheet.tag_rects.size(), ids.size());

    std::set<int> found;
    for (const auto& d : detect(sheet.image, family)) {
      found.insert(d.id);
      // each tag where the sheet says it is, at its true printed size
      const size_t k = std::find(ids.begin(), ids.end(), d.id) - ids.begin();
      ASSERT_LT(k, ids.size()) << "unexpected id " << d.id;
      EXPECT_TRUE(inside(sheet.tag_rects[k], centre(d))) << "id " << d.id;
      for (int i = 0; i < 4; ++i)
        EXPECT_NEAR((d.corners_px[(i + 1) % 4] - d.corners_px[i]).norm(), 30.0 * sheet.px_per_mm, 1.5) << "id " << d.id;
    }
    EXPECT_EQ(found, std::set<int>(ids.begin(), ids.end()));
  }
}

TEST(TagSheet, BadSheetOptionsThrowWithAClearMessage) {
  TagSheetOptions o;
  o.size_m = 0.03;
  o.family = "tag99h9";
  expectConfigError([&] { tagvio::renderTagSheet(o); }, {"unknown tag family", "tag99h9"});
  o.family = "tag36h11";
  o.ids = {3, 587};
  expectConfigError([&] { tagvio::renderTagSheet(o); }, {"tag id 587", "outside family tag36h11", "0..586"});
  o.ids = {-1};
  expectConfigError([&] { tagvio::renderTagSheet(o); }, {"tag id -1", "outside"});
  o.ids = {2, 2};
  expectConfigError([&] { tagvio::renderTagSheet(o); }, {"tag id 2", "twice"});
  o.ids = {};
  expectConfigError([&] { tagvio::renderTagSheet(o); }, {"no tag ids"});
  o.ids = tagvio::parseIds("0-99");
  expectConfigError([&] { tagvio::renderTagSheet(o); }, {"100 tags", "do not fit", "at most"});
  o.ids = {0};
  o.size_m = 0.16;  // 200 mm with its quiet zone
  expectConfigError([&] { tagvio::renderTagSheet(o); }, {"does not fit on an A4 page", "at most 152.0 mm"});
  o.size_m = 0.0;
  expectConfigError([&] { tagvio::renderTagSheet(o); }, {"tag size"});
  o.size_m = 0.03;
  o.dpi = 10.0;
  expectConfigError([&] { tagvio::renderTagSheet(o); }, {"dpi"});
}

TEST(TagSheet, AprilGridHasTheRequestedNumberOfTags) {
  AprilGridOptions o;
  o.rows = 5;
  o.cols = 4;
  o.size_m = 0.03;
  o.spacing = 0.3;
  o.dpi = 150.0;
  const AprilGridSheet grid = tagvio::renderAprilGrid(o);
  ASSERT_EQ(grid.image.type(), CV_8UC1);
  EXPECT_EQ(grid.image.size(), cv::Size(1240, 1754));
  EXPECT_EQ(grid.rows, 5);
  EXPECT_EQ(grid.cols, 4);
  EXPECT_DOUBLE_EQ(grid.tag_size_mm, 30.0);
  EXPECT_DOUBLE_EQ(grid.gap_mm, 9.0);
  EXPECT_DOUBLE_EQ(grid.board_width_mm, 4 * 30.0 + 5 * 9.0);
  EXPECT_DOUBLE_EQ(grid.board_height_mm, 5 * 30.0 + 6 * 9.0);
  ASSERT_EQ(grid.tag_rects.size(), 20u);

  // AprilTag's segmentation joins the board's corner squares to the tags they touch, so on a perfect render
  // the whole page decodes only in part; each tag is decoded on its own, cut out of the page onto white
  const int margin = grid.tag_rects[0].width / 4;
  std::map<int, Vec2> at;
  for (int id = 0; id < 20; ++id) {
    const cv::Rect r = grid.tag_rects[id];
    cv::Mat patch(r.height + 2 * margin, r.width + 2 * margin, CV_8UC1, cv::Scalar(255));
    grid.image(r).copyTo(patch(cv::Rect(margin, margin, r.width, r.height)));
    const auto dets = detect(patch, "aprilgrid");
    ASSERT_EQ(dets.size(), 1u) << "id " << id;
    EXPECT_EQ(dets[0].id, id);
    EXPECT_NEAR((dets[0].corners_px[1] - dets[0].corners_px[0]).norm(), 30.0 * grid.px_per_mm, 1.5) << "id " << id;
    at[id] = centre(dets[0]) + Vec2(r.x - margin, r.y - margin);
    // a black square of side gap diagonally off each corner of the tag, none beside its edges
    const int g = static_cast<int>(9.0 * grid.px_per_mm);
    for (const cv::Point& corner : {r.tl(), cv::Point(r.br().x, r.y), r.br(), cv::Point(r.x, r.br().y)}) {
      const int sx = corner.x == r.x ? -1 : 1, sy = corner.y == r.y ? -1 : 1;
      EXPECT_EQ(grid.image.at<uchar>(corner.y + sy * g / 2, corner.x + sx * g / 2), 0) << "id " << id;
    }
    EXPECT_EQ(grid.image.at<uchar>(r.y + r.height / 2, r.x - g / 2), 255) << "id " << id;
  }
  // Kalibr's numbering: id = row * cols + col, row 0 at the bottom, columns left to right; one pitch = size + gap
  const double pitch_px = 39.0 * grid.px_per_mm;
  EXPECT_NEAR(at[1].x() - at[0].x(), pitch_px, 1.0);
  EXPECT_NEAR(at[0].y() - at[4].y(), pitch_px, 1.0);
  EXPECT_NEAR(at[19].x() - at[16].x(), 3 * pitch_px, 1.0);
  EXPECT_NEAR(at[0].y() - at[16].y(), 4 * pitch_px, 1.0);

  // the whole page, seen as a camera would (tags about 40 px across): only the board's ids, each once
  cv::Mat seen;
  cv::resize(grid.image, seen, cv::Size(), 0.25, 0.25, cv::INTER_AREA);
  std::set<int> ids;
  for (const auto& d : detect(seen, "aprilgrid")) {
    EXPECT_TRUE(ids.insert(d.id).second) << "id " << d.id << " twice";
    EXPECT_TRUE(d.id >= 0 && d.id < 20) << "id " << d.id;
    EXPECT_TRUE(inside(grid.tag_rects[std::clamp(d.id, 0, 19)], centre(d) * 4.0)) << "id " << d.id;
  }
  EXPECT_GE(ids.size(), 10u);
}

TEST(TagSheet, BadAprilGridOptionsThrowWithAClearMessage) {
  AprilGridOptions o;
  o.family = "tag36h11";
  expectConfigError([&] { tagvio::renderAprilGrid(o); }, {"aprilgrid", "tag36h11"});
  o.family = "nope";
  expectConfigError([&] { tagvio::renderAprilGrid(o); }, {"unknown tag family", "nope"});
  o.family = "aprilgrid36h11";  // the alias is accepted
  EXPECT_NO_THROW(tagvio::renderAprilGrid(o));
  o.family = "aprilgrid";
  o.spacing = 3.0;
  expectConfigError([&] { tagvio::renderAprilGrid(o); }, {"spacing", "(0, 2]"});
  o.spacing = 0.3;
  o.rows = 0;
  expectConfigError([&] { tagvio::renderAprilGrid(o); }, {"row", "0x6"});
  o.rows = 30;
  o.cols = 30;
  o.size_m = 0.001;
  expectConfigError([&] { tagvio::renderAprilGrid(o); }, {"30x30", "more tags", "587"});
  o.rows = 6;
  o.cols = 6;
  o.size_m = 0.05;
  expectConfigError([&] { tagvio::renderAprilGrid(o); }, {"6x6", "does not fit on an A4 page"});
}
