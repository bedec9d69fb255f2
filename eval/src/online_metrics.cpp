#include "tagvio/eval/online_metrics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "nees.hpp"
#include "tagvio/core/errors.hpp"

namespace tagvio::eval {
namespace {
constexpr double kRadToDeg = 180.0 / M_PI;
// NaN without samples (a truth without velocities or body rates)
double rms(double sum, long n) {
  return n ? std::sqrt(sum / static_cast<double>(n)) : std::numeric_limits<double>::quiet_NaN();
}
}  // namespace

// ---------------------------------------------------------------------------------------------------------------

void GroundTruthStream::push(const GtState& s) {
  if (!samples_.empty() && s.t_ns <= samples_.back().t_ns)
    throw InputError("ground truth", 0, "timestamps not increasing at t_ns " + std::to_string(s.t_ns));
  samples_.push_back(s);
}

std::optional<GtState> GroundTruthStream::at(int64_t t) const {
  if (samples_.empty() || t < samples_.front().t_ns || t > samples_.back().t_ns) return std::nullopt;
  auto it = std::lower_bound(samples_.begin(), samples_.end(), t,
                             [](const GtState& s, int64_t tt) { return s.t_ns < tt; });
  if (it->t_ns == t) return *it;
  return interpolateBetween(*(it - 1), *it, t);
}

void GroundTruthStream::dropBefore(int64_t t) {
  while (samples_.size() >= 2 && samples_[1].t_ns <= t) samples_.pop_front();
}

// ---------------------------------------------------------------------------------------------------------------

OnlineMetrics::OnlineMetrics(const std::vector<double>& rpe_distances, bool keep_rows) : keep_rows_(keep_rows) {
  for (double d : rpe_distances) rpe_.push_back(Rpe{d, {}, 0, 0, 0});
}

void OnlineMetrics::add(const EstState& e, const GtState& g) {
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
  ++n_;
  sp_ += r.e_p.squaredNorm();
  sr_ += r.e_theta.squaredNorm();
  if (r.e_v.allFinite()) {
    sv_ += r.e_v.squaredNorm();
    ++n_vel_;
  }
  if (r.e_w.allFinite()) {
    sw_ += r.e_w.squaredNorm();
    ++n_rate_;
  }
  pos_max_ = std::max(pos_max_, r.e_p.norm());
  nees_pose_.add(r.nees_pose);
  nees_pos_.add(r.nees_pos);
  nees_rot_.add(r.nees_rot);
  nees_vel_.add(r.nees_vel);
  if (keep_rows_) rows_.push_back(r);

  // relative pose error by travelled distance (true path length): every estimate starts a segment, which ends at
  // the first later estimate at least that distance further along
  if (last_gt_p_) travelled_ += (g.T_world_imu.p - *last_gt_p_).norm();
  last_gt_p_ = g.T_world_imu.p;
  for (Rpe& seg : rpe_) {
    seg.open.push_back({travelled_, e.T_ref_imu, g.T_world_imu});
    while (!seg.open.empty() && travelled_ - seg.open.front().travelled >= seg.distance) {
      const Open& s = seg.open.front();
      const Pose err = (s.est.inverse() * e.T_ref_imu).inverse() * (s.gt.inverse() * g.T_world_imu);
      seg.sum_p += err.p.squaredNorm();
      seg.sum_r += logQuat(err.q).squaredNorm();
      ++seg.n;
      seg.open.pop_front();
    }
  }
}

Metrics OnlineMetrics::metrics() const {
  Metrics m;
  m.n = static_cast<int>(n_);
  if (n_ == 0) return m;
  m.ate_pos_rmse = rms(sp_, n_);
  m.ate_rot_rmse_deg = rms(sr_, n_) * kRadToDeg;
  m.vel_rmse = rms(sv_, n_vel_);
  m.rate_rmse = rms(sw_, n_rate_);
  m.pos_max = pos_max_;
  const auto mean = [](const Mean& x) {
    return x.n ? x.sum / static_cast<double>(x.n) : std::numeric_limits<double>::quiet_NaN();
  };
  m.mean_nees_pose = mean(nees_pose_);
  m.mean_nees_pos = mean(nees_pos_);
  m.mean_nees_rot = mean(nees_rot_);
  m.mean_nees_vel = mean(nees_vel_);
  for (const Rpe& seg : rpe_)
    if (seg.n > 0) {
      m.rpe_pos_rmse[seg.distance] = rms(seg.sum_p, seg.n);
      m.rpe_rot_rmse_deg[seg.distance] = rms(seg.sum_r, seg.n) * kRadToDeg;
    }
  m.rows = rows_;
  return m;
}

// ---------------------------------------------------------------------------------------------------------------

LiveEvaluation::LiveEvaluation(std::shared_ptr<GroundTruthStream> truth, std::vector<TagPose> gt_tags_world,
                               double horizon_s)
    : truth_(std::move(truth)), tags_(std::move(gt_tags_world)),
      horizon_ns_(static_cast<int64_t>(horizon_s * 1e9)) {}

void LiveEvaluation::addEstimate(const EstState& e, int reference_tag) {
  for (const TagPose& t : tags_)
    if (t.id == reference_tag) {
      pending_.emplace_back(e, t.T);
      break;
    }
  match();
}

void LiveEvaluation::advance(int64_t frame_t_ns) {
  match();
  if (pending_.empty()) truth_->dropBefore(frame_t_ns - horizon_ns_);
}

void LiveEvaluation::match() {
  // match every estimate the ground truth has passed
  while (!pending_.empty() && !truth_->empty() && truth_->lastTime() >= pending_.front().first.t_ns) {
    const auto& [e, T_world_ref] = pending_.front();
    if (auto g = truth_->at(e.t_ns)) metrics_.add(e, toReferenceFrame(*g, T_world_ref));
    truth_->dropBefore(e.t_ns);
    pending_.pop_front();
  }
}

Metrics LiveEvaluation::finish() {
  match();
  pending_.clear();   // beyond the ground truth: not compared, as evaluate() does
  return metrics_.metrics();
}

}  // namespace tagvio::eval
