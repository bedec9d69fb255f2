#include "tagvio/core/tag_map.hpp"

#include <fstream>
#include <iomanip>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/core/yaml_check.hpp"

namespace tagvio {
namespace {

long lineOf(const YAML::Node& n) { return n.Mark().line >= 0 ? n.Mark().line + 1 : 0; }

YAML::Node requireKey(const YAML::Node& n, const char* key, const std::string& src) {
  YAML::Node v = n[key];
  if (!v) throw InputError(src, lineOf(n), std::string("tag map: missing key '") + key + "'");
  return v;
}

template <typename T>
T as(const YAML::Node& n, const std::string& src, const std::string& what) {
  try {
    return n.as<T>();
  } catch (const YAML::Exception&) {
    throw InputError(src, lineOf(n), "tag map: '" + what + "' has a value of the wrong type");
  }
}

std::vector<double> doubles(const YAML::Node& n, size_t count, const std::string& src, const std::string& what) {
  if (!n.IsSequence() || n.size() != count) {
    throw InputError(src, lineOf(n), "tag map: '" + what + "' must be a list of " + std::to_string(count) + " numbers");
  }
  std::vector<double> v;
  for (const auto& e : n) v.push_back(as<double>(e, src, what));
  return v;
}

}  // namespace

const TagMapEntry* TagMap::find(int id) const {
  for (const auto& t : tags)
    if (t.id == id) return &t;
  return nullptr;
}

void saveTagMap(const TagMap& map, const std::string& path) {
  std::ofstream out(path);
  if (!out) throw InputError(path, 0, "cannot write tag map");
  out << std::setprecision(17);
  out << "# tagvio tag map: poses T_ref_tag [m], q_wxyz Hamilton, cov 6x6 row-major in [dp [m]; dtheta [rad]]\n";
  out << "frame: " << map.frame << "\nreference_tag: " << map.reference_tag << "\ntags:\n";
  for (const auto& t : map.tags) {
    const Quat& q = t.T_ref_tag.q;
    out << "  - id: " << t.id << "\n    size: " << t.size << "\n";
    out << "    p: [" << t.T_ref_tag.p.x() << ", " << t.T_ref_tag.p.y() << ", " << t.T_ref_tag.p.z() << "]\n";
    out << "    q_wxyz: [" << q.w() << ", " << q.x() << ", " << q.y() << ", " << q.z() << "]\n";
    out << "    cov: [";
    for (int i = 0; i < 36; ++i) out << (i ? ", " : "") << t.covariance(i / 6, i % 6);
    out << "]\n    times_seen: " << t.times_seen << "\n";
  }
  out.close();
  if (!out) throw RuntimeFailure("cannot write " + path + " (the tag map): the write failed (disk full?)");
}

TagMap parseTagMap(const std::string& text, const std::string& src) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    throw InputError(src, e.mark.line + 1, std::string("malformed YAML: ") + e.msg);
  }
  rejectDuplicateKeys(root, src);
  if (!root.IsMap()) throw InputError(src, lineOf(root), "tag map: top level must be a map");
  TagMap map;
  if (root["frame"]) map.frame = as<std::string>(root["frame"], src, "frame");
  if (root["reference_tag"]) map.reference_tag = as<int>(root["reference_tag"], src, "reference_tag");
  const YAML::Node tags = requireKey(root, "tags", src);
  if (tags.IsNull()) return map;
  if (!tags.IsSequence()) throw InputError(src, lineOf(tags), "tag map: 'tags' must be a list");
  for (const auto& t : tags) {
    if (!t.IsMap()) throw InputError(src, lineOf(t), "tag map: each tag must be a map");
    TagMapEntry e;
    e.id = as<int>(requireKey(t, "id", src), src, "id");
    const YAML::Node size_node = requireKey(t, "size", src);
    e.size = as<double>(size_node, src, "size");
    if (!(e.size > 0.0)) throw InputError(src, lineOf(size_node), "tag map: size must be > 0");
    const auto p = doubles(requireKey(t, "p", src), 3, src, "p");
    const YAML::Node q_node = requireKey(t, "q_wxyz", src);
    const auto q = doubles(q_node, 4, src, "q_wxyz");
    const Quat quat(q[0], q[1], q[2], q[3]);
    if (std::abs(quat.norm() - 1.0) > 1e-6) throw InputError(src, lineOf(q_node), "tag map: q_wxyz is not a unit quaternion");
    e.T_ref_tag = Pose(quat, Vec3(p[0], p[1], p[2]));
    if (t["cov"]) {
      const auto c = doubles(t["cov"], 36, src, "cov");
      for (int i = 0; i < 36; ++i) e.covariance(i / 6, i % 6) = c[i];
      if (!e.covariance.isApprox(e.covariance.transpose(), 1e-9) && !e.covariance.isZero()) {
        throw InputError(src, lineOf(t["cov"]), "tag map: cov is not symmetric");
      }
    }
    if (t["times_seen"]) e.times_seen = as<int>(t["times_seen"], src, "times_seen");
    if (map.find(e.id)) throw InputError(src, lineOf(t), "tag map: duplicate id " + std::to_string(e.id));
    map.tags.push_back(e);
  }
  return map;
}

TagMap loadTagMap(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, 0, "cannot open tag map");
  std::stringstream ss;
  ss << in.rdbuf();
  return parseTagMap(ss.str(), path);
}

TagMap aprilGridMap(const AprilGridBoard& b) {
  if (b.rows <= 0 || b.cols <= 0 || !(b.tag_size > 0.0) || b.spacing_ratio < 0.0 || b.first_id < 0) {
    throw ConfigError("AprilGrid board: rows, cols, tag_size must be > 0, spacing_ratio and first_id >= 0");
  }
  TagMap map;
  map.frame = "board";
  map.reference_tag = -1;
  const double pitch = b.tag_size * (1.0 + b.spacing_ratio);
  for (int r = 0; r < b.rows; ++r) {
    for (int c = 0; c < b.cols; ++c) {
      TagMapEntry e;
      e.id = b.first_id + r * b.cols + c;
      e.size = b.tag_size;
      // bottom-left corner at (c, r) * pitch, centre half a tag further
      e.T_ref_tag = Pose(Quat::Identity(), Vec3(c * pitch + 0.5 * b.tag_size, r * pitch + 0.5 * b.tag_size, 0.0));
      map.tags.push_back(e);
    }
  }
  return map;
}

}  // namespace tagvio
