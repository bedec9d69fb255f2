// Filter configuration: the shipped files against the library defaults, the nested sections, and bad input refused
// with file and line.
#include <map>
#include <set>
#include <string>

#include <fstream>
#include <iterator>

#include <gtest/gtest.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/filter/filter_config.hpp"

namespace tagvio {
namespace {

const std::string kConfigDir = std::string(TAGVIO_SOURCE_DIR) + "/config/";

// the keys whose values differ between two configurations
std::set<std::string> differences(const FilterConfig& a, const FilterConfig& b) {
  const auto va = filterConfigValues(a), vb = filterConfigValues(b);
  std::set<std::string> d;
  for (size_t i = 0; i < va.size(); ++i)
    if (va[i].second != vb[i].second) d.insert(va[i].first);
  return d;
}

std::string messageOf(const std::string& yaml) {
  try {
    parseFilterConfig(yaml, "cfg.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "no exception";
}

// config/vi_sensor.yaml spells out the recommended settings: every key, each equal to the library default
TEST(FilterConfig, ViSensorFileIsTheLibraryDefaults) {
  const FilterConfig c = loadFilterConfig(kConfigDir + "vi_sensor.yaml");
  EXPECT_TRUE(differences(c, FilterConfig{}).empty());
  // every key is written out (a key missing from the file would hide a default from the reader)
  const std::string text = [&] {
    std::ifstream in(kConfigDir + "vi_sensor.yaml");
    return std::string(std::istreambuf_iterator<char>(in), {});
  }();
  for (const auto& [key, value] : filterConfigValues(FilterConfig{})) {
    const std::string leaf = key.substr(key.find('.') + 1) + ":";
    EXPECT_NE(text.find(leaf), std::string::npos) << key << " is not in config/vi_sensor.yaml";
  }
}

// every other shipped file differs from the defaults exactly in the keys its header documents
TEST(FilterConfig, OtherShippedFilesDifferOnlyWhereDocumented) {
  EXPECT_EQ(differences(loadFilterConfig(kConfigDir + "far_tags.yaml"), FilterConfig{}),
            (std::set<std::string>{"new_tags.max_rot_sigma", "new_tags.window_s", "startup.anchor_max_rot_sigma",
                                   "startup.window_s"}));
  EXPECT_EQ(differences(loadFilterConfig(kConfigDir + "euroc_aprilgrid.yaml"), FilterConfig{}),
            (std::set<std::string>{"update.sigma_px", "update.sigma_px_per_radps", "update.corner_bias_px",
                                   "update.chi2_threshold", "update.rejections_per_view", "update.max_tag_reinitialisations",
                                   "startup.sigma_gyro_bias", "corner_noise.model",
                                   "corner_noise.scale"}));
  EXPECT_EQ(differences(loadFilterConfig(kConfigDir + "online_calibration.yaml"), FilterConfig{}),
            (std::set<std::string>{"startup.window_s", "intrinsics.estimate", "time_offset.estimate"}));
  EXPECT_EQ(differences(loadFilterConfig(kConfigDir + "tag_size_unknown.yaml"), FilterConfig{}),
            (std::set<std::string>{"tag_size.estimate", "extrinsics.estimate"}));
}

// the time offset needs the start-up window (the velocity at the start): refused without it, at its line
TEST(FilterConfig, TimeOffsetNeedsTheStartUpWindow) {
  const std::string w = messageOf("filter:\n  intrinsics:\n    estimate: true\n  time_offset:\n    estimate: true\n");
  EXPECT_NE(w.find("cfg.yaml:5"), std::string::npos) << w;
  EXPECT_NE(w.find("startup.window_s"), std::string::npos) << w;
  const FilterConfig c = parseFilterConfig(
      "filter:\n  startup:\n    window_s: 0.5\n  time_offset:\n    estimate: true\n    sigma_s: 0.02\n", "cfg.yaml");
  EXPECT_TRUE(c.time_offset.estimate);
  EXPECT_DOUBLE_EQ(c.time_offset.sigma_s, 0.02);
  FilterConfig bad;
  bad.time_offset.estimate = true;
  EXPECT_THROW(bad.validate(), ConfigError);
}

TEST(FilterConfig, NestedSectionsAndPerIdSizes) {
  const FilterConfig c = parseFilterConfig(
      "detector:\n  family: tag36h11\nfilter:\n  tags:\n    default_size: 0.1\n    sizes: {3: 0.16, 7: 0.05}\n"
      "  extrinsics:\n    estimate: true\n  startup:\n    window_s: 0.5\n");
  EXPECT_DOUBLE_EQ(c.tags.sizeOf(3), 0.16);
  EXPECT_DOUBLE_EQ(c.tags.sizeOf(7), 0.05);
  EXPECT_DOUBLE_EQ(c.tags.sizeOf(8), 0.1);
  EXPECT_TRUE(c.extrinsics.estimate);
  EXPECT_DOUBLE_EQ(c.startup.window_s, 0.5);
  EXPECT_EQ(differences(c, FilterConfig{}),
            (std::set<std::string>{"tags.default_size", "tags.sizes", "extrinsics.estimate", "startup.window_s"}));
  // a file without a filter section, or an empty one, is the defaults
  EXPECT_TRUE(differences(parseFilterConfig("detector:\n  family: tag36h11\n"), FilterConfig{}).empty());
  EXPECT_TRUE(differences(parseFilterConfig("filter:\n  update:\n"), FilterConfig{}).empty());
}

TEST(FilterConfig, UnknownSectionsAndKeysAreNamedWithTheLine) {
  std::string w = messageOf("filter:\n  update:\n    sigma_px: 0.5\n    chi2_treshold: 10\n");
  EXPECT_NE(w.find("update.chi2_treshold"), std::string::npos) << w;
  EXPECT_NE(w.find("cfg.yaml:4"), std::string::npos) << w;
  // the flat keys of older files are unknown sections, and the message lists the sections
  w = messageOf("filter:\n  sigma_px: 0.5\n");
  EXPECT_NE(w.find("cfg.yaml:2"), std::string::npos) << w;
  EXPECT_NE(w.find("unknown filter section 'sigma_px'"), std::string::npos) << w;
  EXPECT_NE(w.find("update"), std::string::npos) << w;
}

TEST(FilterConfig, BadValuesRejectedWithTheLine) {
  std::string w = messageOf("filter:\n  update:\n    sigma_px: abc\n");
  EXPECT_NE(w.find("cfg.yaml:3"), std::string::npos) << w;
  EXPECT_NE(w.find("wrong type"), std::string::npos) << w;
  w = messageOf("filter:\n  update:\n    sigma_px: -1\n");
  EXPECT_NE(w.find("cfg.yaml:3"), std::string::npos) << w;
  EXPECT_NE(w.find("update.sigma_px' must be > 0"), std::string::npos) << w;
  w = messageOf("filter:\n  tags:\n    reference_id: 3\n  startup:\n    window_s: 11\n");
  EXPECT_NE(w.find("cfg.yaml:5"), std::string::npos) << w;
  EXPECT_NE(w.find("within [0, 10]"), std::string::npos) << w;
  EXPECT_NE(messageOf("filter:\n  new_tags:\n    window_s: -1\n").find("cfg.yaml:3"), std::string::npos);
  EXPECT_NE(messageOf("filter:\n  update:\n    max_consecutive_rejections: 0\n").find("cfg.yaml:3"),
            std::string::npos);
  EXPECT_NE(messageOf("filter:\n  tags:\n    sizes: {3: -0.1}\n").find("cfg.yaml:3"), std::string::npos);
  EXPECT_NE(messageOf("filter:\n  update: 3\n").find("must be a map"), std::string::npos);
  EXPECT_THROW(parseFilterConfig("filter: [1, 2\n", "c"), InputError);
  EXPECT_THROW(loadFilterConfig("/nonexistent/cfg.yaml"), InputError);
  // a config built in code is checked as well
  FilterConfig c;
  c.update.sigma_px = 0.0;
  EXPECT_THROW(c.validate(), ConfigError);
}

// the Gauss-Markov corner model: its arrays only with model gauss_markov, all of them positive, and then without
// update.sigma_px (unused); every violation named with its line
TEST(FilterConfig, CornerNoiseModelKeysAreCheckedTogether) {
  const std::string gm =
      "filter:\n  corner_noise:\n    model: gauss_markov\n    white_px: [0.04, 0.05, 0.06]\n"
      "    tag_sigma_px: [0.03, 0.02, 0.025, 0.01]\n    tag_time_s: [0.4, 0.3, 0.3, 0.2]\n"
      "    shared_sigma_px: [0.01, 0.02, 0.015]\n    shared_time_s: [0.4, 0.35, 0.36]\n";
  const FilterConfig c = parseFilterConfig(gm, "cfg.yaml");
  EXPECT_TRUE(c.corner_noise.gaussMarkov());
  EXPECT_DOUBLE_EQ(c.corner_noise.tag_sigma_px[3], 0.01);
  EXPECT_DOUBLE_EQ(c.corner_noise.shared_time_s[1], 0.35);
  // the five arrays differ from the default model (gauss_markov already)
  EXPECT_EQ(differences(c, FilterConfig{}).size(), 5u);
  // arrays beside the white model
  std::string w = messageOf("filter:\n  corner_noise:\n    model: white\n    white_px: [0.04, 0.05, 0.06]\n");
  EXPECT_NE(w.find("cfg.yaml:4"), std::string::npos) << w;
  EXPECT_NE(w.find("only used with corner_noise.model gauss_markov"), std::string::npos) << w;
  // a zero sigma: named at its line
  w = messageOf("filter:\n  corner_noise:\n    model: gauss_markov\n    tag_sigma_px: [0.03, 0, 0.025, 0.01]\n");
  EXPECT_NE(w.find("cfg.yaml:4"), std::string::npos) << w;
  EXPECT_NE(w.find("corner_noise.tag_sigma_px"), std::string::npos) << w;
  // the scale: auto or a positive number
  EXPECT_TRUE(parseFilterConfig("filter:\n  corner_noise:\n    scale: auto\n", "cfg.yaml").corner_noise.estimate_scale);
  const FilterConfig fixed = parseFilterConfig("filter:\n  corner_noise:\n    scale: 2.5\n", "cfg.yaml");
  EXPECT_FALSE(fixed.corner_noise.estimate_scale);
  EXPECT_DOUBLE_EQ(fixed.corner_noise.scale, 2.5);
  w = messageOf("filter:\n  corner_noise:\n    scale: -1\n");
  EXPECT_NE(w.find("cfg.yaml:3"), std::string::npos) << w;
  EXPECT_NE(w.find("corner_noise.scale"), std::string::npos) << w;
  w = messageOf("filter:\n  corner_noise:\n    scale: often\n");
  EXPECT_NE(w.find("cfg.yaml:3"), std::string::npos) << w;
  // the white sigma beside the model
  w = messageOf(gm + "  update:\n    sigma_px: 0.5\n");
  EXPECT_NE(w.find("cfg.yaml:10"), std::string::npos) << w;
  EXPECT_NE(w.find("not used with corner_noise.model gauss_markov"), std::string::npos) << w;
  // wrong length, unknown model
  w = messageOf("filter:\n  corner_noise:\n    model: gauss_markov\n    white_px: [0.04, 0.05]\n");
  EXPECT_NE(w.find("list of 3 numbers"), std::string::npos) << w;
  EXPECT_NE(w.find("cfg.yaml:4"), std::string::npos) << w;
  w = messageOf("filter:\n  corner_noise:\n    model: coloured\n");
  EXPECT_NE(w.find("white or gauss_markov"), std::string::npos) << w;
  // a negative time
  w = messageOf("filter:\n  corner_noise:\n    model: gauss_markov\n    white_px: [0.04, 0.05, 0.06]\n"
                "    tag_sigma_px: [0.03, 0.02, 0.025, 0.01]\n    tag_time_s: [0.4, -0.3, 0.3, 0.2]\n"
                "    shared_sigma_px: [0.01, 0.02, 0.015]\n    shared_time_s: [0.4, 0.35, 0.36]\n");
  EXPECT_NE(w.find("cfg.yaml:6"), std::string::npos) << w;
}

}  // namespace
}  // namespace tagvio
