// The detector section of a run configuration: config/vi_sensor.yaml spells out the detector defaults, and bad keys
// or values name the file and line.
#include <gtest/gtest.h>

#include <fstream>
#include <iterator>
#include <string>

#include "tagvio/core/errors.hpp"
#include "tagvio/pipeline.hpp"

namespace tagvio {
namespace {

const std::string kViSensor = std::string(TAGVIO_SOURCE_DIR) + "/config/vi_sensor.yaml";

std::string readFile(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

std::string parseError(const std::string& yaml) {
  try {
    parseDetectorConfig(yaml, "cfg.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "no exception";
}

TEST(RunConfig, ViSensorDetectorSectionIsTheDetectorDefaults) {
  const std::string text = readFile(kViSensor);
  const DetectorConfig c = parseDetectorConfig(text, kViSensor), d;
  EXPECT_EQ(c.family, d.family);
  EXPECT_EQ(c.quad_decimate, d.quad_decimate);
  EXPECT_EQ(c.quad_sigma, d.quad_sigma);
  EXPECT_EQ(c.refine_edges, d.refine_edges);
  EXPECT_EQ(c.subpixel_edges, d.subpixel_edges);
  EXPECT_EQ(c.threads, d.threads);
  EXPECT_EQ(c.max_hamming, d.max_hamming);
  EXPECT_EQ(c.min_decision_margin, d.min_decision_margin);
  EXPECT_EQ(c.max_edge_offset_px, d.max_edge_offset_px);
  EXPECT_EQ(c.grid_spacing, d.grid_spacing);
  for (const char* key : {"family:", "quad_decimate:", "quad_sigma:", "refine_edges:", "subpixel_edges:", "threads:",
                          "max_hamming:", "min_decision_margin:", "max_edge_offset_px:", "grid_spacing:"})
    EXPECT_NE(text.find(std::string("  ") + key), std::string::npos) << key << " is not in config/vi_sensor.yaml";
}

TEST(RunConfig, BadDetectorKeysNameTheFileAndLine) {
  EXPECT_NE(parseError("detector:\n  family: tag36h11\n  grid_spacnig: 0.3\n").find("cfg.yaml:3"), std::string::npos);
  EXPECT_NE(parseError("detector:\n  max_edge_offset_px: [1]\n").find("cfg.yaml:2"), std::string::npos);
  EXPECT_NE(parseError("detector:\n  family: tag99h1\n").find("cfg.yaml:2"), std::string::npos);
  EXPECT_NE(parseError("detector:\n  family: aprilgrid\n  grid_spacing: 2\n").find("cfg.yaml:3"), std::string::npos);
  EXPECT_NE(parseError("detector:\n  max_edge_offset_px: -1\n").find("cfg.yaml:2"), std::string::npos);
}

// several families: a YAML list (or a comma-separated string); a family twice or aprilgrid among others refused
TEST(RunConfig, DetectorFamilyListIsRead) {
  EXPECT_EQ(parseDetectorConfig("detector:\n  family: [tag36h11, tag25h9]\n", "cfg.yaml").family, "tag36h11,tag25h9");
  EXPECT_EQ(parseDetectorConfig("detector:\n  family: tag16h5\n", "cfg.yaml").family, "tag16h5");
  EXPECT_NE(parseError("detector:\n  family: [tag36h11, tag36h11]\n").find("cfg.yaml:2"), std::string::npos);
  EXPECT_NE(parseError("detector:\n  threads: 1\n  family: [aprilgrid, tag25h9]\n").find("cfg.yaml:3"),
            std::string::npos);
}

}  // namespace
}  // namespace tagvio
