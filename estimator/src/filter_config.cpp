#include "tagvio/filter_config.hpp"

#include <fstream>
#include <functional>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "tagvio/errors.hpp"

namespace tagvio {
namespace {

long lineOf(const YAML::Node& n) { return n.Mark().line >= 0 ? n.Mark().line + 1 : 0; }

template <typename T>
T scalarAs(const YAML::Node& n, const std::string& src, const std::string& key) {
  try {
    return n.as<T>();
  } catch (const YAML::Exception&) {
    throw InputError(src, lineOf(n), "filter key '" + key + "' has a value of the wrong type");
  }
}

}  // namespace

namespace {
// entry j of a per-axis list when any of its sigmas is set, else the scalar
bool anySet(const std::array<double, 3>& sigmas) { return sigmas[0] > 0.0 || sigmas[1] > 0.0 || sigmas[2] > 0.0; }
double perAxis(const std::array<double, 3>& sigmas, const std::array<double, 3>& values, int j, double scalar) {
  return anySet(sigmas) ? values[size_t(j)] : scalar;
}
}  // namespace

double FilterConfig::shiftScaleOffsetSigma(int j) const {
  return perAxis(corner_offset_shift_scale_sigmas_px, corner_offset_shift_scale_sigmas_px, j, corner_offset_sigma_px);
}

double FilterConfig::shiftScaleOffsetTime(int j) const {
  return perAxis(corner_offset_shift_scale_sigmas_px, corner_offset_shift_scale_times_s, j, corner_offset_time_s);
}

bool FilterConfig::commonOffsets() const {
  return anySet(corner_offset_common_sigmas_px) || corner_offset_common_sigma_px > 0.0;
}

double FilterConfig::commonSigma(int j) const {
  return perAxis(corner_offset_common_sigmas_px, corner_offset_common_sigmas_px, j, corner_offset_common_sigma_px);
}

double FilterConfig::commonTime(int j) const {
  return perAxis(corner_offset_common_sigmas_px, corner_offset_common_times_s, j, corner_offset_common_time_s);
}

void FilterConfig::validate() const {
  auto require = [](bool ok, const std::string& what) {
    if (!ok) throw ConfigError("filter config: " + what);
  };
  require(default_tag_size > 0.0, "default_tag_size must be > 0");
  for (const auto& [id, s] : tag_sizes) require(s > 0.0, "tag_sizes[" + std::to_string(id) + "] must be > 0");
  require(sigma_px > 0.0, "sigma_px must be > 0");
  require(chi2_threshold > 0.0, "chi2_threshold must be > 0");
  require(max_consecutive_rejections >= 1, "max_consecutive_rejections must be >= 1");
  require(update_iterations >= 1 && update_iterations <= 20, "update_iterations must be in [1, 20]");
  require(!observability_constraint || update_iterations == 1,
          "observability_constraint needs update_iterations: 1 (the iterated update re-linearises at the corrected "
          "state, where the unconstrained transition already starts)");
  require(init_tag_max_rot_sigma > 0.0, "init_tag_max_rot_sigma must be > 0");
  require(pnp_ambiguity_px >= 0.0, "pnp_ambiguity_px must be >= 0");
  require(image_margin_px >= 0.0, "image_margin_px must be >= 0");
  require(corner_bias_px >= -5.0 && corner_bias_px <= 5.0, "corner_bias_px must be within [-5, 5] px");
  require(corner_offset_sigma_px >= 0.0, "corner_offset_sigma_px must be >= 0");
  require(corner_offset_time_s > 0.0, "corner_offset_time_s must be > 0");
  require(corner_offset_model == "corners" || corner_offset_model == "modes",
          "corner_offset_model must be corners or modes");
  require(corner_offset_rotation_sigma_px >= 0.0, "corner_offset_rotation_sigma_px must be >= 0");
  require(corner_offset_rotation_time_s > 0.0, "corner_offset_rotation_time_s must be > 0");
  require(corner_offset_common_sigma_px >= 0.0, "corner_offset_common_sigma_px must be >= 0");
  require(corner_offset_common_time_s > 0.0, "corner_offset_common_time_s must be > 0");
  for (int j = 0; j < 3; ++j) {
    require(corner_offset_shift_scale_sigmas_px[size_t(j)] >= 0.0, "corner_offset_shift_scale_sigmas_px must be >= 0");
    require(corner_offset_shift_scale_times_s[size_t(j)] > 0.0, "corner_offset_shift_scale_times_s must be > 0");
    require(corner_offset_common_sigmas_px[size_t(j)] >= 0.0, "corner_offset_common_sigmas_px must be >= 0");
    require(corner_offset_common_times_s[size_t(j)] > 0.0, "corner_offset_common_times_s must be > 0");
  }
  require(!commonOffsets() || (corner_offset_model == "modes" && corner_offset_sigma_px > 0.0),
          "corner_offset_common_sigma_px / _sigmas_px need corner_offset_model modes and corner_offset_sigma_px > 0");
  require(sigma_shift_scale_px >= 0.0, "sigma_shift_scale_px must be >= 0");
  require(sigma_rotation_px >= 0.0, "sigma_rotation_px must be >= 0");
  require(imu_noise_scale > 0.0, "imu_noise_scale must be > 0");
  require(gravity_window_s > 0.0, "gravity_window_s must be > 0");
  require(init_sigma_motion_accel >= 0.0, "init_sigma_motion_accel must be >= 0");
  require(init_anchor_max_rot_sigma > 0.0, "init_anchor_max_rot_sigma must be > 0");
  require(init_tag_window_s >= 0.0 && init_tag_window_s <= 10.0, "init_tag_window_s must be within [0, 10] s");
  require(init_anchor_max_wait_s >= 0.0, "init_anchor_max_wait_s must be >= 0");
  require(startup_window_s >= 0.0 && startup_window_s <= 10.0, "startup_window_s must be within [0, 10] s");
  require(init_sigma_velocity > 0.0 && init_sigma_accel_bias > 0.0 && init_sigma_gyro_bias > 0.0 &&
              init_sigma_gravity_min > 0.0 && init_sigma_extrinsic_pos > 0.0 && init_sigma_extrinsic_rot > 0.0,
          "initial sigmas must be > 0");
}

FilterConfig parseFilterConfig(const std::string& yaml_text, const std::string& src) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::ParserException& e) {
    throw InputError(src, e.mark.line + 1, std::string("malformed YAML: ") + e.msg);
  }
  FilterConfig c;
  if (!root || root.IsNull()) return c;
  // a sectioned config file (filter:, detector:, ...) or a bare filter map
  const bool sectioned = root.IsMap() && (root["filter"] || root["detector"]);
  if (sectioned && !root["filter"]) return c;
  const YAML::Node node = sectioned ? YAML::Node(root["filter"]) : root;
  if (node.IsNull()) return c;
  if (!node.IsMap()) throw InputError(src, lineOf(node), "filter section must be a map");

  // one setter per key; unknown keys are rejected
  using Setter = std::function<void(const YAML::Node&, const std::string&)>;
  auto dbl = [&](double* f) { return Setter([&src, f](const YAML::Node& n, const std::string& k) { *f = scalarAs<double>(n, src, k); }); };
  auto integer = [&](int* f) { return Setter([&src, f](const YAML::Node& n, const std::string& k) { *f = scalarAs<int>(n, src, k); }); };
  auto boolean = [&](bool* f) { return Setter([&src, f](const YAML::Node& n, const std::string& k) { *f = scalarAs<bool>(n, src, k); }); };
  auto triple = [&](std::array<double, 3>* f) {
    return Setter([&src, f](const YAML::Node& n, const std::string& k) {
      if (!n.IsSequence() || n.size() != 3)
        throw InputError(src, lineOf(n), "filter key '" + k + "' must be a list of 3 numbers [u, v, scale]");
      for (size_t j = 0; j < 3; ++j) (*f)[j] = scalarAs<double>(n[j], src, k);
    });
  };
  auto text = [&](std::string* f) { return Setter([&src, f](const YAML::Node& n, const std::string& k) { *f = scalarAs<std::string>(n, src, k); }); };
  const std::map<std::string, Setter> setters = {
      {"reference_tag_id", integer(&c.reference_tag_id)},
      {"default_tag_size", dbl(&c.default_tag_size)},
      {"tag_sizes",
       [&src, &c](const YAML::Node& n, const std::string& k) {
         if (n.IsNull()) return;
         if (!n.IsMap()) throw InputError(src, lineOf(n), "filter key '" + k + "' must be a map id: size");
         for (const auto& kv : n) {
           c.tag_sizes[scalarAs<int>(kv.first, src, k)] = scalarAs<double>(kv.second, src, k);
         }
       }},
      {"sigma_px", dbl(&c.sigma_px)},
      {"sigma_shift_scale_px", dbl(&c.sigma_shift_scale_px)},
      {"sigma_rotation_px", dbl(&c.sigma_rotation_px)},
      {"chi2_threshold", dbl(&c.chi2_threshold)},
      {"max_consecutive_rejections", integer(&c.max_consecutive_rejections)},
      {"update_iterations", integer(&c.update_iterations)},
      {"observability_constraint", boolean(&c.observability_constraint)},
      {"init_tag_max_rot_sigma", dbl(&c.init_tag_max_rot_sigma)},
      {"pnp_ambiguity_px", dbl(&c.pnp_ambiguity_px)},
      {"image_margin_px", dbl(&c.image_margin_px)},
      {"corner_bias_px", dbl(&c.corner_bias_px)},
      {"corner_offset_sigma_px", dbl(&c.corner_offset_sigma_px)},
      {"corner_offset_time_s", dbl(&c.corner_offset_time_s)},
      {"corner_offset_model", text(&c.corner_offset_model)},
      {"corner_offset_rotation_sigma_px", dbl(&c.corner_offset_rotation_sigma_px)},
      {"corner_offset_rotation_time_s", dbl(&c.corner_offset_rotation_time_s)},
      {"corner_offset_common_sigma_px", dbl(&c.corner_offset_common_sigma_px)},
      {"corner_offset_common_time_s", dbl(&c.corner_offset_common_time_s)},
      {"corner_offset_common_sigmas_px", triple(&c.corner_offset_common_sigmas_px)},
      {"corner_offset_shift_scale_sigmas_px", triple(&c.corner_offset_shift_scale_sigmas_px)},
      {"corner_offset_shift_scale_times_s", triple(&c.corner_offset_shift_scale_times_s)},
      {"corner_offset_common_times_s", triple(&c.corner_offset_common_times_s)},
      {"imu_noise_scale", dbl(&c.imu_noise_scale)},
      {"gravity_window_s", dbl(&c.gravity_window_s)},
      {"init_sigma_velocity", dbl(&c.init_sigma_velocity)},
      {"init_sigma_accel_bias", dbl(&c.init_sigma_accel_bias)},
      {"init_sigma_gyro_bias", dbl(&c.init_sigma_gyro_bias)},
      {"init_sigma_gravity_min", dbl(&c.init_sigma_gravity_min)},
      {"init_sigma_motion_accel", dbl(&c.init_sigma_motion_accel)},
      {"init_anchor_max_rot_sigma", dbl(&c.init_anchor_max_rot_sigma)},
      {"init_anchor_max_wait_s", dbl(&c.init_anchor_max_wait_s)},
      {"init_tag_window_s", dbl(&c.init_tag_window_s)},
      {"startup_window_s", dbl(&c.startup_window_s)},
      {"estimate_extrinsics", boolean(&c.estimate_extrinsics)},
      {"init_sigma_extrinsic_pos", dbl(&c.init_sigma_extrinsic_pos)},
      {"init_sigma_extrinsic_rot", dbl(&c.init_sigma_extrinsic_rot)},
  };
  for (const auto& kv : node) {
    const std::string key = scalarAs<std::string>(kv.first, src, "<key>");
    auto it = setters.find(key);
    if (it == setters.end()) throw InputError(src, lineOf(kv.first), "unknown filter key '" + key + "'");
    it->second(kv.second, key);
  }
  c.validate();
  return c;
}

FilterConfig loadFilterConfig(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, 0, "cannot open filter config");
  std::stringstream ss;
  ss << in.rdbuf();
  return parseFilterConfig(ss.str(), path);
}

}  // namespace tagvio
