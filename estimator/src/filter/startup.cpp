// Start-up of the filter (startup.hpp; docs/filter.md, "Start-up").
#include "tagvio/filter/startup.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>

#include <Eigen/Cholesky>

#include "tagvio/filter/tag_init.hpp"
#include "tagvio/frontend/corner_prediction.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio::ekf {

namespace {

// after anchor_max_wait_s, an anchor view is accepted if its PnP attitude sigma is at most this many times the
// best seen so far (doubled after every further anchor_max_wait_s)
constexpr double kAnchorWaitFactor = 1.5;

/// Integrates an IMU state through buffered samples exactly as the filter does (midpoint of each interval
/// between samples, steps of at most one IMU period); before the first and after the last sample the nearest
/// sample is held.
struct WindowIntegrator {
  const std::vector<ImuSample>& samples;
  double gravity;
  double max_dt;

  void step(ImuNominal& x, const Vec3& w, const Vec3& a, double total) const {
    if (!(total > 0.0)) return;
    const int steps = std::max(1, static_cast<int>(std::ceil(total / max_dt - 1e-9)));
    const double dt = total / steps;
    for (int k = 0; k < steps; ++k) x = propagateMean(x, w, a, dt, gravity);
  }

  ImuNominal run(ImuNominal x, int64_t t, int64_t t_to) const {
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
        const ImuSample mid = interpolateImu(a, b, lo + (hi - lo) / 2);
        step(x, mid.gyro, mid.accel, static_cast<double>(hi - lo) * 1e-9);
        t = hi;
      }
    }
    if (t < t_to) step(x, samples.back().gyro, samples.back().accel, static_cast<double>(t_to - t) * 1e-9);
    return x;
  }
};

}  // namespace

void StartUp::addImu(const ImuSample& s) {
  // the gravity window and up to three batch windows
  imu_.push_back(s);
  const int64_t keep = static_cast<int64_t>((2.0 * opt_.gravity_window_s + 3.0 * opt_.window_s) * 1e9);
  auto first = std::find_if(imu_.begin(), imu_.end(), [&](const ImuSample& b) { return b.t_ns >= s.t_ns - keep; });
  imu_.erase(imu_.begin(), first);
}

double StartUp::anchorLimit(int64_t t_ns) const {
  // after the wait: a view at most kAnchorWaitFactor times as uncertain as the best one seen so far, the factor
  // doubling with every further wait period (so the filter does start, from as good a view as the data offers)
  const double wait = opt_.anchor_max_wait_s;
  if (wait > 0.0 && first_anchor_view_ns_ >= 0) {
    const double waited = static_cast<double>(t_ns - first_anchor_view_ns_) * 1e-9;
    if (waited >= wait) {
      const double periods = std::floor(waited / wait) - 1.0;
      return std::max(opt_.anchor_max_rot_sigma,
                      kAnchorWaitFactor * std::pow(2.0, std::min(periods, 30.0)) * best_anchor_rot_sigma_);
    }
  }
  return opt_.anchor_max_rot_sigma;
}

const TagDetection* StartUp::chooseAnchor(int64_t t_ns, const std::vector<TagDetection>& dets, const KnownTags& known,
                                          double max_rot_sigma, Pose* C, Mat6* Sigma) {
  // the anchor: a tag of the loaded map, else the configured reference tag, else the first tag seen
  const TagDetection* anchor = nullptr;
  const int64_t counted_ns = last_counted_ns_;
  for (const auto& d : dets) {
    bool eligible;
    if (known.have_map) {
      eligible = known.fixed.count(d.id) || std::any_of(known.priors.begin(), known.priors.end(),
                                                        [&](const TagMapEntry& e) { return e.id == d.id; });
    } else {
      eligible = known.reference_id < 0 || d.id == known.reference_id;
    }
    // the anchor defines ref: a small or distant tag whose two IPPE solutions both fit would flip the whole
    // frame, so wait for a view that tells them apart; of those, the best-determined attitude, and only below
    // max_rot_sigma (a poor first attitude is linearised badly into every tag initialised from it)
    Pose Cd;
    Mat6 Sd;
    if (eligible && usable_(d) && tagPnpPose(d, size_of_(d.id), cam_, sigmaPx(d), ambiguity_px_, true, &Cd, &Sd)) {
      const double rot_sigma = attitudeSigma(Sd);
      if (t_ns > counted_ns) {
        last_counted_ns_ = t_ns;
        ++anchor_views_;
        if (first_anchor_view_ns_ < 0) first_anchor_view_ns_ = t_ns;
        if (best_anchor_rot_sigma_ < 0.0 || rot_sigma < best_anchor_rot_sigma_) best_anchor_rot_sigma_ = rot_sigma;
      }
      if (rot_sigma < max_rot_sigma &&
          (!anchor || Sd.bottomRightCorner<3, 3>().trace() < Sigma->bottomRightCorner<3, 3>().trace())) {
        anchor = &d;
        *C = Cd;
        *Sigma = Sd;
      }
    }
  }
  return anchor;
}

bool StartUp::accelWindow(int64_t t_ns, Vec3* a_mean, double* spread2) const {
  // mean and spread of the accelerometer over the gravity window ending at t_ns
  std::vector<Vec3> acc;
  for (const auto& s : imu_)
    if (s.t_ns >= t_ns - static_cast<int64_t>(opt_.gravity_window_s * 1e9) && s.t_ns <= t_ns) acc.push_back(s.accel);
  if (acc.size() < 3) return false;
  *a_mean = Vec3::Zero();
  for (const auto& a : acc) *a_mean += a;
  *a_mean /= static_cast<double>(acc.size());
  *spread2 = 0.0;
  for (const auto& a : acc) *spread2 += (a - *a_mean).squaredNorm();
  *spread2 /= static_cast<double>(acc.size());
  return a_mean->norm() > 1e-3;
}

double StartUp::gravitySigma(const Vec3& a_mean, double spread2) const {
  // tilt sigma: spread in the window, accelerometer bias, and the mean motion acceleration (its vertical part is
  // seen as |a_mean| - g; the horizontal part, the one that tilts, is taken as large or as configured)
  const double g = gravity_, sa = opt_.sigma_accel_bias;
  const double a_motion = std::max(opt_.sigma_motion_accel, std::abs(a_mean.norm() - g));
  return std::max(std::sqrt(spread2 + sa * sa + a_motion * a_motion) / g, opt_.sigma_gravity_min);
}

ImuNominal StartUp::startGuess(const Pose& A, const Pose& C, const Vec3& a_mean) const {
  // T_ref_imu = T_ref_tag * T_cam_tag^-1 * T_imu_cam^-1; g_ref = R_ref_imu g_imu, g_imu = -a_mean |g| / |a_mean|
  ImuNominal x;
  x.T_ref_imu = A * C.inverse() * T_imu_cam_.inverse();
  x.R_g = rotationBetween(Vec3(0, 0, -1), x.T_ref_imu.q * (-a_mean.normalized()));
  return x;
}

std::optional<StartResult> StartUp::addFrame(int64_t t_ns, const std::vector<TagDetection>& dets, KnownTags& known,
                                             SizeOf size_of, Usable usable) {
  size_of_ = std::move(size_of);
  usable_ = std::move(usable);
  if (opt_.window_s > 0.0) return window(t_ns, dets, known);
  return singleView(t_ns, dets, known, anchorLimit(t_ns));
}

std::optional<StartResult> StartUp::singleView(int64_t t_ns, const std::vector<TagDetection>& dets, KnownTags& known,
                                               double anchor_limit) {
  Pose C;
  Mat6 Sigma;
  const TagDetection* anchor = chooseAnchor(t_ns, dets, known, anchor_limit, &C, &Sigma);
  if (!anchor) return std::nullopt;
  // gravity from the accelerometer window
  Vec3 a_mean;
  double spread2 = 0.0;
  if (!accelWindow(t_ns, &a_mean, &spread2)) return std::nullopt;

  if (!known.have_map) {
    if (known.reference_id < 0) known.reference_id = anchor->id;
    known.fixed[known.reference_id] = Pose::Identity();
  }
  StartResult res;
  res.t_ns = t_ns;
  res.reference_id = known.reference_id;
  res.used_ids.insert(anchor->id);
  EkfState& s = res.state;
  s.x.setCalibratedExtrinsics(T_imu_cam_);
  s.x.setCalibratedCamera(cam_);

  // layout: IMU | map priors | extrinsics | intrinsics | time offset | tag size scale; the IMU pose rows filled by augmentation below
  s.reset(ImuNominal(), Mat17::Zero());
  for (const auto& e : known.priors) s.addTag(e.id, e.T_ref_tag, Eigen::MatrixXd::Zero(6, s.dim()), e.covariance);
  known.priors.clear();
  if (extr_.estimate) {
    Mat6 P_ee = Mat6::Zero();
    P_ee.block<3, 3>(0, 0).diagonal().setConstant(extr_.sigma_pos * extr_.sigma_pos);
    P_ee.block<3, 3>(3, 3).diagonal().setConstant(extr_.sigma_rot * extr_.sigma_rot);
    s.addExtrinsics(T_imu_cam_, P_ee);
  }
  Eigen::MatrixXd E_k;
  if (intr_.estimate) {
    const int k = cam_.numIntrinsics();
    Eigen::VectorXd sigma(k);
    sigma.setConstant(intr_.sigma_distortion);
    sigma.head<4>() << intr_.sigma_focal_px, intr_.sigma_focal_px, intr_.sigma_center_px, intr_.sigma_center_px;
    s.addIntrinsics(sigma.cwiseAbs2().asDiagonal());
    // the anchor's PnP was made with the calibrated intrinsics: the start pose is correlated with their error
    E_k = pnpIntrinsicsJacobian(cam_, C, size_of_(anchor->id));
  }
  if (td_.estimate) s.addTimeOffset(td_.sigma_s);
  if (size_.estimate) s.addTagScale(size_.sigma);
  Eigen::MatrixXd& P = s.P;

  // T_ref_imu = T_ref_tag * T_cam_tag^-1 * T_imu_cam^-1, the pose rows by augmentation
  const Pose A = s.x.hasTag(anchor->id) ? s.x.tag(anchor->id) : known.fixed.at(anchor->id);
  seedImuPoseFromTag(s, anchor->id, A, C, Sigma, E_k);
  const Pose X = s.x.imu.T_ref_imu;

  // velocity and biases
  const double sv = opt_.sigma_velocity, sa = opt_.sigma_accel_bias, sg = opt_.sigma_gyro_bias;
  P.block<3, 3>(ImuBlock::kVelocity, ImuBlock::kVelocity).diagonal().setConstant(sv * sv);
  P.block<3, 3>(ImuBlock::kAccelBias, ImuBlock::kAccelBias).diagonal().setConstant(sa * sa);
  P.block<3, 3>(ImuBlock::kGyroBias, ImuBlock::kGyroBias).diagonal().setConstant(sg * sg);

  // gravity direction: g_ref = R_ref_imu g_imu, g_imu = -a_mean |g|/|a_mean|
  s.x.imu = startGuess(A, C, a_mean);
  const Vec3 g_imu_dir = -a_mean.normalized();
  const double g = gravity_;
  const Eigen::Matrix<double, 3, 2> Jg = gravityJacobian(s.x.imu.R_g, g);
  // dg = Jg^+ d(g_ref), d(g_ref)/d(dθ) = -R hat(g_imu); Jg has orthogonal columns of norm g: Jg^+ = Jg^T / g^2
  const Eigen::Matrix<double, 2, 3> J_gth = -(Jg.transpose() * X.R() * hat(g_imu_dir * g)) / (g * g);
  const Eigen::MatrixXd Cg = J_gth * P.middleRows<3>(ImuBlock::kAttitude);
  P.middleRows<2>(ImuBlock::kGravity) = Cg;
  P.middleCols<2>(ImuBlock::kGravity) = Cg.transpose();
  const double s_dir = gravitySigma(a_mean, spread2);
  P.block<2, 2>(ImuBlock::kGravity, ImuBlock::kGravity) =
      Cg.middleCols<3>(3) * J_gth.transpose() + s_dir * s_dir * Eigen::Matrix2d::Identity();
  s.symmetrise();

  wait_expired_ = attitudeSigma(Sigma) >= opt_.anchor_max_rot_sigma;
  if (!imu_.empty()) res.body_rate = imu_.back().gyro;
  return res;
}

std::optional<StartResult> StartUp::window(int64_t t_ns, const std::vector<TagDetection>& dets, KnownTags& known) {
  Pose C;
  Mat6 Sigma;
  if (frames_.empty()) {
    // the window opens at a frame from which the single-view start-up would be possible
    Vec3 a_mean;
    double spread2;
    // (the limit of this moment holds for the whole window: after anchor_max_wait_s it follows the best view)
    window_anchor_limit_ = anchorLimit(t_ns);
    const TagDetection* anchor = chooseAnchor(t_ns, dets, known, window_anchor_limit_, &C, &Sigma);
    if (!anchor || !accelWindow(t_ns, &a_mean, &spread2)) return std::nullopt;
    // the batch needs a fixed anchor (the future reference tag or a tag of a fixed map); a map tag that comes
    // with a covariance starts from the single view
    if (known.have_map && !known.fixed.count(anchor->id)) return singleView(t_ns, dets, known, anchorLimit(t_ns));
    frames_.push_back({t_ns, dets});
    return std::nullopt;
  }
  if (t_ns <= frames_.back().t_ns) return std::nullopt;
  frames_.push_back({t_ns, dets});
  const int64_t window_ns = static_cast<int64_t>(opt_.window_s * 1e9);
  const int64_t span = t_ns - frames_.front().t_ns;
  if (span < window_ns) return std::nullopt;

  // the tags known before start-up: the anchor (it becomes ref, the identity) or the fixed map
  const WindowFrame first = frames_.front();
  const TagDetection* anchor = chooseAnchor(first.t_ns, first.dets, known, window_anchor_limit_, &C, &Sigma);
  auto restart = [&]() {
    // start a new window, from this frame if it can open one
    frames_.clear();
    return window(t_ns, dets, known);
  };
  if (!anchor) return restart();  // (cannot happen: the window opened on this frame's anchor)
  std::map<int, Pose> fixed;
  if (known.have_map) {
    fixed = known.fixed;
  } else {
    fixed[anchor->id] = Pose::Identity();
  }
  auto seesKnown = [&](const std::vector<TagDetection>& ds) {
    return std::any_of(ds.begin(), ds.end(), [&](const TagDetection& d) { return fixed.count(d.id) > 0; });
  };
  if (!seesKnown(dets)) {
    // the state at the end of the window must be observed; wait a little, else start over
    if (span > 3 * window_ns) return restart();
    return std::nullopt;
  }
  Vec3 a_mean;
  double spread2;
  if (!accelWindow(first.t_ns, &a_mean, &spread2)) return restart();
  // both planar-pose solutions of the first anchor view seed the batch: a far tag's view may have looked
  // unambiguous alone, the window tells (the worse basin must lose by a likelihood ratio of 1000, else wait)
  ImuNominal x_end, best_guess;
  Mat17 P_end;
  double best_cost = std::numeric_limits<double>::infinity(), other_cost = best_cost;
  std::vector<Pose> seeds{C};
  for (const PnpSolution& p : solveTagPnp(anchor->corners_px, size_of_(anchor->id), cam_, sigmaPx(*anchor))) {
    if (logQuat(p.T_cam_tag.q.inverse() * C.q).norm() > 0.035) seeds.push_back(p.T_cam_tag);
  }
  for (const Pose& Cs : seeds) {
    ImuNominal xe;
    Mat17 Pe;
    double cost = 0.0;
    const ImuNominal guess = startGuess(fixed.at(anchor->id), Cs, a_mean);
    if (!solveWindow(fixed, guess, gravitySigma(a_mean, spread2), &xe, &Pe, &cost)) continue;
    if (cost < best_cost) {
      best_guess = guess;
      other_cost = best_cost;
      best_cost = cost;
      x_end = xe;
      P_end = Pe;
    } else {
      other_cost = std::min(other_cost, cost);
    }
  }
  // (batch costs are sums of squared whitened residuals: -2 log likelihood up to a constant)
  if (!std::isfinite(best_cost) || other_cost - best_cost <= kPnpDecisionChi2) return restart();

  // the layout of the single-view start at the window's first frame (reference tag, map priors, extrinsics
  // block), then the IMU part replaced by the window's solution at its last frame (no cross terms: the batch
  // takes the extrinsics and the fixed tags as exact)
  std::optional<StartResult> res = singleView(first.t_ns, first.dets, known, window_anchor_limit_);
  if (!res) return restart();
  EkfState& s = res->state;
  s.x.imu = x_end;
  s.P.topRows<kImuDim>().setZero();
  s.P.leftCols<kImuDim>().setZero();
  s.P.topLeftCorner<kImuDim, kImuDim>() = 0.5 * (P_end + P_end.transpose());
  // The batch took the calibration as exact: its solution moves with the error of every calibration block the
  // state estimates, e_x = J_c e_c, J_c by central differences of the batch, each parameter moved by half its prior
  // sigma. Then P_xx += J_c P_cc J_cᵀ and P_xc = J_c P_cc (the blocks' priors are uncorrelated).
  //  - intrinsics: each of [fx fy cx cy coeffs];
  //  - extrinsics: each of T_imu_cam's 6 tangent directions (without them a lever arm 6 cm off stayed at the
  //    calibration's value with a 0.2 mm sigma);
  //  - time offset: every frame of the window at its stamp +- h. (A trajectory merely shifted by dt, e_p = -v e_dt,
  //    e_θ = -w e_dt, e_v = -a e_dt, is not what the batch does: the IMU between the frames holds it back, and the
  //    shift model left dt 2 % short of a 5 ms offset after 30 s, twice its sigma, growing with the window.)
  const double gs = gravitySigma(a_mean, spread2);
  bool solved = true;
  // the column of one parameter: `move(copy, step)` moves a copy of this start-up by step
  auto column = [&](const std::function<void(StartUp&, double)>& move, double h) {
    StartUp plus = *this, minus = *this;
    move(plus, h);
    move(minus, -h);
    ImuNominal xp, xm;
    Mat17 Pp;
    double c;
    if (!plus.solveWindow(fixed, best_guess, gs, &xp, &Pp, &c) || !minus.solveWindow(fixed, best_guess, gs, &xm, &Pp, &c))
      solved = false;
    return Vec17(solved ? Vec17(boxminus(xp, xm) / (2.0 * h)) : Vec17::Zero());
  };
  auto correct = [&](int c0, const Eigen::Matrix<double, kImuDim, Eigen::Dynamic>& J) {
    const Eigen::Index w = J.cols();
    const Eigen::MatrixXd C = J * s.P.block(c0, c0, w, w);
    s.P.topLeftCorner<kImuDim, kImuDim>() += C * J.transpose();
    s.P.block(0, c0, kImuDim, w) = C;
    s.P.block(c0, 0, w, kImuDim) = C.transpose();
  };
  auto halfSigma = [&](int i) { return 0.5 * std::sqrt(s.P(i, i)); };
  if (const int k = s.x.intrinsicsIndex(); k >= 0) {
    const int nk = cam_.numIntrinsics();
    const Eigen::VectorXd k0 = cam_.intrinsics();
    Eigen::Matrix<double, kImuDim, Eigen::Dynamic> J(kImuDim, nk);
    for (int j = 0; j < nk; ++j)
      J.col(j) = column([&](StartUp& u, double h) { u.cam_.setIntrinsics(k0 + h * Eigen::VectorXd::Unit(nk, j)); },
                        halfSigma(k + j));
    correct(k, J);
  }
  if (const int e = s.x.extrinsicsIndex(); e >= 0) {
    Eigen::Matrix<double, kImuDim, Eigen::Dynamic> J(kImuDim, 6);
    for (int j = 0; j < 6; ++j)
      J.col(j) = column([&](StartUp& u, double h) { u.T_imu_cam_ = tagvio::boxplus(T_imu_cam_, Vec6(h * Vec6::Unit(j))); },
                        halfSigma(e + j));
    correct(e, J);
  }
  if (const int d = s.x.timeOffsetIndex(); d >= 0) {
    // the step in whole nanoseconds, the difference over that step
    const double h = std::llround(halfSigma(d) * 1e9) * 1e-9;
    Eigen::Matrix<double, kImuDim, Eigen::Dynamic> J(kImuDim, 1);
    J.col(0) = column([](StartUp& u, double step) { u.frame_shift_ns_ = std::llround(step * 1e9); }, h);
    correct(d, J);
  }
  if (!solved) return restart();
  res->t_ns = t_ns;
  res->from_window = true;
  res->body_rate = (imu_.empty() ? Vec3::Zero() : imu_.back().gyro) - x_end.bg;
  res->used_ids.clear();
  for (const auto& [id, T] : fixed) res->used_ids.insert(id);
  for (const WindowFrame& f : frames_)
    for (const auto& d : f.dets)
      if (fixed.count(d.id)) ++res->views[d.id];
  frames_.clear();
  imu_.clear();
  return res;
}

bool StartUp::solveWindow(const std::map<int, Pose>& known, const ImuNominal& guess, double gravity_sigma,
                          ImuNominal* x_end, Mat17* P_end, double* cost_out) const {
  const WindowIntegrator integ{imu_, gravity_, 1.0 / std::max(imu_rate_hz_, 1.0)};
  // the observations: every usable, unique detection of a known tag in the window
  struct Obs {
    size_t frame;
    const TagDetection* det;
  };
  std::vector<Obs> obs;
  std::vector<int> frames_with_obs;
  for (size_t k = 0; k < frames_.size(); ++k) {
    std::map<int, int> count;
    for (const auto& d : frames_[k].dets) ++count[d.id];
    bool any = false;
    for (const auto& d : frames_[k].dets) {
      if (count[d.id] == 1 && known.count(d.id) && usable_(d)) {
        obs.push_back({k, &d});
        any = true;
      }
    }
    if (any) frames_with_obs.push_back(static_cast<int>(k));
  }
  if (frames_with_obs.size() < 3) return false;
  const int n_corner = 8 * static_cast<int>(obs.size());
  const int n_res = n_corner + 3 + 3 + 3 + 2;  // corners, priors on velocity, biases, gravity direction
  const double sv = opt_.sigma_velocity, sa = opt_.sigma_accel_bias, sg = opt_.sigma_gyro_bias;

  // whitened residuals of a start state x0 at the time the window's first frame was taken (its stamp plus
  // frame_shift_ns_)
  const int64_t t_first = frames_.front().t_ns + frame_shift_ns_;
  auto residuals = [&](const ImuNominal& x0) {
    Eigen::VectorXd r(n_res);
    ImuNominal x = x0;
    int64_t t = t_first;
    size_t frame = 0;
    int row = 0;
    for (const Obs& o : obs) {
      if (o.frame != frame || row == 0) {
        const int64_t taken = frames_[o.frame].t_ns + frame_shift_ns_;
        x = integ.run(x, t, taken);
        t = taken;
        frame = o.frame;
      }
      Vec8 z;
      if (predictCorners(cam_, x.T_ref_imu, T_imu_cam_, known.at(o.det->id), size_of_(o.det->id), &z)) {
        const double sigma = sigmaPx(*o.det);
        for (int i = 0; i < 4; ++i) r.segment<2>(row + 2 * i) = (o.det->corners_px[i] - z.segment<2>(2 * i)) / sigma;
      } else {
        r.segment<8>(row).setConstant(1e3);  // behind the camera
      }
      row += 8;
    }
    r.segment<3>(row) = x0.v / sv;
    r.segment<3>(row + 3) = x0.ba / sa;
    r.segment<3>(row + 6) = x0.bg / sg;
    r.segment<2>(row + 9) = boxminus(x0, guess).segment<2>(15) / gravity_sigma;
    return r;
  };

  // Levenberg-Marquardt on the 17-dim tangent of x0, numerical (central) Jacobians
  ImuNominal x0 = guess;
  Eigen::VectorXd r = residuals(x0);
  double cost = r.squaredNorm();
  double lambda = 1e-4;
  Eigen::MatrixXd J(n_res, kImuDim);
  Eigen::Matrix<double, kImuDim, kImuDim> H;
  auto jacobian = [&](const ImuNominal& x) {
    const double eps = 1e-6;
    for (int j = 0; j < kImuDim; ++j) {
      Vec17 d = Vec17::Zero();
      d(j) = eps;
      J.col(j) = (residuals(boxplus(x, d)) - residuals(boxplus(x, -d))) / (2 * eps);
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
    const ImuNominal x1 = boxplus(x0, step);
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
  const Mat17 P0 = llt.solve(Mat17::Identity());

  // carry the solution and its covariance to the last frame: P_end = F P0 F^T, F numerical. The batch takes the
  // window's IMU as exact: adding its process noise on top (F P0 F^T + Q) made the start underconfident (pose
  // ANEES 3.5 for d = 6 over 20 seeds, StartupWindow test), since the last frames of the window pin the end state
  // directly; without it 5.0 (pose) and 3.1 (velocity, d = 3)
  const int64_t t0 = t_first, t1 = frames_.back().t_ns;  // the end state at the last frame's stamp
  *x_end = integ.run(x0, t0, t1);
  Mat17 F;
  for (int j = 0; j < kImuDim; ++j) {
    const double eps = 1e-6;
    Vec17 d = Vec17::Zero();
    d(j) = eps;
    F.col(j) = (boxminus(integ.run(boxplus(x0, d), t0, t1), *x_end) -
                boxminus(integ.run(boxplus(x0, -d), t0, t1), *x_end)) /
               (2 * eps);
  }
  *P_end = F * P0 * F.transpose();
  return P_end->allFinite();
}

}  // namespace tagvio::ekf
