// TagEkf batch start-up (FilterConfig::startup_window_s; filter.hpp, START-UP): the IMU state at the start of a
// short window is solved by Levenberg-Marquardt over every corner of the known tags in the window's frames, the
// state being carried from frame to frame by the filter's own closed-form IMU integration; the EKF then starts at
// the window's last frame with that solution and its covariance.
#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Cholesky>

#include "tagvio/filter.hpp"

namespace tagvio {

using ekf::kImuDim;
using Vec17 = Eigen::Matrix<double, kImuDim, 1>;

namespace {

/// Integrates an IMU state through buffered samples exactly as TagEkf::addImu does (midpoint of each interval
/// between samples, steps of at most one IMU period); before the first and after the last sample the nearest
/// sample is held.
struct WindowIntegrator {
  const std::vector<ImuSample>& samples;
  double gravity;
  double max_dt;

  void step(ekf::ImuNominal& x, const Vec3& w, const Vec3& a, double total) const {
    if (!(total > 0.0)) return;
    const int steps = std::max(1, static_cast<int>(std::ceil(total / max_dt - 1e-9)));
    const double dt = total / steps;
    for (int k = 0; k < steps; ++k) x = ekf::propagateMean(x, w, a, dt, gravity);
  }

  ekf::ImuNominal run(ekf::ImuNominal x, int64_t t, int64_t t_to) const {
    if (samples.empty()) return x;
    for (size_t i = 0; i + 1 < samples.size() && t < t_to; ++i) {
      const ImuSample& a = samples[i];
      const ImuSample& b = samples[i + 1];
      if (b.t_ns <= t) continue;
      const int64_t lo = std::max(t, a.t_ns), hi = std::min(t_to, b.t_ns);
      if (lo > t) {
        step(x, a.gyro, a.accel, static_cast<double>(lo - t) * 1e-9);
        t = lo;
      }
      if (hi > lo) {
        const ImuSample mid = ekf::interpolateImu(a, b, lo + (hi - lo) / 2);
        step(x, mid.gyro, mid.accel, static_cast<double>(hi - lo) * 1e-9);
        t = hi;
      }
    }
    if (t < t_to) step(x, samples.back().gyro, samples.back().accel, static_cast<double>(t_to - t) * 1e-9);
    return x;
  }
};

}  // namespace

bool TagEkf::windowStartUp(int64_t t_ns, const std::vector<TagDetection>& dets) {
  Pose C;
  Mat6 Sigma;
  if (window_.empty()) {
    // the window opens at a frame from which the classic start-up would be possible
    Vec3 a_mean;
    double spread2;
    // (the limit of this moment holds for the whole window: after init_anchor_max_wait_s it follows the best view)
    window_anchor_limit_ = anchorLimit(t_ns);
    const TagDetection* anchor = chooseAnchor(t_ns, dets, window_anchor_limit_, &C, &Sigma);
    if (!anchor || !accelWindow(t_ns, &a_mean, &spread2)) return false;
    // the batch needs a fixed anchor (the future reference tag or a tag of a fixed map); a map tag that comes
    // with a covariance starts the classic way
    if (have_map_ && !fixed_tags_.count(anchor->id)) return startUp(t_ns, dets);
    window_.push_back({t_ns, dets});
    return false;
  }
  if (t_ns <= window_.back().t_ns) return false;
  window_.push_back({t_ns, dets});
  const int64_t window_ns = static_cast<int64_t>(cfg_.startup_window_s * 1e9);
  const int64_t span = t_ns - window_.front().t_ns;
  if (span < window_ns) return false;

  // the tags known before start-up: the anchor (it becomes ref, the identity) or the fixed map
  const WindowFrame& first = window_.front();
  const TagDetection* anchor = chooseAnchor(first.t_ns, first.dets, window_anchor_limit_, &C, &Sigma);
  auto restart = [&]() {
    // start a new window, from this frame if it can open one
    window_.clear();
    return windowStartUp(t_ns, dets);
  };
  if (!anchor) return restart();  // (cannot happen: the window opened on this frame's anchor)
  std::map<int, Pose> known;
  if (have_map_) {
    known = fixed_tags_;
  } else {
    known[anchor->id] = Pose::Identity();
  }
  auto seesKnown = [&](const std::vector<TagDetection>& ds) {
    return std::any_of(ds.begin(), ds.end(), [&](const TagDetection& d) { return known.count(d.id) > 0; });
  };
  if (!seesKnown(dets)) {
    // the state at the end of the window must be observed; wait a little, else start over
    if (span > 3 * window_ns) return restart();
    return false;
  }
  Vec3 a_mean;
  double spread2;
  if (!accelWindow(first.t_ns, &a_mean, &spread2)) return restart();
  // both planar-pose solutions of the first anchor view seed the batch: a far tag's view may have looked
  // unambiguous alone, the window tells (the worse basin must lose by a likelihood ratio of 1000, else wait)
  ekf::ImuNominal x_end;
  ekf::Mat17 P_end;
  double best_cost = std::numeric_limits<double>::infinity(), other_cost = best_cost;
  std::vector<Pose> seeds{C};
  for (const PnpSolution& s : solveTagPnp(anchor->corners_px, sizeOf(anchor->id), calib_.camera, singleViewSigma())) {
    if (logQuat(s.T_cam_tag.q.inverse() * C.q).norm() > 0.035) seeds.push_back(s.T_cam_tag);
  }
  for (const Pose& Cs : seeds) {
    ekf::ImuNominal xe;
    ekf::Mat17 Pe;
    double cost = 0.0;
    if (!solveStartWindow(known, startGuess(known.at(anchor->id), Cs, a_mean), gravitySigma(a_mean, spread2), &xe, &Pe,
                          &cost)) {
      continue;
    }
    if (cost < best_cost) {
      other_cost = best_cost;
      best_cost = cost;
      x_end = xe;
      P_end = Pe;
    } else {
      other_cost = std::min(other_cost, cost);
    }
  }
  // (batch costs are sums of squared whitened residuals: -2 log likelihood up to a constant)
  if (!std::isfinite(best_cost) || other_cost - best_cost <= ekf::kPnpDecisionChi2) return restart();

  // bookkeeping of the classic start-up at the window's first frame (reference tag, map priors, extrinsics
  // block), then the IMU part replaced by the window's solution at its last frame (no cross terms: the batch
  // takes the extrinsics and the fixed tags as exact)
  const std::vector<TagDetection> first_dets = first.dets;
  const int64_t t_first = first.t_ns;
  if (!startUp(t_first, first_dets, false, window_anchor_limit_)) return restart();
  x_ = x_end;
  x_lin_ = x_;  // the covariance below is the window solution's, linearised there (not at startUp's guess)
  P_.topRows<kImuDim>().setZero();
  P_.leftCols<kImuDim>().setZero();
  P_.topLeftCorner<kImuDim, kImuDim>() = 0.5 * (P_end + P_end.transpose());
  t_ns_ = t_ns;
  counters_.start_t_ns = t_ns;
  last_rate_ = (imu_buffer_.empty() ? Vec3::Zero() : imu_buffer_.back().gyro) - x_.bg;
  for (const WindowFrame& f : window_)
    for (const auto& d : f.dets)
      if (known.count(d.id)) ++info_[d.id].times_seen;
  imu_buffer_.clear();
  window_.clear();

  // the other tags of the last frame: map priors are updated, new tags initialised from this pose
  std::map<int, int> count;
  for (const auto& d : dets) ++count[d.id];
  for (const auto& d : dets) {
    if (count[d.id] != 1 || known.count(d.id)) continue;
    if (tags_.count(d.id)) {
      updateTag(d);
    } else if (observeNewTag(d)) {
      info_[d.id].times_seen = 1;
    }
  }
  return true;
}

bool TagEkf::solveStartWindow(const std::map<int, Pose>& known, const ekf::ImuNominal& guess, double gravity_sigma,
                              ekf::ImuNominal* x_end, ekf::Mat17* P_end, double* cost_out) const {
  const WindowIntegrator integ{imu_buffer_, calib_.gravity, 1.0 / std::max(noise_.rate_hz, 1.0)};
  // the observations: every usable, unique detection of a known tag in the window
  struct Obs {
    size_t frame;
    const TagDetection* det;
  };
  std::vector<Obs> obs;
  std::vector<int> frames_with_obs;
  for (size_t k = 0; k < window_.size(); ++k) {
    std::map<int, int> count;
    for (const auto& d : window_[k].dets) ++count[d.id];
    bool any = false;
    for (const auto& d : window_[k].dets) {
      if (count[d.id] == 1 && known.count(d.id) && cornersUsable(d)) {
        obs.push_back({k, &d});
        any = true;
      }
    }
    if (any) frames_with_obs.push_back(static_cast<int>(k));
  }
  if (frames_with_obs.size() < 3) return false;
  const int n_corner = 8 * static_cast<int>(obs.size());
  const int n_res = n_corner + 3 + 3 + 3 + 2;  // corners, priors on velocity, biases, gravity direction
  const double sv = cfg_.init_sigma_velocity, sa = cfg_.init_sigma_accel_bias, sg = cfg_.init_sigma_gyro_bias;

  // whitened residuals of a start state x0 at the window's first frame
  auto residuals = [&](const ekf::ImuNominal& x0) {
    Eigen::VectorXd r(n_res);
    ekf::ImuNominal x = x0;
    int64_t t = window_.front().t_ns;
    size_t frame = 0;
    int row = 0;
    for (const Obs& o : obs) {
      if (o.frame != frame || row == 0) {
        x = integ.run(x, t, window_[o.frame].t_ns);
        t = window_[o.frame].t_ns;
        frame = o.frame;
      }
      ekf::Vec8 z;
      if (ekf::predictCorners(calib_.camera, x.T_ref_imu, T_imu_cam_, known.at(o.det->id), sizeOf(o.det->id), &z)) {
        for (int i = 0; i < 4; ++i) r.segment<2>(row + 2 * i) = (o.det->corners_px[i] - z.segment<2>(2 * i)) / singleViewSigma();
      } else {
        r.segment<8>(row).setConstant(1e3);  // behind the camera
      }
      row += 8;
    }
    r.segment<3>(row) = x0.v / sv;
    r.segment<3>(row + 3) = x0.ba / sa;
    r.segment<3>(row + 6) = x0.bg / sg;
    r.segment<2>(row + 9) = ekf::boxminus(x0, guess).segment<2>(15) / gravity_sigma;
    return r;
  };

  // Levenberg-Marquardt on the 17-dim tangent of x0, numerical (central) Jacobians
  ekf::ImuNominal x0 = guess;
  Eigen::VectorXd r = residuals(x0);
  double cost = r.squaredNorm();
  double lambda = 1e-4;
  Eigen::MatrixXd J(n_res, kImuDim);
  Eigen::Matrix<double, kImuDim, kImuDim> H;
  auto jacobian = [&](const ekf::ImuNominal& x) {
    const double eps = 1e-6;
    for (int j = 0; j < kImuDim; ++j) {
      Vec17 d = Vec17::Zero();
      d(j) = eps;
      J.col(j) = (residuals(ekf::boxplus(x, d)) - residuals(ekf::boxplus(x, -d))) / (2 * eps);
    }
  };
  jacobian(x0);
  for (int it = 0; it < 50; ++it) {
    H = J.transpose() * J;
    const Vec17 grad = J.transpose() * r;
    Eigen::Matrix<double, kImuDim, kImuDim> A = H;
    A.diagonal() += lambda * H.diagonal().cwiseMax(1e-9);
    const Vec17 step = -A.ldlt().solve(grad);
    if (!step.allFinite()) return false;
    const ekf::ImuNominal x1 = ekf::boxplus(x0, step);
    const Eigen::VectorXd r1 = residuals(x1);
    const double cost1 = r1.squaredNorm();
    if (cost1 < cost) {
      const bool done = cost - cost1 < 1e-10 * cost || step.norm() < 1e-10;
      x0 = x1;
      r = r1;
      cost = cost1;
      lambda = std::max(lambda / 10.0, 1e-9);
      jacobian(x0);
      if (done) break;
    } else {
      lambda *= 10.0;
      if (lambda > 1e8) break;
    }
  }
  H = J.transpose() * J;
  // a wrong basin (the other planar-pose solution, a bad guess) leaves corners far off: the fit must be plausible,
  // RMS whitened corner residual below 3
  const double corner_chi2 = r.head(n_corner).squaredNorm();
  if (!std::isfinite(corner_chi2) || corner_chi2 > 9.0 * n_corner) return false;
  if (cost_out) *cost_out = cost;
  const Eigen::LLT<Eigen::Matrix<double, kImuDim, kImuDim>> llt(H);
  if (llt.info() != Eigen::Success) return false;
  const ekf::Mat17 P0 = llt.solve(ekf::Mat17::Identity());

  // carry the solution and its covariance to the last frame: P_end = F P0 F^T, F numerical. The batch takes the
  // window's IMU as exact: adding its process noise on top (F P0 F^T + Q) made the start underconfident (pose
  // ANEES 3.5 for d = 6 over 20 seeds, StartupWindow test), since the last frames of the window pin the end state
  // directly; without it 5.0 (pose) and 3.1 (velocity, d = 3)
  const int64_t t0 = window_.front().t_ns, t1 = window_.back().t_ns;
  *x_end = integ.run(x0, t0, t1);
  ekf::Mat17 F;
  for (int j = 0; j < kImuDim; ++j) {
    const double eps = 1e-6;
    Vec17 d = Vec17::Zero();
    d(j) = eps;
    F.col(j) = (ekf::boxminus(integ.run(ekf::boxplus(x0, d), t0, t1), *x_end) -
                ekf::boxminus(integ.run(ekf::boxplus(x0, -d), t0, t1), *x_end)) /
               (2 * eps);
  }
  *P_end = F * P0 * F.transpose();
  return P_end->allFinite();
}

}  // namespace tagvio
