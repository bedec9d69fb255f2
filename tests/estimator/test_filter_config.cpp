// filter configuration: the shipped VI-Sensor file parses, unknown keys and bad values are rejected.
#include <string>

#include <gtest/gtest.h>

#include "tagvio/errors.hpp"
#include "tagvio/filter_config.hpp"

namespace tagvio {
namespace {

TEST(FilterConfig, ShippedViSensorConfigParses) {
  const FilterConfig c = loadFilterConfig(std::string(TAGVIO_SOURCE_DIR) + "/config/vi_sensor.yaml");
  EXPECT_EQ(c.reference_tag_id, -1);
  EXPECT_DOUBLE_EQ(c.default_tag_size, 0.088);
  EXPECT_DOUBLE_EQ(c.chi2_threshold, 26.12);
  EXPECT_EQ(c.max_consecutive_rejections, 3);
  EXPECT_FALSE(c.estimate_extrinsics);
  EXPECT_DOUBLE_EQ(c.startup_window_s, 1.0);
  EXPECT_THROW(parseFilterConfig("filter:\n  startup_window_s: 11\n"), ConfigError);
  EXPECT_DOUBLE_EQ(FilterConfig().startup_window_s, 0.0);  // library default: single-view start
  EXPECT_DOUBLE_EQ(c.init_anchor_max_wait_s, 0.0);  // off: a poor anchor gives metres of error (docs/accuracy.md)
  EXPECT_DOUBLE_EQ(c.init_tag_window_s, 1.0);       // multi-view new tags (dense Monte Carlo)
  EXPECT_DOUBLE_EQ(FilterConfig().init_tag_window_s, 0.0);

  EXPECT_DOUBLE_EQ(parseFilterConfig("filter:\n  init_tag_window_s: 0.5\n").init_tag_window_s, 0.5);
  EXPECT_DOUBLE_EQ(parseFilterConfig("filter:\n  init_anchor_max_wait_s: 3\n").init_anchor_max_wait_s, 3.0);
  EXPECT_THROW(parseFilterConfig("filter:\n  init_tag_window_s: -1\n"), ConfigError);
  EXPECT_THROW(parseFilterConfig("filter:\n  init_anchor_max_wait_s: -2\n"), ConfigError);
}

TEST(FilterConfig, PerIdSizesAndOtherSections) {
  const FilterConfig c = parseFilterConfig(
      "detector:\n  family: tag36h11\nfilter:\n  default_tag_size: 0.1\n  tag_sizes: {3: 0.16, 7: 0.05}\n"
      "  estimate_extrinsics: true\n");
  EXPECT_DOUBLE_EQ(c.tagSize(3), 0.16);
  EXPECT_DOUBLE_EQ(c.tagSize(7), 0.05);
  EXPECT_DOUBLE_EQ(c.tagSize(8), 0.1);
  EXPECT_TRUE(c.estimate_extrinsics);
}

TEST(FilterConfig, UnknownKeyIsNamed) {
  try {
    parseFilterConfig("filter:\n  sigma_px: 0.5\n  chi2_treshold: 10\n", "cfg.yaml");
    FAIL() << "no exception";
  } catch (const InputError& e) {
    const std::string w = e.what();
    EXPECT_NE(w.find("chi2_treshold"), std::string::npos) << w;
    EXPECT_NE(w.find("cfg.yaml:3"), std::string::npos) << w;
  }
}

TEST(FilterConfig, BadValuesRejected) {
  EXPECT_THROW(parseFilterConfig("filter:\n  sigma_px: abc\n", "c"), InputError);
  EXPECT_THROW(parseFilterConfig("filter:\n  sigma_px: -1\n", "c"), ConfigError);
  EXPECT_THROW(parseFilterConfig("filter: [1, 2\n", "c"), InputError);
  EXPECT_THROW(loadFilterConfig("/nonexistent/cfg.yaml"), InputError);
  // the observability constraint (on by default) is defined for the plain EKF update only
  EXPECT_THROW(parseFilterConfig("filter:\n  update_iterations: 3\n", "c"), ConfigError);
  const FilterConfig iekf =
      parseFilterConfig("filter:\n  observability_constraint: false\n  update_iterations: 3\n", "c");
  EXPECT_FALSE(iekf.observability_constraint);
  EXPECT_EQ(iekf.update_iterations, 3);
}

TEST(FilterConfig, CornerModeModelParsedAndChecked) {
  const FilterConfig m = parseFilterConfig(
      "filter:\n  corner_offset_model: modes\n  corner_offset_sigma_px: 0.03\n  corner_offset_rotation_sigma_px: 0.02\n"
      "  corner_offset_rotation_time_s: 0.2\n  sigma_shift_scale_px: 0.044\n  sigma_rotation_px: 0.057\n",
      "c");
  EXPECT_EQ(m.corner_offset_model, "modes");
  EXPECT_DOUBLE_EQ(m.corner_offset_rotation_sigma_px, 0.02);
  EXPECT_DOUBLE_EQ(m.corner_offset_rotation_time_s, 0.2);
  EXPECT_DOUBLE_EQ(m.sigma_shift_scale_px, 0.044);
  EXPECT_DOUBLE_EQ(m.sigma_rotation_px, 0.057);
  EXPECT_EQ(FilterConfig().corner_offset_model, "corners");
  EXPECT_THROW(parseFilterConfig("filter:\n  corner_offset_model: shift\n", "c"), ConfigError);
  EXPECT_THROW(parseFilterConfig("filter:\n  corner_offset_model: [a]\n", "c"), InputError);
  EXPECT_THROW(parseFilterConfig("filter:\n  sigma_rotation_px: -0.1\n", "c"), ConfigError);
  EXPECT_THROW(parseFilterConfig("filter:\n  corner_offset_rotation_time_s: 0\n", "c"), ConfigError);
  // the common shift/scale offsets: parsed, and only on top of the modes model's own offsets
  const FilterConfig g = parseFilterConfig(
      "filter:\n  corner_offset_model: modes\n  corner_offset_sigma_px: 0.02\n  corner_offset_common_sigma_px: 0.015\n"
      "  corner_offset_common_time_s: 0.3\n",
      "c");
  EXPECT_DOUBLE_EQ(g.corner_offset_common_sigma_px, 0.015);
  EXPECT_DOUBLE_EQ(g.corner_offset_common_time_s, 0.3);
  EXPECT_DOUBLE_EQ(FilterConfig().corner_offset_common_sigma_px, 0.0);
  EXPECT_THROW(parseFilterConfig("filter:\n  corner_offset_common_sigma_px: 0.01\n", "c"), ConfigError);
  EXPECT_THROW(parseFilterConfig("filter:\n  corner_offset_model: modes\n  corner_offset_sigma_px: 0.02\n"
                                 "  corner_offset_common_sigma_px: -1\n", "c"), ConfigError);
  EXPECT_TRUE(g.commonOffsets());
  EXPECT_DOUBLE_EQ(g.commonSigma(1), 0.015);
  EXPECT_DOUBLE_EQ(g.commonTime(2), 0.3);
  // per axis (u, v, scale): the lists replace the scalars, for the common and the per-tag shift/scale offsets
  const FilterConfig h = parseFilterConfig(
      "filter:\n  corner_offset_model: modes\n  corner_offset_sigma_px: 0.02\n"
      "  corner_offset_shift_scale_sigmas_px: [0.03, 0.01, 0.02]\n  corner_offset_shift_scale_times_s: [0.5, 0.3, 0.4]\n"
      "  corner_offset_common_sigmas_px: [0.005, 0.02, 0.015]\n  corner_offset_common_times_s: [0.2, 0.35, 0.3]\n",
      "c");
  EXPECT_DOUBLE_EQ(h.shiftScaleOffsetSigma(0), 0.03);
  EXPECT_DOUBLE_EQ(h.shiftScaleOffsetTime(1), 0.3);
  EXPECT_TRUE(h.commonOffsets());
  EXPECT_DOUBLE_EQ(h.commonSigma(1), 0.02);
  EXPECT_DOUBLE_EQ(h.commonTime(0), 0.2);
  EXPECT_DOUBLE_EQ(FilterConfig().shiftScaleOffsetSigma(2), FilterConfig().corner_offset_sigma_px);
  EXPECT_FALSE(FilterConfig().commonOffsets());
  // a list of the wrong length, a negative entry, or per-axis common offsets without the modes model
  EXPECT_THROW(parseFilterConfig("filter:\n  corner_offset_common_sigmas_px: [0.01, 0.02]\n", "c"), InputError);
  EXPECT_THROW(parseFilterConfig("filter:\n  corner_offset_model: modes\n  corner_offset_sigma_px: 0.02\n"
                                 "  corner_offset_shift_scale_sigmas_px: [0.01, -0.02, 0.01]\n", "c"), ConfigError);
  EXPECT_THROW(parseFilterConfig("filter:\n  corner_offset_common_sigmas_px: [0.01, 0.02, 0.01]\n", "c"), ConfigError);
}

}  // namespace
}  // namespace tagvio
