#include "tagvio/eval/evaluation.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/SVD>

#include "tagvio/core/errors.hpp"

namespace tagvio::eval {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// quadratic form e^T P^-1 e by Cholesky; NaN if P is not positive definite
template <int D>
double nees(const Eigen::Matrix<double, D, 1>& e, const Eigen::Matrix<double, D, D>& P) {
  Eigen::LLT<Eigen::Matrix<double, D, D>> llt(P);
  if (llt.info() != Eigen::Success) return std::numeric_limits<double>::quiet_NaN();
  return e.dot(llt.solve(e));
}

double rms(const std::vector<double>& sq) {
  if (sq.empty()) return 0.0;
  double s = 0;
  for (double x : sq) s += x;
  return std::sqrt(s / sq.size());
}

double meanFinite(const std::vector<ErrorRow>& rows, double ErrorRow::*field) {
  double s = 0;
  int n = 0;
  for (const auto& r : rows)
    if (std::isfinite(r.*field)) {
      s += r.*field;
      ++n;
    }
  return n ? s / n : std::numeric_limits<double>::quiet_NaN();
}

}  // namespace

Alignment parseAlignment(const std::string& s) {
  if (s == "none") return Alignment::None;
  if (s == "se3") return Alignment::SE3;
  if (s == "posyaw") return Alignment::PositionYaw;
  throw ConfigError("unknown alignment '" + s + "' (known: none, se3, posyaw)");
}

std::vector<GtState> toReferenceFrame(const std::vector<GtState>& gt, const Pose& T_world_ref) {
  const Pose T_ref_world = T_world_ref.inverse();
  std::vector<GtState> out = gt;
  for (auto& s : out) {
    s.T_world_imu = T_ref_world * s.T_world_imu;  // now T_ref_imu
    s.v_world = T_ref_world.q * s.v_world;        // now v_ref
  }
  return out;
}

std::optional<GtState> interpolate(const std::vector<GtState>& gt, int64_t t) {
  if (gt.empty() || t < gt.front().t_ns || t > gt.back().t_ns) return std::nullopt;
  auto it = std::lower_bound(gt.begin(), gt.end(), t, [](const GtState& s, int64_t tt) { return s.t_ns < tt; });
  if (it->t_ns == t) return *it;
  const GtState& b = *it;
  const GtState& a = *(it - 1);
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

  // per-step errors and NEES
  std::vector<double> sp, sr, sv, sw;
  for (size_t i = 0; i < est.size(); ++i) {
    const EstState& e = est[i];
    const GtState& g = match[i];
    ErrorRow r;
    r.t_ns = e.t_ns;
    const Vec6 d = boxminus(g.T_world_imu, e.T_ref_imu);
    r.e_p = d.head<3>();
    r.e_theta = d.tail<3>();
    r.e_v = g.v_world - e.v_ref;
    r.e_w = g.omega_imu - e.omega_imu;
    r.nees_pose = nees<6>(d, e.P_pose);
    r.nees_pos = nees<3>(r.e_p, Mat3(e.P_pose.topLeftCorner<3, 3>()));
    r.nees_rot = nees<3>(r.e_theta, Mat3(e.P_pose.bottomRightCorner<3, 3>()));
    r.nees_vel = nees<3>(r.e_v, e.P_vel);
    for (int k = 0; k < 3; ++k) {
      r.sigma_p[k] = std::sqrt(std::max(0.0, e.P_pose(k, k)));
      r.sigma_theta[k] = std::sqrt(std::max(0.0, e.P_pose(3 + k, 3 + k)));
      r.sigma_v[k] = std::sqrt(std::max(0.0, e.P_vel(k, k)));
    }
    sp.push_back(r.e_p.squaredNorm());
    sr.push_back(r.e_theta.squaredNorm());
    sv.push_back(r.e_v.squaredNorm());
    if (r.e_w.allFinite()) sw.push_back(r.e_w.squaredNorm());
    m.pos_max = std::max(m.pos_max, r.e_p.norm());
    m.rows.push_back(r);
  }
  m.ate_pos_rmse = rms(sp);
  m.ate_rot_rmse_deg = rms(sr) * kRadToDeg;
  m.vel_rmse = rms(sv);
  m.rate_rmse = rms(sw);
  m.mean_nees_pose = meanFinite(m.rows, &ErrorRow::nees_pose);
  m.mean_nees_pos = meanFinite(m.rows, &ErrorRow::nees_pos);
  m.mean_nees_rot = meanFinite(m.rows, &ErrorRow::nees_rot);
  m.mean_nees_vel = meanFinite(m.rows, &ErrorRow::nees_vel);

  // relative pose error by travelled distance (true path length)
  std::vector<double> travelled(est.size(), 0.0);
  for (size_t i = 1; i < est.size(); ++i)
    travelled[i] = travelled[i - 1] + (match[i].T_world_imu.p - match[i - 1].T_world_imu.p).norm();
  for (double dist : rpe_distances) {
    std::vector<double> ep, er;
    size_t j = 0;
    for (size_t i = 0; i < est.size(); ++i) {
      while (j < est.size() && travelled[j] - travelled[i] < dist) ++j;
      if (j >= est.size()) break;
      const Pose dgt = match[i].T_world_imu.inverse() * match[j].T_world_imu;
      const Pose dest = est[i].T_ref_imu.inverse() * est[j].T_ref_imu;
      const Pose err = dest.inverse() * dgt;
      ep.push_back(err.p.squaredNorm());
      er.push_back(logQuat(err.q).squaredNorm());
    }
    if (!ep.empty()) {
      m.rpe_pos_rmse[dist] = rms(ep);
      m.rpe_rot_rmse_deg[dist] = rms(er) * kRadToDeg;
    }
  }
  return m;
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
