// tag maps: YAML round trip, malformed input, AprilGrid board geometry against the real data's board coordinates.
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/pnp.hpp"
#include "tagvio/core/tag_map.hpp"

namespace tagvio {
namespace {

std::string tmpPath(const std::string& name) { return ::testing::TempDir() + "/" + name; }

TEST(TagMap, SaveLoadRoundTrip) {
  TagMap m;
  m.reference_tag = 4;
  TagMapEntry a;
  a.id = 4;
  a.size = 0.088;
  TagMapEntry b;
  b.id = 300;
  b.size = 0.16;
  b.T_ref_tag = Pose(expQuat(Vec3(0.1, -0.7, 2.0)), Vec3(0.5, -0.25, 0.125));
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) b.covariance(i, j) = 1e-6 * (1 + i + j) + (i == j ? 1e-4 : 0.0);
  b.times_seen = 42;
  m.tags = {a, b};
  const std::string path = tmpPath("map_roundtrip.yaml");
  saveTagMap(m, path);
  const TagMap r = loadTagMap(path);
  EXPECT_EQ(r.reference_tag, 4);
  ASSERT_EQ(r.tags.size(), 2u);
  const TagMapEntry* rb = r.find(300);
  ASSERT_NE(rb, nullptr);
  EXPECT_EQ(rb->times_seen, 42);
  EXPECT_DOUBLE_EQ(rb->size, 0.16);
  EXPECT_LT((rb->T_ref_tag.matrix() - b.T_ref_tag.matrix()).norm(), 1e-15);
  EXPECT_EQ((rb->covariance - b.covariance).norm(), 0.0);
  EXPECT_EQ(r.find(5), nullptr);
  std::remove(path.c_str());
}

TEST(TagMap, MalformedYamlNamesFileAndLine) {
  const std::string bad = "frame: ref\ntags:\n  - id: 1\n    size: [0.1\n";
  try {
    parseTagMap(bad, "bad.yaml");
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.yaml:"), std::string::npos) << e.what();
  }
  const std::string missing = "tags:\n  - id: 1\n    size: 0.1\n    p: [0, 0, 0]\n";
  try {
    parseTagMap(missing, "m.yaml");
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("q_wxyz"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("m.yaml:2"), std::string::npos) << e.what();
  }
  EXPECT_THROW(parseTagMap("tags:\n  - id: 1\n    size: 0.1\n    p: [0, 0]\n    q_wxyz: [1, 0, 0, 0]\n", "x"), InputError);
  EXPECT_THROW(loadTagMap("/nonexistent/dir/map.yaml"), InputError);
}

// board corners against the board coordinates recorded in the real data (README: tag 1 bottom-left at x = 0.1144)
TEST(TagMap, AprilGridMatchesRecordedBoardCoordinates) {
  const TagMap m = aprilGridMap(AprilGridBoard{6, 6, 0.088, 0.3, 0});
  ASSERT_EQ(m.tags.size(), 36u);
  const std::string path = std::string(TAGVIO_SHARED_DATA_DIR) + "/euroc_imu_april/cam0/1404733410682800128.csv";
  std::ifstream in(path);
  ASSERT_TRUE(in) << path;
  std::string line;
  std::getline(in, line);
  int checked = 0;
  while (std::getline(in, line)) {
    double v[12];
    char comma;
    std::istringstream ss(line);
    for (int i = 0; i < 12; ++i) ss >> v[i] >> comma;
    const int id = int(v[10]), corner = int(v[11]);
    const TagMapEntry* e = m.find(id);
    ASSERT_NE(e, nullptr) << id;
    const Vec3 p = e->T_ref_tag * tagCornerInTag(corner, e->size);
    EXPECT_LT((p - Vec3(v[7], v[8], v[9])).norm(), 2e-6) << "tag " << id << " corner " << corner;
    ++checked;
  }
  EXPECT_GT(checked, 20);
  EXPECT_THROW(aprilGridMap(AprilGridBoard{0, 6, 0.088, 0.3, 0}), ConfigError);
}

}  // namespace
}  // namespace tagvio
