#include <gtest/gtest.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/tag_family.hpp"

using tagvio::TagFamily;

TEST(TagFamily, KnownFamiliesHaveAprilTagGeometry) {
  EXPECT_EQ(TagFamily("tag36h11").numIds(), 587);
  EXPECT_EQ(TagFamily("tag36h11").widthAtBorder(), 8);
  EXPECT_EQ(TagFamily("tag36h11").totalWidth(), 10);
  EXPECT_EQ(TagFamily("tag25h9").numIds(), 35);
  EXPECT_EQ(TagFamily("tag16h5").numIds(), 30);
  TagFamily grid("aprilgrid");
  EXPECT_EQ(grid.widthAtBorder(), 10);
  EXPECT_EQ(grid.totalWidth(), 12);
  EXPECT_EQ(grid.numIds(), 587);
}

TEST(TagFamily, UnknownFamilyThrowsNamingIt) {
  try {
    TagFamily f("tag99h1");
    FAIL() << "no exception";
  } catch (const tagvio::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("tag99h1"), std::string::npos);
  }
  EXPECT_THROW(TagFamily("tag36h11").render(587, 4), tagvio::ConfigError);
}

TEST(TagFamily, RenderHasQuietZoneAndBlackBorder) {
  for (const char* name : {"tag36h11", "tag25h9", "tag16h5", "aprilgrid"}) {
    TagFamily f(name);
    const int ppc = 3;
    cv::Mat im = f.render(0, ppc);
    const int W = f.totalWidth();
    ASSERT_EQ(im.rows, W * ppc);
    const int q = (W - f.widthAtBorder()) / 2;  // quiet-zone cells
    const int bw = (f.widthAtBorder() == 10) ? 2 : 1;  // black border cells
    auto cell = [&](int cx, int cy) { return im.at<uint8_t>(cy * ppc + 1, cx * ppc + 1); };
    for (int i = 0; i < W; ++i) {
      EXPECT_EQ(cell(i, 0), 255) << name;
      EXPECT_EQ(cell(0, i), 255) << name;
    }
    for (int b = 0; b < bw; ++b)
      for (int i = q; i < W - q; ++i) {
        EXPECT_EQ(cell(i, q + b), 0) << name << " border cell " << i;
        EXPECT_EQ(cell(q + b, i), 0) << name;
      }
  }
}

TEST(TagFamily, MoveTransfersOwnership) {
  TagFamily a("tag25h9");
  TagFamily b(std::move(a));
  EXPECT_EQ(b.numIds(), 35);
  EXPECT_EQ(a.raw(), nullptr);
}
