#include "tagvio/eval/evaluation.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/SVD>

#include "nees.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/eval/online_metrics.hpp"

namespace tagvio::eval {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

double rms(const std::vector<double>& sq) {
  if (sq.empty()) return 0.0;
  double s = 0;
  for (double x : sq) s += x;
  return std::sqrt(s / sq.size());
}

}  // namespace

Alignment parseAlignment(const std::string& s) {
  if (s == "none") return Alignment::None;
  if (s == "se3") return Alignment::SE3;
  if (s == "posyaw") return Alignment::PositionYaw;
  throw ConfigError("unknown alignment '" + s + "' (known: none, se3, posyaw)");
}

GtState toReferenceFrame(GtState s, const Pose& T_world_ref) {
  const Pose T_ref_world = T_world_ref.inverse();
  s.T_world_imu = T_ref_world * s.T_world_imu;  // now T_ref_imu
  s.v_world = T_ref_world.q * s.v_world;        // now v_ref
  return s;
}

std::vector<GtState> toReferenceFrame(const std::vector<GtState>& gt, const Pose& T_world_ref) {
  std::vector<GtState> out;
  out.reserve(gt.size());
  for (const auto& s : gt) out.push_back(toReferenceFrame(s, T_world_ref));
  return out;
}

std::optional<GtState> interpolate(const std::vector<GtState>& gt, int64_t t) {
  if (gt.empty() || t < gt.front().t_ns || t > gt.back().t_ns) return std::nullopt;
  auto it = std::lower_bound(gt.begin(), gt.end(), t, [](const GtState& s, int64_t tt) { return s.t_ns < tt; });
  if (it->t_ns == t) return *it;
  return interpolateBetween(*(it - 1), *it, t);
}

GtState interpolateBetween(const GtState& a, const GtState& b, int64_t t) {
  const double u = double(t - a.t_ns) / double(b.t_ns - a.t_ns);
  GtState r;
  r.t_ns = t;
  r.T_world_imu = Pose(a.T_world_imu.q.slerp(u, b.T_world_imu.q), (1 - u) * a.T_world_imu.p + u * b.T_world_imu.p);
  r.v_world = (1 - u) * a.v_world + u * b.v_world;
  r.omega_imu = (1 - u) * a.omega_imu + u * b.omega_imu;
  r.bg = (1 - u) * a.bg + u * b.bg;
  r.ba = (1 - u) * a.ba + u * b.ba;
  return r;
}

namespace {
Vec3 centroid(const std::vector<Vec3>& p) {
  Vec3 c = Vec3::Zero();
  for (const auto& x : p) c += x;
  return c / double(p.size());
}
}  // namespace

Pose alignSE3(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  if (a.size() != b.size() || a.size() < 3) throw ConfigError("alignSE3 needs >= 3 matched points");
  const Vec3 ca = centroid(a), cb = centroid(b);
  Mat3 H = Mat3::Zero();
  for (size_t i = 0; i < a.size(); ++i) H += (a[i] - ca) * (b[i] - cb).transpose();
  // Umeyama: R = V diag(1, 1, det) U^T for H = U S V^T
  Eigen::JacobiSVD<Mat3> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 D = Mat3::Identity();
  if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0) D(2, 2) = -1;
  const Mat3 R = svd.matrixV() * D * svd.matrixU().transpose();
  return Pose(R, cb - R * ca);
}

Pose alignPositionYaw(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  if (a.size() != b.size() || a.size() < 2) throw ConfigError("alignPositionYaw needs >= 2 matched points");
  const Vec3 ca = centroid(a), cb = centroid(b);
  // closed-form yaw maximising sum of (R a_i) . b_i in the xy-plane
  double s = 0, c = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const Vec3 da = a[i] - ca, db = b[i] - cb;
    c += da.x() * db.x() + da.y() * db.y();
    s += da.x() * db.y() - da.y() * db.x();
  }
  const double yaw = std::atan2(s, c);
  const Mat3 R = Eigen::AngleAxisd(yaw, Vec3::UnitZ()).toRotationMatrix();
  return Pose(R, cb - R * ca);
}

Metrics evaluate(const std::vector<EstState>& est_in, const std::vector<GtState>& gt, Alignment alignment,
                 const std::vector<double>& rpe_distances) {
  Metrics m;
  // match every estimate with interpolated ground truth
  std::vector<EstState> est;
  std::vector<GtState> match;
  for (const auto& e : est_in) {
    auto g = interpolate(gt, e.t_ns);
    if (!g) continue;
    est.push_back(e);
    match.push_back(*g);
  }
  m.n = static_cast<int>(est.size());
  if (est.empty()) return m;

  // optional alignment of the estimate onto the ground truth
  if (alignment != Alignment::None && est.size() >= 3) {
    std::vector<Vec3> a, b;
    for (size_t i = 0; i < est.size(); ++i) {
      a.push_back(est[i].T_ref_imu.p);
      b.push_back(match[i].T_world_imu.p);
    }
    const Pose T = alignment == Alignment::SE3 ? alignSE3(a, b) : alignPositionYaw(a, b);
    const Mat3 R = T.R();
    for (auto& e : est) {
      e.T_ref_imu = T * e.T_ref_imu;
      e.v_ref = R * e.v_ref;
      // position covariance rotates with the frame; the rotation error is body-side (right) and unchanged
      e.P_pose.topLeftCorner<3, 3>() = R * e.P_pose.topLeftCorner<3, 3>() * R.transpose();
      e.P_pose.topRightCorner<3, 3>() = R * e.P_pose.topRightCorner<3, 3>();
      e.P_pose.bottomLeftCorner<3, 3>() = e.P_pose.topRightCorner<3, 3>().transpose();
      e.P_vel = R * e.P_vel * R.transpose();
    }
  }

  // per-step errors, NEES and the relative pose error
  OnlineMetrics acc(rpe_distances, /*keep_rows=*/true);
  for (size_t i = 0; i < est.size(); ++i) acc.add(est[i], match[i]);
  Metrics out = acc.metrics();
  if (alignment != Alignment::None) {
    // the alignment was fitted to these very errors: their NEES says nothing about the filter's covariance
    const double nan = std::numeric_limits<double>::quiet_NaN();
    out.mean_nees_pose = out.mean_nees_pos = out.mean_nees_rot = out.mean_nees_vel = nan;
    for (ErrorRow& r : out.rows) r.nees_pose = r.nees_pos = r.nees_rot = r.nees_vel = nan;
  }
  return out;
}

void evaluateTags(const std::vector<TagPose>& est_ref, const std::vector<TagPose>& gt_world, int ref_id, Metrics& m) {
  std::map<int, TagPose> gt;
  for (const auto& t : gt_world) gt[t.id] = t;
  auto it_ref = gt.find(ref_id);
  if (it_ref == gt.end()) throw InputError("reference tag " + std::to_string(ref_id) + " is not in the ground truth");
  const Pose T_ref_world = it_ref->second.T.inverse();
  // estimated poses in ref, the reference itself at identity
  std::map<int, TagPose> est;
  for (const auto& t : est_ref) est[t.id] = t;
  if (!est.count(ref_id)) {
    TagPose r;
    r.id = ref_id;
    r.size = it_ref->second.size;
    est[ref_id] = r;
  }
  m.tags.clear();
  m.tag_pairs.clear();
  for (const auto& [id, e] : est) {
    auto g = gt.find(id);
    if (g == gt.end() || id == ref_id) continue;
    TagError te;
    te.id = id;
    te.e = boxminus(T_ref_world * g->second.T, e.T);
    te.nees = nees<6>(te.e, e.P);
    m.tags.push_back(te);
  }
  std::vector<double> dd, rr;
  m.tag_distance_max = m.tag_rotation_max_deg = 0;
  for (auto a = est.begin(); a != est.end(); ++a) {
    if (!gt.count(a->first)) continue;
    for (auto b = std::next(a); b != est.end(); ++b) {
      if (!gt.count(b->first)) continue;
      const Pose& ga = gt[a->first].T;
      const Pose& gb = gt[b->first].T;
      TagPairError pe;
      pe.a = a->first;
      pe.b = b->first;
      pe.distance_gt = (ga.p - gb.p).norm();
      pe.distance_error = (a->second.T.p - b->second.T.p).norm() - pe.distance_gt;
      const Quat rel_est = a->second.T.q.conjugate() * b->second.T.q;
      const Quat rel_gt = ga.q.conjugate() * gb.q;
      pe.rotation_error_deg = logQuat(rel_est.conjugate() * rel_gt).norm() * kRadToDeg;
      dd.push_back(pe.distance_error * pe.distance_error);
      rr.push_back(pe.rotation_error_deg * pe.rotation_error_deg);
      m.tag_distance_max = std::max(m.tag_distance_max, std::abs(pe.distance_error));
      m.tag_rotation_max_deg = std::max(m.tag_rotation_max_deg, pe.rotation_error_deg);
      m.tag_pairs.push_back(pe);
    }
  }
  m.tag_distance_rmse = rms(dd);
  m.tag_rotation_rmse_deg = rms(rr);
}

std::vector<TagPose> tagPoses(const TagMap& map) {
  std::vector<TagPose> out;
  for (const auto& e : map.tags) {
    TagPose tp;
    tp.id = e.id;
    tp.size = e.size;
    tp.T = e.T_ref_tag;
    tp.P = e.covariance;
    out.push_back(tp);
  }
  return out;
}

}  // namespace tagvio::eval
