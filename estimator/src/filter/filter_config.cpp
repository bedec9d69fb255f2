// Filter options: one table of keys per section, each with its range, used by the YAML parser and by validate().
#include "tagvio/filter/filter_config.hpp"

#include <array>
#include <fstream>
#include <map>
#include <cmath>
#include <functional>
#include <limits>
#include <sstream>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/core/yaml_check.hpp"

namespace tagvio {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

long lineOf(const YAML::Node& n) { return n.Mark().line >= 0 ? n.Mark().line + 1 : 0; }

template <typename T>
T scalarAs(const YAML::Node& n, const std::string& src, const std::string& key) {
  try {
    return n.as<T>();
  } catch (const YAML::Exception&) {
    throw InputError(src, lineOf(n), "filter key '" + key + "' has a value of the wrong type");
  }
}

/// One key of a section: how to read it from YAML, how to check it (an empty string when the value is fine) and
/// how to print it.
struct Key {
  std::string name;
  std::function<void(const YAML::Node&, const std::string& src, const std::string& key)> read;
  std::function<std::string()> check;
  std::function<std::string()> print;
};

template <typename T>
std::function<std::string()> printer(const T* f) {
  return [f]() {
    std::ostringstream os;
    os.precision(17);
    os << std::boolalpha << *f;
    return os.str();
  };
}

std::string inRange(double v, double lo, double hi, bool lo_open) {
  if (!std::isfinite(v)) {
    std::ostringstream os;
    os << "must be a finite number (got " << v << ")";
    return os.str();
  }
  const bool ok = (lo_open ? v > lo : v >= lo) && v <= hi;
  if (ok) return "";
  std::ostringstream os;
  os << "must be ";
  if (hi == kInf) {
    os << (lo_open ? "> " : ">= ") << lo;
  } else {
    os << "within " << (lo_open ? "(" : "[") << lo << ", " << hi << "]";
  }
  os << " (got " << v << ")";
  return os.str();
}

Key real(const std::string& name, double* f, double lo, double hi = kInf, bool lo_open = false) {
  return {name, [f](const YAML::Node& n, const std::string& src, const std::string& k) { *f = scalarAs<double>(n, src, k); },
          [f, lo, hi, lo_open]() { return inRange(*f, lo, hi, lo_open); }, printer(f)};
}
Key positive(const std::string& name, double* f, double hi = kInf) { return real(name, f, 0.0, hi, true); }
Key integer(const std::string& name, int* f, int lo) {
  return {name, [f](const YAML::Node& n, const std::string& src, const std::string& k) { *f = scalarAs<int>(n, src, k); },
          [f, lo]() { return inRange(*f, lo, kInf, false); }, printer(f)};
}
Key boolean(const std::string& name, bool* f) {
  return {name, [f](const YAML::Node& n, const std::string& src, const std::string& k) { *f = scalarAs<bool>(n, src, k); },
          []() { return std::string(); }, printer(f)};
}

// a list of N reals within (0, hi] when `active()` says the key is in use
template <size_t N>
Key reals(const std::string& name, std::array<double, N>* f, double hi, std::function<bool()> active) {
  return {name,
          [f](const YAML::Node& n, const std::string& src, const std::string& k) {
            if (!n.IsSequence() || n.size() != N)
              throw InputError(src, lineOf(n), "filter key '" + k + "' must be a list of " + std::to_string(N) + " numbers");
            for (size_t i = 0; i < N; ++i) (*f)[i] = scalarAs<double>(n[i], src, k);
          },
          [f, hi, active]() {
            if (!active()) return std::string();  // unused (a file that sets it anyway is refused by the parser)
            for (double v : *f)
              if (const std::string why = inRange(v, 0.0, hi, true); !why.empty()) return "values " + why;
            return std::string();
          },
          [f]() {
            std::ostringstream os;
            os.precision(17);
            os << "[";
            for (size_t i = 0; i < N; ++i) os << (i ? ", " : "") << (*f)[i];
            os << "]";
            return os.str();
          }};
}

using Sections = std::vector<std::pair<std::string, std::vector<Key>>>;

// every section and key of FilterConfig, bound to the fields of c
Sections sections(FilterConfig& c) {
  Key sizes{"sizes",
            [&c](const YAML::Node& n, const std::string& src, const std::string& k) {
              if (n.IsNull()) return;
              if (!n.IsMap()) throw InputError(src, lineOf(n), "filter key '" + k + "' must be a map id: size");
              for (const auto& kv : n) c.tags.sizes[scalarAs<int>(kv.first, src, k)] = scalarAs<double>(kv.second, src, k);
            },
            [&c]() {
              for (const auto& [id, s] : c.tags.sizes)
                if (!(s > 0.0 && std::isfinite(s))) return "of tag " + std::to_string(id) + " must be finite and > 0";
              return std::string();
            },
            [&c]() {
              std::ostringstream os;
              os.precision(17);
              os << "{";
              for (const auto& [id, s] : c.tags.sizes) os << (os.tellp() > 1 ? ", " : "") << id << ": " << s;
              os << "}";
              return os.str();
            }};
  Key reference{"reference_id",
                [&c](const YAML::Node& n, const std::string& src, const std::string& k) {
                  c.tags.reference_id = scalarAs<int>(n, src, k);
                },
                [&c]() { return inRange(c.tags.reference_id, -1, kInf, false); }, printer(&c.tags.reference_id)};
  auto& u = c.update;
  auto& t = c.new_tags;
  auto& s = c.startup;
  auto& e = c.extrinsics;
  auto& cn = c.corner_noise;
  using Model = ekf::CornerNoiseOptions::Model;
  Key model{"model",
            [&cn](const YAML::Node& n, const std::string& src, const std::string& k) {
              const std::string v = scalarAs<std::string>(n, src, k);
              if (v == "white") {
                cn.model = Model::White;
              } else if (v == "gauss_markov") {
                cn.model = Model::GaussMarkov;
              } else {
                throw InputError(src, lineOf(n), "filter key '" + k + "' must be white or gauss_markov (got " + v + ")");
              }
            },
            []() { return std::string(); }, [&cn]() { return ekf::cornerNoiseModelName(cn.model); }};
  Key scale{"scale",
            [&cn](const YAML::Node& n, const std::string& src, const std::string& k) {
              if (n.IsScalar() && n.Scalar() == "auto") {
                cn.estimate_scale = true;
                cn.scale = 1.0;
              } else {
                cn.estimate_scale = false;
                cn.scale = scalarAs<double>(n, src, k);
              }
            },
            [&cn]() { return inRange(cn.scale, 0.0, kInf, true); },
            [&cn]() {
              if (cn.estimate_scale) return std::string("auto");
              std::ostringstream os;
              os.precision(17);
              os << cn.scale;
              return os.str();
            }};
  const auto gm = [&cn]() { return cn.gaussMarkov(); };
  return {
      {"tags", {reference, positive("default_size", &c.tags.default_size), sizes}},
      {"update",
       {positive("sigma_px", &u.sigma_px), real("sigma_px_per_radps", &u.sigma_px_per_radps, 0.0, 10.0),
        positive("chi2_threshold", &u.chi2_threshold),
        integer("max_consecutive_rejections", &u.max_consecutive_rejections, 1),
        real("rejections_per_view", &u.rejections_per_view, 0.0, 1.0),
        integer("max_tag_reinitialisations", &u.max_tag_reinitialisations, 1),
        real("image_margin_px", &u.image_margin_px, 0.0), real("corner_bias_px", &u.corner_bias_px, -5.0, 5.0)}},
      {"new_tags",
       {positive("max_rot_sigma", &t.max_rot_sigma), real("window_s", &t.window_s, 0.0, 10.0),
        real("pnp_ambiguity_px", &t.pnp_ambiguity_px, 0.0)}},
      {"imu", {positive("noise_scale", &c.imu.noise_scale)}},
      {"startup",
       {positive("gravity_window_s", &s.gravity_window_s), positive("sigma_velocity", &s.sigma_velocity),
        positive("sigma_accel_bias", &s.sigma_accel_bias), positive("sigma_gyro_bias", &s.sigma_gyro_bias),
        positive("sigma_gravity_min", &s.sigma_gravity_min), real("sigma_motion_accel", &s.sigma_motion_accel, 0.0),
        positive("anchor_max_rot_sigma", &s.anchor_max_rot_sigma), real("anchor_max_wait_s", &s.anchor_max_wait_s, 0.0),
        real("window_s", &s.window_s, 0.0, 10.0)}},
      {"extrinsics",
       {boolean("estimate", &e.estimate), positive("sigma_pos", &e.sigma_pos), positive("sigma_rot", &e.sigma_rot)}},
      {"intrinsics",
       {boolean("estimate", &c.intrinsics.estimate), positive("sigma_focal_px", &c.intrinsics.sigma_focal_px),
        positive("sigma_center_px", &c.intrinsics.sigma_center_px),
        positive("sigma_distortion", &c.intrinsics.sigma_distortion)}},
      {"time_offset", {boolean("estimate", &c.time_offset.estimate), positive("sigma_s", &c.time_offset.sigma_s)}},
      {"tag_size", {boolean("estimate", &c.tag_size.estimate), real("sigma", &c.tag_size.sigma, 1e-6, 0.5)}},
      {"corner_noise",
       {model, scale, reals("white_px", &cn.white_px, 10.0, gm), reals("tag_sigma_px", &cn.tag_sigma_px, 10.0, gm),
        reals("tag_time_s", &cn.tag_time_s, 1e3, gm), reals("shared_sigma_px", &cn.shared_sigma_px, 10.0, gm),
        reals("shared_time_s", &cn.shared_time_s, 1e3, gm),
        real("pnp_residual_px", &cn.pnp_residual_px, 0.0, 10.0),
        real("camera_offset_correlation", &cn.camera_offset_correlation, 0.0, 1.0),
        positive("small_tag_side_px", &cn.small_tag_side_px),
        real("small_tag_exponent", &cn.small_tag_exponent, 1.0, 50.0),
        real("small_tag_white_px", &cn.small_tag_white_px, 0.0, 10.0),
        real("small_tag_scale_px", &cn.small_tag_scale_px, 0.0, 10.0)}},
  };
}

// a time offset moves the pose by v dt, and a start from one view has no velocity (0 +- startup.sigma_velocity):
// the filter would take the first second's v dt for the pose's and the tags' own error, and learn dt late and
// overconfident (table handheld, measurement level: 6 % short of a 5 ms offset after 30 s, against 1 % with the
// window, which estimates the velocity)
constexpr const char* kTimeOffsetNeedsWindow =
    "needs the start-up window (startup.window_s > 0, e.g. 0.5): the time offset is only observable with the "
    "velocity, which a start from one view does not have";

// the start-up window and the multi-view new-tag fit solve poses for the configured size without a Jacobian for its
// scale; only the single-view paths carry the scale's correlation into the start pose and the new tags
constexpr const char* kTagSizeNeedsSingleViews =
    "needs the single-view start-up and new tags (startup.window_s and new_tags.window_s 0): the windowed fits "
    "carry no correlation with the size scale";
bool windowed(const FilterConfig& c) { return c.startup.window_s > 0.0 || c.new_tags.window_s > 0.0; }

}  // namespace

void FilterConfig::validate() const {
  FilterConfig c = *this;
  for (const auto& [section, keys] : sections(c))
    for (const Key& k : keys)
      if (const std::string why = k.check(); !why.empty())
        throw ConfigError("filter config: " + section + "." + k.name + " " + why);
  if (time_offset.estimate && !(startup.window_s > 0.0))
    throw ConfigError(std::string("filter config: time_offset.estimate ") + kTimeOffsetNeedsWindow);
  if (tag_size.estimate && windowed(*this))
    throw ConfigError(std::string("filter config: tag_size.estimate ") + kTagSizeNeedsSingleViews);
}

void FilterConfig::setWhiteCornerNoise(double sigma_px) {
  corner_noise = ekf::CornerNoiseOptions::white();
  update.sigma_px = sigma_px;
  update.chi2_threshold = 26.12;
}

std::vector<std::pair<std::string, std::string>> filterConfigValues(const FilterConfig& config) {
  FilterConfig c = config;
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& [section, keys] : sections(c))
    for (const Key& k : keys) out.emplace_back(section + "." + k.name, k.print());
  return out;
}

FilterConfig parseFilterConfig(const std::string& yaml_text, const std::string& src) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::ParserException& e) {
    throw InputError(src, e.mark.line + 1, std::string("malformed YAML: ") + e.msg);
  }
  rejectDuplicateKeys(root, src);
  FilterConfig c;
  if (!root || root.IsNull()) return c;
  // a sectioned config file (filter:, detector:, ...) or a bare filter map
  const bool sectioned = root.IsMap() && (root["filter"] || root["detector"]);
  if (sectioned && !root["filter"]) return c;
  const YAML::Node node = sectioned ? YAML::Node(root["filter"]) : root;
  if (node.IsNull()) return c;
  if (!node.IsMap()) throw InputError(src, lineOf(node), "filter section must be a map");

  const Sections table = sections(c);
  std::map<std::string, long> lines;  // qualified key -> line, for the checks after the whole section is read
  for (const auto& sec : node) {
    const std::string name = scalarAs<std::string>(sec.first, src, "<section>");
    auto it = std::find_if(table.begin(), table.end(), [&](const auto& p) { return p.first == name; });
    if (it == table.end()) {
      std::string known;
      for (const auto& p : table) known += (known.empty() ? "" : ", ") + p.first;
      throw InputError(src, lineOf(sec.first), "unknown filter section '" + name + "' (sections: " + known + ")");
    }
    if (sec.second.IsNull()) continue;
    if (!sec.second.IsMap()) throw InputError(src, lineOf(sec.second), "filter section '" + name + "' must be a map");
    for (const auto& kv : sec.second) {
      const std::string key = scalarAs<std::string>(kv.first, src, "<key>");
      auto k = std::find_if(it->second.begin(), it->second.end(), [&](const Key& x) { return x.name == key; });
      if (k == it->second.end())
        throw InputError(src, lineOf(kv.first), "unknown filter key '" + name + "." + key + "'");
      const std::string qualified = name + "." + key;
      k->read(kv.second, src, qualified);
      lines[qualified] = lineOf(kv.second);
    }
  }
  // every key checked once all are read (some ranges depend on another key, e.g. corner_noise.model)
  for (const auto& [name, keys] : table)
    for (const Key& k : keys) {
      const std::string qualified = name + "." + k.name;
      if (const std::string why = k.check(); !why.empty()) {
        auto it = lines.find(qualified);
        if (it == lines.end()) it = lines.find(name + ".model");
        throw InputError(src, it != lines.end() ? it->second : 0, "filter key '" + qualified + "' " + why);
      }
    }
  if (!c.corner_noise.gaussMarkov())
    for (const char* k : {"white_px", "tag_sigma_px", "tag_time_s", "shared_sigma_px", "shared_time_s", "pnp_residual_px",
                          "camera_offset_correlation", "small_tag_side_px", "small_tag_exponent", "small_tag_white_px",
                          "small_tag_scale_px"})
      if (const auto it = lines.find(std::string("corner_noise.") + k); it != lines.end())
        throw InputError(src, it->second,
                         std::string("filter key 'corner_noise.") + k + "' is only used with corner_noise.model gauss_markov");
  if (c.corner_noise.gaussMarkov() && lines.count("update.sigma_px"))
    throw InputError(src, lines["update.sigma_px"],
                     "filter key 'update.sigma_px' is not used with corner_noise.model gauss_markov (corner_noise.white_px "
                     "and tag_sigma_px set the corner noise)");
  if (c.time_offset.estimate && !(c.startup.window_s > 0.0))
    throw InputError(src, lines.count("time_offset.estimate") ? lines["time_offset.estimate"] : 0,
                     std::string("filter key 'time_offset.estimate' ") + kTimeOffsetNeedsWindow);
  if (c.tag_size.estimate && windowed(c))
    throw InputError(src, lines.count("tag_size.estimate") ? lines["tag_size.estimate"] : 0,
                     std::string("filter key 'tag_size.estimate' ") + kTagSizeNeedsSingleViews);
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
