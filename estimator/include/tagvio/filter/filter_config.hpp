#pragma once
/// @file filter_config.hpp
/// Options of the tag EKF, one small struct per component, read from the `filter:` section of a YAML file. The
/// defaults are the recommended settings; config/vi_sensor.yaml spells them out (a test proves it equal to these
/// defaults) and every other file in config/ documents each of its differences with the reason.
///
///   filter:
///     tags:       {reference_id, default_size, sizes}                          TagOptions
///     update:     {sigma_px, sigma_px_per_radps, chi2_threshold,               ekf::TagUpdateOptions
///                  max_consecutive_rejections, max_tag_reinitialisations,
///                  image_margin_px, corner_bias_px}
///     new_tags:   {max_rot_sigma, window_s, pnp_ambiguity_px}                  ekf::TagInitOptions
///     imu:        {noise_scale}                                                ekf::ImuOptions
///     startup:    {gravity_window_s, sigma_velocity, sigma_accel_bias,         ekf::StartupOptions
///                  sigma_gyro_bias, sigma_gravity_min, sigma_motion_accel,
///                  anchor_max_rot_sigma, anchor_max_wait_s, window_s}
///     extrinsics: {estimate, sigma_pos, sigma_rot}                             ekf::ExtrinsicsOptions
///     intrinsics: {estimate, sigma_focal_px, sigma_center_px, sigma_distortion} ekf::IntrinsicsOptions
///     time_offset: {estimate, sigma_s}                                         ekf::TimeOffsetOptions
///     tag_size:   {estimate, sigma}                                            ekf::TagSizeOptions
///     corner_noise: {model, scale, pnp_residual_px, white_px, tag_sigma_px,    ekf::CornerNoiseOptions
///                    tag_time_s, shared_sigma_px, shared_time_s,
///                    camera_offset_correlation, small_tag_*}
///
/// Every key is optional (missing keys keep their defaults); unknown sections and keys, values of the wrong type and
/// values out of range are rejected with the file and line, and so are keys that the rest of the file makes unused
/// (corner_noise arrays without `model: gauss_markov`, update.sigma_px with it).
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "tagvio/filter/corner_noise_model.hpp"
#include "tagvio/filter/propagation.hpp"
#include "tagvio/filter/startup.hpp"
#include "tagvio/filter/state.hpp"
#include "tagvio/filter/tag_init.hpp"
#include "tagvio/filter/tag_measurement.hpp"

namespace tagvio {

/// The tags: which one defines `ref`, and their printed sizes (YAML `filter: tags:`).
struct TagOptions {
  /// Id of the tag that defines the workspace frame "ref"; -1 = the first tag seen.
  int reference_id = -1;
  /// Default tag size: outer edge of the black border [m].
  double default_size = 0.088;
  /// Per-id tag sizes [m], overriding default_size.
  std::map<int, double> sizes;

  /// Tag size of `id` [m].
  double sizeOf(int id) const {
    auto it = sizes.find(id);
    return it == sizes.end() ? default_size : it->second;
  }
};

struct FilterConfig {
  TagOptions tags;
  ekf::TagUpdateOptions update;
  ekf::TagInitOptions new_tags;
  ekf::ImuOptions imu;
  ekf::StartupOptions startup;
  ekf::ExtrinsicsOptions extrinsics;
  ekf::IntrinsicsOptions intrinsics;
  ekf::TimeOffsetOptions time_offset;
  ekf::TagSizeOptions tag_size;
  ekf::CornerNoiseOptions corner_noise;

  /// Throws ConfigError naming the key if a value is out of range (the checks the parser applies per key).
  void validate() const;
  /// White Gaussian corners of a known sigma (measurement-level simulation): the white model at that sigma, its
  /// scale fixed, the gate chi2_8(0.999).
  void setWhiteCornerNoise(double sigma_px);
};

/// Parse a FilterConfig from YAML text. If the document has a top-level `filter:` map it is read from there
/// (other top-level keys belong to other components and are ignored), else the whole document is the filter map.
/// Throws InputError naming `source_name` and the line for malformed YAML, an unknown section or key, a value of the
/// wrong type or out of range.
FilterConfig parseFilterConfig(const std::string& yaml_text, const std::string& source_name = "<string>");
/// Every key of the `filter:` section, qualified (`update.sigma_px`), with its value as text, in file order.
std::vector<std::pair<std::string, std::string>> filterConfigValues(const FilterConfig& config);
/// Read and parse a file (see parseFilterConfig). Throws InputError if it cannot be read.
FilterConfig loadFilterConfig(const std::string& path);

}  // namespace tagvio
