// TagEkf: state bookkeeping, start-up, propagation, tag initialisation and updates. Maths in filter_math.cpp.
#include "tagvio/filter.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>

#include <Eigen/Cholesky>
#include <Eigen/QR>

#include "tagvio/errors.hpp"
#include "tagvio/pnp.hpp"

namespace tagvio {

using ekf::kImuDim;

namespace {

using ekf::kPnpDecisionChi2;

// after init_anchor_max_wait_s, an anchor view is accepted if its PnP attitude sigma is at most this many times
// the best seen so far (doubled after every further init_anchor_max_wait_s)
constexpr double kAnchorWaitFactor = 1.5;

// remove rows and columns [o, o + k) of a square matrix
Eigen::MatrixXd removeBlock(const Eigen::MatrixXd& P, int o, int k) {
  const int n = static_cast<int>(P.rows());
  const int e = n - o - k;
  Eigen::MatrixXd Q(n - k, n - k);
  Q.topLeftCorner(o, o) = P.topLeftCorner(o, o);
  Q.topRightCorner(o, e) = P.topRightCorner(o, e);
  Q.bottomLeftCorner(e, o) = P.bottomLeftCorner(e, o);
  Q.bottomRightCorner(e, e) = P.bottomRightCorner(e, e);
  return Q;
}

// P with k zero rows and columns inserted before row / column o
Eigen::MatrixXd insertBlock(const Eigen::MatrixXd& P, int o, int k) {
  const int n = static_cast<int>(P.rows());
  const int e = n - o;
  Eigen::MatrixXd Q = Eigen::MatrixXd::Zero(n + k, n + k);
  Q.topLeftCorner(o, o) = P.topLeftCorner(o, o);
  Q.topRightCorner(o, e) = P.topRightCorner(o, e);
  Q.bottomLeftCorner(e, o) = P.bottomLeftCorner(e, o);
  Q.bottomRightCorner(e, e) = P.bottomRightCorner(e, e);
  return Q;
}

}  // namespace

TagEkf::TagEkf(const Calibration& calib, const FilterConfig& config) : calib_(calib), cfg_(config) {
  cfg_.validate();
  noise_ = calib.imu;
  noise_.gyro_noise *= cfg_.imu_noise_scale;
  noise_.gyro_walk *= cfg_.imu_noise_scale;
  noise_.accel_noise *= cfg_.imu_noise_scale;
  noise_.accel_walk *= cfg_.imu_noise_scale;
  T_imu_cam_ = calib.T_imu_cam;
  if (cfg_.reference_tag_id >= 0) ref_id_ = cfg_.reference_tag_id;
}

void TagEkf::loadMap(const TagMap& map, MapPriorMode mode) {
  if (initialised_) throw ConfigError("TagEkf::loadMap must be called before the first frame");
  have_map_ = true;
  ref_id_ = map.reference_tag;
  for (const auto& t : map.tags) {
    fixed_sizes_[t.id] = t.size;
    if (mode == MapPriorMode::Fixed || t.id == map.reference_tag) {
      fixed_tags_[t.id] = t.T_ref_tag;
    } else {
      pending_priors_.push_back(t);
    }
  }
}

double TagEkf::sizeOf(int id) const {
  auto it = fixed_sizes_.find(id);
  return it != fixed_sizes_.end() ? it->second : cfg_.tagSize(id);
}

bool TagEkf::cornersUsable(const TagDetection& det) const {
  for (const auto& c : det.corners_px) {
    if (!std::isfinite(c.x()) || !std::isfinite(c.y()) || !calib_.camera.inImage(c, cfg_.image_margin_px)) return false;
  }
  return true;
}

int TagEkf::tagOffset(int id) const {
  auto it = std::find(slots_.begin(), slots_.end(), id);
  return it == slots_.end() ? -1 : kImuDim + 6 * static_cast<int>(it - slots_.begin());
}

// ---------------------------------------------------------------------------------------------------------------
// propagation

void TagEkf::propagateTo(int64_t t_end, const Vec3& gyro, const Vec3& accel) {
  // constant rate and specific force over [t_ns_, t_end], in steps of at most one nominal IMU period
  const double max_dt = 1.0 / std::max(noise_.rate_hz, 1.0);
  double total = static_cast<double>(t_end - t_ns_) * 1e-9;
  if (!(total > 0.0)) return;
  const int steps = std::max(1, static_cast<int>(std::ceil(total / max_dt - 1e-9)));
  const double dt = total / steps;
  for (int k = 0; k < steps; ++k) {
    ekf::Mat17 Qd;
    const ekf::Mat17 Phi = ekf::propagationJacobian(x_, gyro, accel, dt, calib_.gravity, noise_, &Qd);
    x_ = ekf::propagateMean(x_, gyro, accel, dt, calib_.gravity);
    Phi_acc_ = Phi * Phi_acc_;
    Q_acc_ = Phi * Q_acc_ * Phi.transpose() + Qd;
  }
  t_ns_ = t_end;
}

void TagEkf::flushCovariance() {
  if (P_.rows() == 0) return;
  const int n = stateDim();
  const int r = n - kImuDim;
  if (cfg_.observability_constraint) {
    // OC-EKF: the updates of the last frame were linearised at x_lin_, this frame's are at x_. The exact system
    // carries a rotation phi of the whole estimate about the reference (ekf::rotationNullspace) from the one to
    // the other; the transition computed along the corrected mean does not, and the filter would gain
    // information along phi from the change of linearisation point. Fix the attitude columns of Phi so that
    // Phi N(x_lin) = N(x) holds exactly (N's attitude rows are R^T, so the columns are solved for; the attitude
    // row becomes R^T R_lin, the first-estimate transition; Hesch et al. 2014, restricted to the IMU block).
    if (x_lin_) {
      const Eigen::Matrix<double, kImuDim, 3> N0 = ekf::rotationNullspace(*x_lin_, calib_.gravity);
      const Eigen::Matrix<double, kImuDim, 3> N1 = ekf::rotationNullspace(x_, calib_.gravity);
      Eigen::Matrix<double, kImuDim, 3> rest = N1;
      for (int c = 0; c < kImuDim; ++c)
        if (c < 3 || c >= 6) rest -= Phi_acc_.col(c) * N0.row(c);
      Phi_acc_.middleCols<3>(3) = rest * x_lin_->T_ref_imu.R();
    }
    x_lin_ = x_;
  }
  P_.topLeftCorner<kImuDim, kImuDim>() = Phi_acc_ * P_.topLeftCorner<kImuDim, kImuDim>() * Phi_acc_.transpose() + Q_acc_;
  if (r > 0) {
    P_.topRightCorner(kImuDim, r) = Phi_acc_ * P_.topRightCorner(kImuDim, r);
    P_.bottomLeftCorner(r, kImuDim) = P_.topRightCorner(kImuDim, r).transpose();
  }
  P_ = 0.5 * (P_ + P_.transpose()).eval();
  Phi_acc_.setIdentity();
  Q_acc_.setZero();
}

void TagEkf::addImu(const ImuSample& s) {
  ++counters_.imu_samples;
  if (!initialised_) {
    // short window for the start-up gravity estimate
    imu_buffer_.push_back(s);
    const int64_t keep = static_cast<int64_t>((2.0 * cfg_.gravity_window_s + 3.0 * cfg_.startup_window_s) * 1e9);
    auto first = std::find_if(imu_buffer_.begin(), imu_buffer_.end(),
                              [&](const ImuSample& b) { return b.t_ns >= s.t_ns - keep; });
    imu_buffer_.erase(imu_buffer_.begin(), first);
    last_imu_ = s;
    return;
  }
  if (last_imu_ && s.t_ns > t_ns_) {
    // midpoint of the part of [last, s] after the mean's time
    const int64_t t0 = std::max(t_ns_, last_imu_->t_ns);
    const ImuSample mid = ekf::interpolateImu(*last_imu_, s, t0 + (s.t_ns - t0) / 2);
    propagateTo(s.t_ns, mid.gyro, mid.accel);
  }
  last_imu_ = s;
  last_rate_ = s.gyro - x_.bg;
}

// ---------------------------------------------------------------------------------------------------------------
// covariance outputs

ekf::Mat17 TagEkf::imuCovariance() const {
  if (P_.rows() == 0) return ekf::Mat17::Zero();
  return Phi_acc_ * P_.topLeftCorner<kImuDim, kImuDim>() * Phi_acc_.transpose() + Q_acc_;
}
Mat6 TagEkf::poseCovariance() const { return imuCovariance().topLeftCorner<6, 6>(); }
Mat3 TagEkf::velocityCovariance() const { return imuCovariance().block<3, 3>(6, 6); }

std::optional<Mat6> TagEkf::tagCovariance(int id) const {
  const int o = tagOffset(id);
  if (o < 0) return std::nullopt;
  return Mat6(P_.block<6, 6>(o, o));
}

std::optional<Pose> TagEkf::tagPose(int id) const {
  if (auto it = tags_.find(id); it != tags_.end()) return it->second;
  if (auto it = fixed_tags_.find(id); it != fixed_tags_.end()) return it->second;
  return std::nullopt;
}

FilterState TagEkf::makeState() const {
  FilterState s;
  s.t_ns = t_ns_;
  s.T_ref_imu = x_.T_ref_imu;
  s.v_ref = x_.v;
  s.body_rate = last_rate_;
  s.accel_bias = x_.ba;
  s.gyro_bias = x_.bg;
  s.g_ref = ekf::gravityRef(x_.R_g, calib_.gravity);
  s.T_imu_cam = T_imu_cam_;
  return s;
}
FilterState TagEkf::state() const { return makeState(); }

TagMap TagEkf::map() const {
  TagMap m;
  m.reference_tag = ref_id_;
  for (const auto& [id, T] : fixed_tags_) {
    TagMapEntry e;
    e.id = id;
    e.size = sizeOf(id);
    e.T_ref_tag = T;
    if (auto it = info_.find(id); it != info_.end()) e.times_seen = it->second.times_seen;
    m.tags.push_back(e);
  }
  for (int id : slots_) {
    TagMapEntry e;
    e.id = id;
    e.size = sizeOf(id);
    e.T_ref_tag = tags_.at(id);
    e.covariance = *tagCovariance(id);
    e.times_seen = info_.count(id) ? info_.at(id).times_seen : 0;
    m.tags.push_back(e);
  }
  std::sort(m.tags.begin(), m.tags.end(), [](const TagMapEntry& a, const TagMapEntry& b) { return a.id < b.id; });
  return m;
}

// ---------------------------------------------------------------------------------------------------------------
// state slots

void TagEkf::insertTagBlock(int id, const Pose& T, const Eigen::MatrixXd& C, const Mat6& P_tt) {
  // C: 6 x n cross-covariance of the new tag with the current state; the slot goes before the extrinsics
  const int o = extrOffset();
  const int e = stateDim() - o;
  Eigen::MatrixXd Q = insertBlock(P_, o, 6);
  Q.block(o, 0, 6, o) = C.leftCols(o);
  Q.block(0, o, o, 6) = C.leftCols(o).transpose();
  Q.block(o, o + 6, 6, e) = C.rightCols(e);
  Q.block(o + 6, o, e, 6) = C.rightCols(e).transpose();
  Q.block<6, 6>(o, o) = 0.5 * (P_tt + P_tt.transpose());
  P_ = std::move(Q);
  slots_.push_back(id);
  tags_[id] = T;
  info_[id].consecutive_rejections = 0;
}

bool TagEkf::removeTag(int id) {
  const int o = tagOffset(id);
  if (o < 0) return false;
  P_ = removeBlock(P_, o, 6);
  slots_.erase(std::find(slots_.begin(), slots_.end(), id));
  tags_.erase(id);
  return true;
}

void TagEkf::setTagPrior(int id, const Pose& T_ref_tag, const Mat6& covariance) {
  if (!initialised_) throw ConfigError("TagEkf::setTagPrior needs an initialised filter");
  if (fixed_tags_.count(id)) throw ConfigError("TagEkf::setTagPrior: tag " + std::to_string(id) + " is fixed");
  flushCovariance();
  removeTag(id);
  insertTagBlock(id, T_ref_tag, Eigen::MatrixXd::Zero(6, stateDim()), covariance);
}

int TagEkf::cornerOffsetIndex(int id) const {
  auto it = std::find(offset_slots_.begin(), offset_slots_.end(), id);
  if (it == offset_slots_.end()) return -1;
  return extrOffset() + (cfg_.estimate_extrinsics ? 6 : 0) + (common_on_ ? 3 : 0) +
         offsetDim() * static_cast<int>(it - offset_slots_.begin());
}

double TagEkf::offsetSigma(int j) const {
  if (cfg_.corner_offset_model != "modes") return cfg_.corner_offset_sigma_px;
  return j >= 3 ? cfg_.corner_offset_rotation_sigma_px : cfg_.shiftScaleOffsetSigma(j);
}

double TagEkf::offsetTime(int j) const {
  if (cfg_.corner_offset_model != "modes") return cfg_.corner_offset_time_s;
  return j >= 3 ? cfg_.corner_offset_rotation_time_s : cfg_.shiftScaleOffsetTime(j);
}

double TagEkf::singleViewSigma() const {
  const double s2 = cfg_.sigma_px * cfg_.sigma_px;
  const double ss = cfg_.sigma_shift_scale_px > 0.0 ? cfg_.sigma_shift_scale_px : cfg_.sigma_px;
  const double sr = cfg_.sigma_rotation_px > 0.0 ? cfg_.sigma_rotation_px : cfg_.sigma_px;
  double total = 3.0 * ss * ss + 3.0 * sr * sr + 2.0 * s2;  // white, summed over the 8 orthonormal directions
  if (cfg_.corner_offset_sigma_px > 0.0)
    for (int j = 0; j < offsetDim(); ++j) total += offsetSigma(j) * offsetSigma(j);
  return std::sqrt(total / 8.0);
}

bool TagEkf::usesModeBasis() const {
  return (cfg_.corner_offset_sigma_px > 0.0 && offsetDim() != 8) || cfg_.sigma_shift_scale_px > 0.0 ||
         cfg_.sigma_rotation_px > 0.0;
}

Eigen::MatrixXd TagEkf::cornerCovariance(const Eigen::Matrix<double, 8, 6>& Q) const {
  const double s2 = cfg_.sigma_px * cfg_.sigma_px;
  Eigen::MatrixXd R = Eigen::MatrixXd::Identity(8, 8) * s2;
  if (cfg_.sigma_shift_scale_px > 0.0 || cfg_.sigma_rotation_px > 0.0) {
    const double ss = cfg_.sigma_shift_scale_px > 0.0 ? cfg_.sigma_shift_scale_px : cfg_.sigma_px;
    const double sr = cfg_.sigma_rotation_px > 0.0 ? cfg_.sigma_rotation_px : cfg_.sigma_px;
    R += (ss * ss - s2) * Q.leftCols<3>() * Q.leftCols<3>().transpose();
    R += (sr * sr - s2) * Q.rightCols<3>() * Q.rightCols<3>().transpose();
  }
  return R;
}

Eigen::MatrixXd TagEkf::offsetBasis(const Eigen::Matrix<double, 8, 6>& Q) const {
  if (offsetDim() == 8) return Eigen::MatrixXd::Identity(8, 8);
  return Q.leftCols(offsetDim());
}

void TagEkf::addCornerOffsets(int id) {
  // the common block first, with the first tag's offsets: zero mean, stationary covariance
  if (!common_on_ && cfg_.commonOffsets()) {
    const int g = extrOffset() + (cfg_.estimate_extrinsics ? 6 : 0);
    P_ = insertBlock(P_, g, 3);
    for (int j = 0; j < 3; ++j) P_(g + j, g + j) = cfg_.commonSigma(j) * cfg_.commonSigma(j);
    common_on_ = true;
    common_.setZero();
  }
  // a new Gauss-Markov block after the other offsets (before the clones): zero mean, stationary covariance,
  // uncorrelated
  const int p = stateDim() - 6 * static_cast<int>(clones_.size());
  const int k = offsetDim();
  P_ = insertBlock(P_, p, k);
  for (int j = 0; j < k; ++j) P_(p + j, p + j) = offsetSigma(j) * offsetSigma(j);
  offset_slots_.push_back(id);
  offsets_[id] = Eigen::VectorXd::Zero(k);
}

void TagEkf::decayCornerOffsets(int64_t t_ns) {
  // c <- phi c, phi = exp(-dt / T); covariance: rows and columns of c scaled by phi, plus (1 - phi^2) sigma_c^2 I
  if (t_offsets_ns_ < 0 || offset_slots_.empty()) {
    t_offsets_ns_ = t_ns;
    return;
  }
  const double dt = static_cast<double>(t_ns - t_offsets_ns_) * 1e-9;
  t_offsets_ns_ = t_ns;
  if (!(dt > 0.0)) return;
  const int k = offsetDim();
  Eigen::VectorXd phi(k), q(k);
  for (int j = 0; j < k; ++j) {
    phi(j) = std::exp(-dt / offsetTime(j));
    q(j) = (1.0 - phi(j) * phi(j)) * offsetSigma(j) * offsetSigma(j);
  }
  if (common_on_) {
    const int g = commonOffsetIndex();
    for (int j = 0; j < 3; ++j) {
      const double pg = std::exp(-dt / cfg_.commonTime(j));
      common_[j] *= pg;
      P_.row(g + j) *= pg;
      P_.col(g + j) *= pg;
      P_(g + j, g + j) += (1.0 - pg * pg) * cfg_.commonSigma(j) * cfg_.commonSigma(j);
    }
  }
  for (int id : offset_slots_) {
    const int o = cornerOffsetIndex(id);
    offsets_[id] = offsets_[id].cwiseProduct(phi);
    for (int j = 0; j < k; ++j) {
      P_.row(o + j) *= phi(j);
      P_.col(o + j) *= phi(j);
      P_(o + j, o + j) += q(j);
    }
  }
}

void TagEkf::applyCorrection(const Eigen::VectorXd& dx) {
  x_ = ekf::boxplus(x_, dx.head<kImuDim>());
  for (size_t k = 0; k < slots_.size(); ++k) {
    Pose& T = tags_[slots_[k]];
    T = boxplus(T, Vec6(dx.segment<6>(kImuDim + 6 * static_cast<int>(k))));
  }
  if (cfg_.estimate_extrinsics) T_imu_cam_ = boxplus(T_imu_cam_, Vec6(dx.segment<6>(extrOffset())));
  if (common_on_) common_ += dx.segment<3>(commonOffsetIndex());
  for (int id : offset_slots_) offsets_[id] += dx.segment(cornerOffsetIndex(id), offsetDim());
  const int c0 = stateDim() - 6 * static_cast<int>(clones_.size());
  for (size_t k = 0; k < clones_.size(); ++k) {
    clones_[k].T_ref_imu = boxplus(clones_[k].T_ref_imu, Vec6(dx.segment<6>(c0 + 6 * static_cast<int>(k))));
  }
}

int TagEkf::cloneIndex(int64_t t_ns) const {
  for (size_t k = 0; k < clones_.size(); ++k) {
    if (clones_[k].t_ns == t_ns) return stateDim() - 6 * static_cast<int>(clones_.size() - k);
  }
  return -1;
}

void TagEkf::addClone() {
  // the clone equals the current IMU pose: its rows are the pose rows, at the end of the state
  const int n = stateDim();
  Eigen::MatrixXd Q = insertBlock(P_, n, 6);
  Q.bottomLeftCorner(6, n) = P_.topRows<6>();
  Q.topRightCorner(n, 6) = P_.leftCols<6>();
  Q.bottomRightCorner<6, 6>() = P_.topLeftCorner<6, 6>();
  P_ = std::move(Q);
  clones_.push_back({t_ns_, x_.T_ref_imu});
}

void TagEkf::dropOldViews(std::vector<TagView>& views) const {
  const int64_t window_ns = static_cast<int64_t>(cfg_.init_tag_window_s * 1e9);
  views.erase(std::remove_if(views.begin(), views.end(), [&](const TagView& v) { return t_ns_ - v.t_ns > window_ns; }),
              views.end());
}

void TagEkf::pruneClones() {
  std::set<int64_t> used;
  for (auto it = tag_views_.begin(); it != tag_views_.end();) {
    auto& views = it->second;
    dropOldViews(views);
    for (const TagView& v : views) used.insert(v.t_ns);
    it = views.empty() ? tag_views_.erase(it) : std::next(it);
  }
  for (size_t k = clones_.size(); k-- > 0;) {
    if (used.count(clones_[k].t_ns)) continue;
    P_ = removeBlock(P_, stateDim() - 6 * static_cast<int>(clones_.size() - k), 6);
    clones_.erase(clones_.begin() + static_cast<long>(k));
  }
}

// ---------------------------------------------------------------------------------------------------------------
// tags from PnP

bool TagEkf::pnpPose(const TagDetection& det, Pose* T_cam_tag, Mat6* cov, bool unambiguous_only) const {
  if (!cornersUsable(det)) return false;
  const auto sols = solveTagPnp(det.corners_px, sizeOf(det.id), calib_.camera, singleViewSigma());
  if (sols.empty()) return false;
  if (unambiguous_only && sols.size() > 1) {
    // the other IPPE solution must be less likely by a factor 1000: its chi-square (sum of squared residuals
    // = 4 rms^2, rms over the 4 corners of |r_i|) exceeds the better one's by chi2_2(0.999) = 13.82
    const double d2 = sols[1].reprojection_rms_px * sols[1].reprojection_rms_px -
                      sols[0].reprojection_rms_px * sols[0].reprojection_rms_px;
    if (4.0 * std::abs(d2) / (singleViewSigma() * singleViewSigma()) < kPnpDecisionChi2) return false;
  }
  size_t best = 0;
  if (sols.size() > 1 && std::abs(sols[1].reprojection_rms_px - sols[0].reprojection_rms_px) < cfg_.pnp_ambiguity_px) {
    // ambiguous: take the solution whose face normal points more towards the camera
    auto facing = [](const PnpSolution& s) {
      return -s.T_cam_tag.R().col(2).dot(s.T_cam_tag.p.normalized());
    };
    if (facing(sols[1]) > facing(sols[0])) best = 1;
  }
  *T_cam_tag = sols[best].T_cam_tag;
  *cov = sols[best].covariance;
  return true;
}

bool TagEkf::initTag(const TagDetection& det, bool count_new) {
  Pose C;
  Mat6 Sigma;
  if (!pnpPose(det, &C, &Sigma)) return false;
  return initTagFrom(det, C, Sigma, count_new);
}

void TagEkf::addViewOffsets(int id, const Pose& C, const Mat6& Sigma, const Mat6& J_C, int row) {
  // the view's corners hold this frame's offsets, so its PnP error is -G (B c + n) (G = (J^T J)^-1 J^T, J the
  // corners' Jacobian w.r.t. T_cam_tag): the state block made from it enters correlated with the tag's new offset
  // states, or the next views (same offsets, decayed by phi) would read as independent confirmations of it
  ekf::Vec8 z;
  ekf::Mat8x6 J;
  if (!ekf::predictCorners(calib_.camera, Pose(), Pose(), C, sizeOf(id), &z, nullptr, &J)) return;
  addCornerOffsets(id);
  const int o = cornerOffsetIndex(id), k = offsetDim();
  const Eigen::Matrix<double, 6, 8> G = (J.transpose() * J).ldlt().solve(J.transpose());
  const Eigen::Matrix<double, 8, 6> Q =
      usesModeBasis() ? ekf::cornerModeBasis(z, J) : Eigen::Matrix<double, 8, 6>::Zero().eval();
  const Eigen::MatrixXd B = offsetBasis(Q);
  const Eigen::MatrixXd Pc = P_.block(o, o, k, k);
  // the view's share of the block from the same model, G (R_white + B Pc B^T) G^T, instead of the PnP's isotropic
  // sigma (the joint covariance is then positive definite by construction)
  const Mat6 Sigma_joint = G * (cornerCovariance(Q) + B * Pc * B.transpose()) * G.transpose();
  P_.block<6, 6>(row, row) += J_C * (Sigma_joint - Sigma) * J_C.transpose();
  const Eigen::MatrixXd C_xc = -J_C * G * B * Pc;
  P_.block(row, o, 6, k) = C_xc;
  P_.block(o, row, k, 6) = C_xc.transpose();
}

bool TagEkf::initTagFrom(const TagDetection& det, const Pose& C, const Mat6& Sigma, bool count_new) {
  // T_ref_tag = (T_ref_imu * T_imu_cam) * T_cam_tag and its Jacobians
  Mat6 J_X1, J_E1, J_XE, J_C;
  const Pose XE = ekf::compose(x_.T_ref_imu, T_imu_cam_, &J_X1, &J_E1);
  const Pose T = ekf::compose(XE, C, &J_XE, &J_C);
  const Mat6 J_X = J_XE * J_X1;
  const Mat6 J_E = J_XE * J_E1;
  // augmentation: P_tx = Jx P, P_tt = Jx P Jx^T + J_C Sigma J_C^T
  Eigen::MatrixXd Cx = J_X * P_.topRows<6>();
  if (cfg_.estimate_extrinsics) Cx += J_E * P_.middleRows(extrOffset(), 6);
  // the view's corners also hold the common offsets g: its PnP error has a part -G Qs g (G as in addViewOffsets),
  // so the new block depends on g like on the pose
  Eigen::Matrix<double, 6, 3> J_g = Eigen::Matrix<double, 6, 3>::Zero();
  const int og = commonOffsetIndex();
  if (og >= 0) {
    ekf::Vec8 z;
    ekf::Mat8x6 J;
    if (ekf::predictCorners(calib_.camera, Pose(), Pose(), C, sizeOf(det.id), &z, nullptr, &J)) {
      const Eigen::Matrix<double, 6, 8> G = (J.transpose() * J).ldlt().solve(J.transpose());
      J_g = -J_C * G * ekf::cornerModeBasis(z, J).leftCols<3>();
      Cx += J_g * P_.middleRows(og, 3);
    }
  }
  Mat6 P_tt = J_C * Sigma * J_C.transpose();
  P_tt += Cx.leftCols<6>() * J_X.transpose();
  if (cfg_.estimate_extrinsics) P_tt += Cx.middleCols(extrOffset(), 6) * J_E.transpose();
  if (og >= 0) P_tt += Cx.middleCols(og, 3) * J_g.transpose();
  insertTagBlock(det.id, T, Cx, P_tt);
  if (cfg_.corner_offset_sigma_px > 0.0 && cornerOffsetIndex(det.id) < 0)
    addViewOffsets(det.id, C, Sigma, J_C, tagOffset(det.id));
  pending_tags_.erase(det.id);
  tag_views_.erase(det.id);
  tag_view_seeds_.erase(det.id);
  if (count_new) ++counters_.tags_initialised;
  return true;
}

bool TagEkf::observeNewTag(const TagDetection& det) {
  if (!cornersUsable(det)) return false;
  const auto sols = solveTagPnp(det.corners_px, sizeOf(det.id), calib_.camera, singleViewSigma());
  if (sols.empty()) return false;
  // a tag whose single-view attitude is poorly determined (far, small, face-on) waits for a better view
  // (its PnP is far from Gaussian there, and a linearised prior that wrong made the whole state overconfident)
  if (std::sqrt(sols[0].covariance.bottomRightCorner<3, 3>().trace() / 3.0) > cfg_.init_tag_max_rot_sigma) {
    return cfg_.init_tag_window_s > 0.0 && initTagMultiView(det, sols);
  }
  const double s2 = singleViewSigma() * singleViewSigma();
  // chi-square of a solution's own fit: 4 corners, sum of squared residuals = 4 rms^2
  auto fitCost = [&](const PnpSolution& s) { return 4.0 * s.reprojection_rms_px * s.reprojection_rms_px / s2; };
  // this view alone tells the two IPPE solutions apart (likelihood ratio > 1000): initialise now
  if (sols.size() == 1 || fitCost(sols[1]) - fitCost(sols[0]) > kPnpDecisionChi2) {
    return initTagFrom(det, sols[0].T_cam_tag, sols[0].covariance, true);
  }
  // tag pose hypotheses of this view, T_ref_tag = T_ref_imu * T_imu_cam * T_cam_tag, with the covariance of that
  // chain (IMU pose and, if estimated, extrinsics; cross terms with the state are not needed for the test)
  Mat6 J_X1, J_E1;
  const Pose XE = ekf::compose(x_.T_ref_imu, T_imu_cam_, &J_X1, &J_E1);
  const Mat6 P_xx = P_.topLeftCorner<6, 6>();
  Mat6 P_ee = Mat6::Zero();
  if (cfg_.estimate_extrinsics) P_ee = P_.block<6, 6>(extrOffset(), extrOffset());
  auto hypothesis = [&](const PnpSolution& s) {
    Mat6 J_XE, J_C;
    TagHypothesis h;
    h.T_ref_tag = ekf::compose(XE, s.T_cam_tag, &J_XE, &J_C);
    const Mat6 J_X = J_XE * J_X1, J_E = J_XE * J_E1;
    h.cov = J_X * P_xx * J_X.transpose() + J_E * P_ee * J_E.transpose() + J_C * s.covariance * J_C.transpose();
    h.cost = fitCost(s);
    return h;
  };
  auto it = pending_tags_.find(det.id);
  if (it == pending_tags_.end()) {
    pending_tags_[det.id] = {hypothesis(sols[0]), hypothesis(sols[1])};
    return false;
  }
  // score each stored hypothesis on this view: -2 log likelihood of the corners, S = H_x P_xx H_x^T +
  // H_t P_h H_t^T (+ extrinsics) + sigma_px^2 I (the hypothesis' correlation with the current pose is ignored,
  // which over-states S alike for both)
  std::vector<TagHypothesis>& hyps = it->second;
  bool any_plausible = false;
  for (TagHypothesis& h : hyps) {
    ekf::Vec8 z;
    ekf::Mat8x6 H_x, H_t, H_e;
    if (!ekf::predictCorners(calib_.camera, x_.T_ref_imu, T_imu_cam_, h.T_ref_tag, sizeOf(det.id), &z, &H_x, &H_t,
                             &H_e)) {
      h.cost += 1e6;
      continue;
    }
    ekf::Vec8 r;
    for (int i = 0; i < 4; ++i) r.segment<2>(2 * i) = det.corners_px[i] - z.segment<2>(2 * i);
    const Eigen::Matrix<double, 8, 8> S = H_x * P_xx * H_x.transpose() + H_t * h.cov * H_t.transpose() +
                                          H_e * P_ee * H_e.transpose() +
                                          s2 * Eigen::Matrix<double, 8, 8>::Identity();
    const Eigen::LLT<Eigen::Matrix<double, 8, 8>> llt(S);
    const double nis = r.dot(llt.solve(r));
    const double logdet = 2.0 * Eigen::Matrix<double, 8, 8>(llt.matrixL()).diagonal().array().log().sum();
    h.cost += nis + logdet;
    if (nis < cfg_.chi2_threshold) any_plausible = true;
  }
  // neither hypothesis explains this view (the pose moved on, e.g. after a relocalisation): start again here
  if (!any_plausible) {
    hyps = {hypothesis(sols[0]), hypothesis(sols[1])};
    return false;
  }
  if (std::abs(hyps[1].cost - hyps[0].cost) <= kPnpDecisionChi2) return false;
  // decided: initialise from this view's IPPE solution closest in rotation to the winning hypothesis
  const Pose& W = hyps[hyps[0].cost <= hyps[1].cost ? 0 : 1].T_ref_tag;
  size_t pick = 0;
  double best_angle = std::numeric_limits<double>::infinity();
  for (size_t j = 0; j < sols.size(); ++j) {
    const double angle = logQuat(W.q.inverse() * (XE * sols[j].T_cam_tag).q).norm();
    if (angle < best_angle) {
      best_angle = angle;
      pick = j;
    }
  }
  return initTagFrom(det, sols[pick].T_cam_tag, sols[pick].covariance, true);
}

bool TagEkf::initTagMultiView(const TagDetection& det, const std::vector<PnpSolution>& sols) {
  // keep this view (its frame's IMU pose cloned into the state), drop those older than the window
  if (cloneIndex(t_ns_) < 0) addClone();
  std::vector<TagView>& views = tag_views_[det.id];
  dropOldViews(views);
  views.push_back({t_ns_, det.corners_px});
  if (views.size() < 3) return false;
  const double size = sizeOf(det.id);
  const double s2 = singleViewSigma() * singleViewSigma();
  const int n = stateDim();
  auto clonePose = [&](const TagView& v) { return clones_[clones_.size() - (n - cloneIndex(v.t_ns)) / 6].T_ref_imu; };
  // basin search: Gauss-Newton of T_ref_tag over the views at the clones' means, each view's corners with
  // covariance sigma^2 I + H_x P_clone H_x^T (for the decision only; the initialisation below is exact)
  struct Fit {
    Pose T;
    double cost = std::numeric_limits<double>::infinity();
  };
  auto fit = [&](Pose T) {
    Fit f;
    for (int it = 0; it < 10; ++it) {
      Mat6 H = Mat6::Zero();
      Vec6 g = Vec6::Zero();
      double cost = 0.0;
      for (const TagView& v : views) {
        ekf::Vec8 z;
        ekf::Mat8x6 H_x, H_t;
        if (!ekf::predictCorners(calib_.camera, clonePose(v), T_imu_cam_, T, size, &z, &H_x, &H_t)) return Fit{};
        ekf::Vec8 r;
        for (int i = 0; i < 4; ++i) r.segment<2>(2 * i) = v.corners_px[i] - z.segment<2>(2 * i);
        const int c = cloneIndex(v.t_ns);
        const Eigen::Matrix<double, 8, 8> R =
            H_x * P_.block<6, 6>(c, c) * H_x.transpose() + s2 * Eigen::Matrix<double, 8, 8>::Identity();
        const Eigen::LLT<Eigen::Matrix<double, 8, 8>> lr(R);
        const ekf::Mat8x6 W = lr.solve(H_t);
        H += H_t.transpose() * W;
        g += W.transpose() * r;
        cost += r.dot(lr.solve(r));
      }
      f.T = T;
      f.cost = cost;
      const Vec6 step = H.ldlt().solve(g);
      if (!step.allFinite()) return Fit{};
      T = boxplus(T, step);
      if (step.norm() < 1e-9) break;
    }
    return f;
  };
  // seeds: this view's IPPE solutions and the basins of the previous fit (a view may return only one solution)
  const Pose XE = x_.T_ref_imu * T_imu_cam_;
  std::vector<Pose> seeds;
  for (const PnpSolution& s : sols) seeds.push_back(XE * s.T_cam_tag);
  for (const Pose& T : tag_view_seeds_[det.id]) seeds.push_back(T);
  std::vector<Fit> fits;
  for (const Pose& T0 : seeds) {
    Fit f = fit(T0);
    if (!std::isfinite(f.cost)) continue;
    // one entry per basin (attitudes within 2 deg are the same basin)
    bool same = false;
    for (Fit& g : fits) {
      if (logQuat(g.T.q.inverse() * f.T.q).norm() < 0.035) {
        if (f.cost < g.cost) g = f;
        same = true;
      }
    }
    if (!same) fits.push_back(f);
  }
  if (fits.empty()) return false;
  std::sort(fits.begin(), fits.end(), [](const Fit& a, const Fit& b) { return a.cost < b.cost; });
  tag_view_seeds_[det.id].clear();
  for (const Fit& f : fits) tag_view_seeds_[det.id].push_back(f.T);
  const Fit& best = fits.front();
  const int m = 8 * static_cast<int>(views.size());
  // plausible (RMS whitened residual below 3) and unambiguous (likelihood ratio of the two basins > 1000)
  if (best.cost > 9.0 * m) return false;
  if (fits.size() > 1 && fits[1].cost - best.cost <= kPnpDecisionChi2) return false;

  // delayed initialisation against the clones: r = H_x e_x + H_t e_T + n stacked over the views; with
  // H_t = Q1 R1 (QR), the Q1 rows give e_T = -R1^-1 Q1^T (H_x e_x + n): P_tt = A P A^T + sigma^2 (R1^T R1)^-1,
  // P_tx = -A P, A = R1^-1 Q1^T H_x (the Q2 rows, information on the clones alone, are not used)
  Eigen::MatrixXd Hx = Eigen::MatrixXd::Zero(m, n);
  Eigen::MatrixXd Ht(m, 6);
  Eigen::VectorXd r(m);
  for (size_t k = 0; k < views.size(); ++k) {
    const TagView& v = views[k];
    ekf::Vec8 z;
    ekf::Mat8x6 H_x, H_t, H_e;
    if (!ekf::predictCorners(calib_.camera, clonePose(v), T_imu_cam_, best.T, size, &z, &H_x, &H_t, &H_e)) return false;
    const int row = 8 * static_cast<int>(k);
    Hx.block<8, 6>(row, cloneIndex(v.t_ns)) = H_x;
    if (cfg_.estimate_extrinsics) Hx.block<8, 6>(row, extrOffset()) = H_e;
    Ht.middleRows<8>(row) = H_t;
    for (int i = 0; i < 4; ++i) r.segment<2>(row + 2 * i) = v.corners_px[i] - z.segment<2>(2 * i);
  }
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(Ht);
  const Eigen::MatrixXd Q1 = qr.householderQ() * Eigen::MatrixXd::Identity(m, 6);
  const Mat6 R1 = qr.matrixQR().topLeftCorner<6, 6>().triangularView<Eigen::Upper>();
  if (!(R1.diagonal().cwiseAbs().minCoeff() > 1e-12)) return false;
  const auto R1u = R1.triangularView<Eigen::Upper>();
  const Eigen::MatrixXd A = R1u.solve(Eigen::MatrixXd(Q1.transpose() * Hx));
  // the white-noise least-squares optimum at the clones' means (one Gauss-Newton step from the basin's fit)
  const Vec6 dT = R1u.solve(Vec6(Q1.transpose() * r));
  const Pose T = boxplus(best.T, dT);
  const Mat6 R1inv = R1u.solve(Mat6::Identity());
  const Eigen::MatrixXd AP = A * P_;
  Mat6 P_tt = AP * A.transpose() + s2 * R1inv * R1inv.transpose();
  P_tt = 0.5 * (P_tt + P_tt.transpose()).eval();
  if (std::sqrt(P_tt.bottomRightCorner<3, 3>().trace() / 3.0) > cfg_.init_tag_max_rot_sigma) return false;
  insertTagBlock(det.id, T, -AP, P_tt);
  pending_tags_.erase(det.id);
  tag_views_.erase(det.id);
  tag_view_seeds_.erase(det.id);
  ++counters_.tags_initialised;
  return true;
}

// ---------------------------------------------------------------------------------------------------------------
// start-up

double TagEkf::anchorLimit(int64_t t_ns) const {
  // after the wait: a view at most kAnchorWaitFactor times as uncertain as the best one seen so far, the factor
  // doubling with every further wait period (so the filter does start, from as good a view as the data offers)
  const double wait = cfg_.init_anchor_max_wait_s;
  if (wait > 0.0 && first_anchor_view_ns_ >= 0) {
    const double waited = static_cast<double>(t_ns - first_anchor_view_ns_) * 1e-9;
    if (waited >= wait) {
      const double periods = std::floor(waited / wait) - 1.0;
      return std::max(cfg_.init_anchor_max_rot_sigma,
                      kAnchorWaitFactor * std::pow(2.0, std::min(periods, 30.0)) * counters_.best_anchor_rot_sigma);
    }
  }
  return cfg_.init_anchor_max_rot_sigma;
}

const TagDetection* TagEkf::chooseAnchor(int64_t t_ns, const std::vector<TagDetection>& dets, double max_rot_sigma,
                                         Pose* C, Mat6* Sigma) {
  // the anchor: a tag of the loaded map, else the configured reference tag, else the first tag seen
  const TagDetection* anchor = nullptr;
  const int64_t counted_ns = last_anchor_count_ns_;
  for (const auto& d : dets) {
    bool eligible;
    if (have_map_) {
      eligible = fixed_tags_.count(d.id) ||
                 std::any_of(pending_priors_.begin(), pending_priors_.end(), [&](const TagMapEntry& e) { return e.id == d.id; });
    } else {
      eligible = ref_id_ < 0 || d.id == ref_id_;
    }
    // the anchor defines ref: a small or distant tag whose two IPPE solutions both fit would flip the whole
    // frame, so wait for a view that tells them apart; of those, the best-determined attitude, and only below
    // max_rot_sigma (a poor first attitude is linearised badly into every tag initialised from it)
    Pose Cd;
    Mat6 Sd;
    if (eligible && pnpPose(d, &Cd, &Sd, true)) {
      const double rot_sigma = std::sqrt(Sd.bottomRightCorner<3, 3>().trace() / 3.0);
      if (!initialised_ && t_ns > counted_ns) {
        last_anchor_count_ns_ = t_ns;
        ++counters_.anchor_views;
        if (first_anchor_view_ns_ < 0) first_anchor_view_ns_ = t_ns;
        if (counters_.best_anchor_rot_sigma < 0.0 || rot_sigma < counters_.best_anchor_rot_sigma) {
          counters_.best_anchor_rot_sigma = rot_sigma;
        }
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

bool TagEkf::accelWindow(int64_t t_ns, Vec3* a_mean, double* spread2) const {
  // mean and spread of the accelerometer over the gravity window ending at t_ns
  std::vector<Vec3> acc;
  for (const auto& s : imu_buffer_)
    if (s.t_ns >= t_ns - static_cast<int64_t>(cfg_.gravity_window_s * 1e9) && s.t_ns <= t_ns) acc.push_back(s.accel);
  if (acc.size() < 3) return false;
  *a_mean = Vec3::Zero();
  for (const auto& a : acc) *a_mean += a;
  *a_mean /= static_cast<double>(acc.size());
  *spread2 = 0.0;
  for (const auto& a : acc) *spread2 += (a - *a_mean).squaredNorm();
  *spread2 /= static_cast<double>(acc.size());
  return a_mean->norm() > 1e-3;
}

double TagEkf::gravitySigma(const Vec3& a_mean, double spread2) const {
  // tilt sigma: spread in the window, accelerometer bias, and the mean motion acceleration (its vertical part is
  // seen as |a_mean| - g; the horizontal part, the one that tilts, is taken as large or as configured)
  const double g = calib_.gravity, sa = cfg_.init_sigma_accel_bias;
  const double a_motion = std::max(cfg_.init_sigma_motion_accel, std::abs(a_mean.norm() - g));
  return std::max(std::sqrt(spread2 + sa * sa + a_motion * a_motion) / g, cfg_.init_sigma_gravity_min);
}

ekf::ImuNominal TagEkf::startGuess(const Pose& A, const Pose& C, const Vec3& a_mean) const {
  // T_ref_imu = T_ref_tag * T_cam_tag^-1 * T_imu_cam^-1; g_ref = R_ref_imu g_imu, g_imu = -a_mean |g| / |a_mean|
  ekf::ImuNominal x;
  x.T_ref_imu = A * C.inverse() * T_imu_cam_.inverse();
  x.R_g = rotationBetween(Vec3(0, 0, -1), x.T_ref_imu.q * (-a_mean.normalized()));
  return x;
}

bool TagEkf::startUp(int64_t t_ns, const std::vector<TagDetection>& dets, bool with_other_tags, double anchor_limit) {
  Pose C;
  Mat6 Sigma;
  const double limit = anchor_limit < 0.0 ? anchorLimit(t_ns) : anchor_limit;
  const TagDetection* anchor = chooseAnchor(t_ns, dets, limit, &C, &Sigma);
  if (!anchor) return false;

  // gravity from the accelerometer window
  Vec3 a_mean;
  double spread2 = 0.0;
  if (!accelWindow(t_ns, &a_mean, &spread2)) return false;

  if (!have_map_ && ref_id_ < 0) ref_id_ = anchor->id;
  if (!have_map_) {
    fixed_tags_[ref_id_] = Pose::Identity();
  }

  // state layout: IMU | priors | extrinsics; IMU pose rows filled by augmentation below
  int n = kImuDim;
  P_ = Eigen::MatrixXd::Zero(n, n);
  for (const auto& e : pending_priors_) insertTagBlock(e.id, e.T_ref_tag, Eigen::MatrixXd::Zero(6, stateDim()), e.covariance);
  pending_priors_.clear();
  if (cfg_.estimate_extrinsics) {
    n = stateDim();
    Eigen::MatrixXd Q = Eigen::MatrixXd::Zero(n + 6, n + 6);
    Q.topLeftCorner(n, n) = P_;
    Q.block<3, 3>(n, n).diagonal().setConstant(cfg_.init_sigma_extrinsic_pos * cfg_.init_sigma_extrinsic_pos);
    Q.block<3, 3>(n + 3, n + 3).diagonal().setConstant(cfg_.init_sigma_extrinsic_rot * cfg_.init_sigma_extrinsic_rot);
    P_ = Q;
  }
  n = stateDim();

  // T_ref_imu = T_ref_tag * T_cam_tag^-1 * T_imu_cam^-1
  const Pose A = tagPose(anchor->id).value();
  Mat6 J_A, J_Ci, J_AC, J_Ei;
  const Pose Ci = C.inverse();
  const Pose ACi = ekf::compose(A, Ci, &J_A, &J_Ci);
  const Pose X = ekf::compose(ACi, T_imu_cam_.inverse(), &J_AC, &J_Ei);
  const Mat6 J_C = J_AC * J_Ci * jacobianInverse(C);
  const Mat6 J_tag = J_AC * J_A;
  const Mat6 J_E = J_Ei * jacobianInverse(T_imu_cam_);
  Eigen::MatrixXd Jx = Eigen::MatrixXd::Zero(6, n);
  if (const int o = tagOffset(anchor->id); o >= 0) Jx.middleCols<6>(o) = J_tag;
  if (cfg_.estimate_extrinsics) Jx.middleCols<6>(extrOffset()) = J_E;
  const Eigen::MatrixXd Cx = Jx * P_;
  P_.topRows<6>() = Cx;
  P_.leftCols<6>() = Cx.transpose();
  P_.topLeftCorner<6, 6>() = Cx * Jx.transpose() + J_C * Sigma * J_C.transpose();

  // velocity and biases
  const double sv = cfg_.init_sigma_velocity, sa = cfg_.init_sigma_accel_bias, sg = cfg_.init_sigma_gyro_bias;
  P_.block<3, 3>(6, 6).diagonal().setConstant(sv * sv);
  P_.block<3, 3>(9, 9).diagonal().setConstant(sa * sa);
  P_.block<3, 3>(12, 12).diagonal().setConstant(sg * sg);

  // gravity direction: g_ref = R_ref_imu g_imu, g_imu = -a_mean |g|/|a_mean|
  x_ = startGuess(A, C, a_mean);
  const Vec3 g_imu_dir = -a_mean.normalized();
  const double g = calib_.gravity;
  const Eigen::Matrix<double, 3, 2> Jg = ekf::gravityJacobian(x_.R_g, g);
  // dg = Jg^+ d(g_ref), d(g_ref)/d(dth) = -R hat(g_imu); Jg has orthogonal columns of norm g: Jg^+ = Jg^T / g^2
  const Eigen::Matrix<double, 2, 3> J_gth = -(Jg.transpose() * X.R() * hat(g_imu_dir * g)) / (g * g);
  const Eigen::MatrixXd Cg = J_gth * P_.middleRows<3>(3);
  P_.middleRows<2>(15) = Cg;
  P_.middleCols<2>(15) = Cg.transpose();
  const double s_dir = gravitySigma(a_mean, spread2);
  P_.block<2, 2>(15, 15) = Cg.middleCols<3>(3) * J_gth.transpose() + s_dir * s_dir * Eigen::Matrix2d::Identity();
  P_ = 0.5 * (P_ + P_.transpose()).eval();

  t_ns_ = t_ns;
  initialised_ = true;
  counters_.start_t_ns = t_ns;
  x_lin_ = x_;
  counters_.anchor_wait_expired = std::sqrt(Sigma.bottomRightCorner<3, 3>().trace() / 3.0) >= cfg_.init_anchor_max_rot_sigma;
  Phi_acc_.setIdentity();
  Q_acc_.setZero();
  if (!imu_buffer_.empty()) last_rate_ = imu_buffer_.back().gyro;
  if (!with_other_tags) return true;
  imu_buffer_.clear();

  // the other tags of this frame
  for (const auto& d : dets) {
    if (&d == anchor) continue;
    if (tags_.count(d.id) || fixed_tags_.count(d.id)) {
      updateTag(d);
    } else if (observeNewTag(d)) {
      info_[d.id].times_seen = 1;
    }
  }
  return true;
}

// ---------------------------------------------------------------------------------------------------------------
// updates

bool TagEkf::relocalise(const TagDetection& det, const std::vector<const TagDetection*>& frame) {
  // the IMU pose is lost: re-seed it (and the velocity) from this tag's PnP composed with the tag's pose, with the
  // covariance of that chain (as at start-up): X = T_ref_tag * T_cam_tag^-1 * T_imu_cam^-1
  Pose C;
  Mat6 Sigma;
  if (!pnpPose(det, &C, &Sigma)) return false;
  const bool estimated = tags_.count(det.id) > 0;
  const Pose A = estimated ? tags_.at(det.id) : fixed_tags_.at(det.id);
  // one small tag is often ambiguous (IPPE): if other known tags are in view, take the solution under which
  // they reproject best (mean squared corner error, own fit included)
  if (frame.size() > 1) {
    const auto sols = solveTagPnp(det.corners_px, sizeOf(det.id), calib_.camera, singleViewSigma());
    double best = std::numeric_limits<double>::infinity();
    for (const auto& sol : sols) {
      const Pose X = A * sol.T_cam_tag.inverse() * T_imu_cam_.inverse();
      double se = 4.0 * sol.reprojection_rms_px * sol.reprojection_rms_px;
      int n = 4;
      for (const TagDetection* o : frame) {
        if (o->id == det.id) continue;
        const Pose T_o = tags_.count(o->id) ? tags_.at(o->id) : fixed_tags_.at(o->id);
        ekf::Vec8 z;
        if (!ekf::predictCorners(calib_.camera, X, T_imu_cam_, T_o, sizeOf(o->id), &z)) {
          se += 1e12;
          continue;
        }
        for (int i = 0; i < 4; ++i) se += (o->corners_px[i] - z.segment<2>(2 * i)).squaredNorm();
        n += 4;
      }
      if (se / n < best) {
        best = se / n;
        C = sol.T_cam_tag;
        Sigma = sol.covariance;
      }
    }
  }
  Mat6 J_A, J_Ci, J_AC, J_Ei;
  const Pose ACi = ekf::compose(A, C.inverse(), &J_A, &J_Ci);
  const Pose X = ekf::compose(ACi, T_imu_cam_.inverse(), &J_AC, &J_Ei);
  const Mat6 J_C = J_AC * J_Ci * jacobianInverse(C);
  const int n = stateDim();
  Eigen::MatrixXd Jx = Eigen::MatrixXd::Zero(6, n);
  if (estimated) Jx.middleCols<6>(tagOffset(det.id)) = J_AC * J_A;
  if (cfg_.estimate_extrinsics) Jx.middleCols<6>(extrOffset()) = J_Ei * jacobianInverse(T_imu_cam_);
  {
    // does this view prove the estimate wrong? If the PnP pose and the estimate agree within their combined
    // uncertainty (chi2_6(0.999) = 22.46), the view is merely worse determined than the estimate it contradicts
    // (a small, far tag, 19 deg attitude sigma): keep the mean and widen the pose by the view's uncertainty and
    // the velocity by its prior instead of replacing a good mean by a poor one. Else (e.g. an IMU glitch moved
    // the pose by centimetres) re-seed from the view.
    const Mat6 Pc = J_C * Sigma * J_C.transpose();
    const Vec6 d = boxminus(X, x_.T_ref_imu);
    const Mat6 S = (P_.topLeftCorner<6, 6>() + Pc).eval();
    const Eigen::LDLT<Mat6> ldlt(S);
    if (ldlt.info() == Eigen::Success && d.dot(ldlt.solve(d)) < ekf::kRelocaliseAgreeChi2) {
      P_.topLeftCorner<6, 6>() += Pc;
      P_.block<3, 3>(6, 6).diagonal().array() += cfg_.init_sigma_velocity * cfg_.init_sigma_velocity;
      P_ = 0.5 * (P_ + P_.transpose()).eval();
      return true;
    }
  }
  x_.T_ref_imu = X;
  x_.v.setZero();
  x_lin_.reset();  // a new pose, not a correction: no transition constraint from the old linearisation point
  // forget the old pose and velocity (rows and columns), then augment with the new pose: P_x. = Jx P,
  // P_xx = Jx P Jx^T + J_C Sigma J_C^T; Jx has no pose or velocity columns, so P stays positive definite
  P_.topRows<9>().setZero();
  P_.leftCols<9>().setZero();
  const Eigen::MatrixXd Cx = Jx * P_;
  P_.topRows<6>() = Cx;
  P_.leftCols<6>() = Cx.transpose();
  P_.topLeftCorner<6, 6>() = Cx * Jx.transpose() + J_C * Sigma * J_C.transpose();
  P_.block<3, 3>(6, 6).diagonal().setConstant(cfg_.init_sigma_velocity * cfg_.init_sigma_velocity);
  P_ = 0.5 * (P_ + P_.transpose()).eval();
  return true;
}

bool TagEkf::updateTag(const TagDetection& det) {
  if (!cornersUsable(det)) return false;
  if (cfg_.corner_offset_sigma_px > 0.0 && cornerOffsetIndex(det.id) < 0) addCornerOffsets(det.id);
  const bool estimated = tags_.count(det.id) > 0;
  const Pose T_tag = estimated ? tags_.at(det.id) : fixed_tags_.at(det.id);
  ekf::Vec8 z;
  ekf::Mat8x6 H_imu, H_tag, H_extr;
  UpdateRecord rec;
  rec.t_ns = t_ns_;
  rec.tag_id = det.id;
  TagInfo& info = info_[det.id];
  if (!ekf::predictCorners(calib_.camera, x_.T_ref_imu, T_imu_cam_, T_tag, sizeOf(det.id), &z, &H_imu, &H_tag,
                           &H_extr)) {
    // the tag is seen but predicted behind the camera: the estimate is far off, count it as a gated update
    rec.nis = std::numeric_limits<double>::infinity();
    ++counters_.outliers_gated;
    ++info.consecutive_rejections;
    last_updates_.push_back(rec);
    return false;
  }
  const int n = stateDim();
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(8, n);
  H.leftCols<6>() = H_imu;
  if (estimated) H.middleCols<6>(tagOffset(det.id)) = H_tag;
  if (cfg_.estimate_extrinsics) H.middleCols<6>(extrOffset()) = H_extr;
  // corner offsets: predicted corners are project(...) + c
  const int oc = cornerOffsetIndex(det.id);
  // the tag's image-mode basis at the prediction, once per update (only when a mode model is configured)
  const Eigen::Matrix<double, 8, 6> Q =
      usesModeBasis() ? ekf::cornerModeBasis(z, H_tag) : Eigen::Matrix<double, 8, 6>::Zero().eval();
  if (oc >= 0) {
    const Eigen::MatrixXd B = offsetBasis(Q);
    H.middleCols(oc, offsetDim()) = B;
    z += B * offsets_.at(det.id);
  }
  const int og = commonOffsetIndex();
  if (og >= 0) {
    H.middleCols<3>(og) = Q.leftCols<3>();
    z += Q.leftCols<3>() * common_;
  }
  Eigen::VectorXd r(8);
  for (int i = 0; i < 4; ++i) r.segment<2>(2 * i) = det.corners_px[i] - z.segment<2>(2 * i);
  const Eigen::MatrixXd Rm = cornerCovariance(Q);

  ekf::KalmanResult res;
  if (stacking_) {
    // linearised at the frame's prior (the mean is not moved until all known tags are done), sequential in the
    // covariance and the accumulated correction: gate and gain condition on the tags accepted before, and the
    // result equals one stacked update at the prior
    res = ekf::kalmanUpdate(P_, H, (r - H * stack_dx_).eval(), Rm, cfg_.chi2_threshold);
    if (res.accepted) stack_dx_ += res.dx;
  } else if (cfg_.update_iterations <= 1) {
    res = ekf::kalmanUpdate(P_, H, r, Rm, cfg_.chi2_threshold);
  } else {
    // iterated EKF (Gauss-Newton on prior + corner cost): gate on the NIS at the prior mean, then re-linearise the
    // corners at x_i = x0 [+] dx_i: dx_{i+1} = K_i (r_i + H_i dx_i), K_i from P and H_i; P from the last H_i
    const Eigen::LLT<Eigen::MatrixXd> llt0((H * P_ * H.transpose() + Rm).eval());
    if (llt0.info() != Eigen::Success) throw RuntimeFailure("EKF update: innovation covariance not positive definite");
    const double nis0 = r.dot(llt0.solve(r));
    if (nis0 > cfg_.chi2_threshold) {
      res.nis = nis0;
      res.accepted = false;
    } else {
      const ekf::ImuNominal x0 = x_;
      const std::map<int, Pose> tags0 = tags_;
      const Pose E0 = T_imu_cam_;
      const auto offsets0 = offsets_;
      const Vec3 common0 = common_;
      const auto clones0 = clones_;
      Eigen::VectorXd dx = Eigen::VectorXd::Zero(n);
      Eigen::MatrixXd Hi = H;
      Eigen::VectorXd ri = r;
      for (int it = 1; it < cfg_.update_iterations; ++it) {
        const Eigen::MatrixXd PHt = P_ * Hi.transpose();
        const Eigen::LLT<Eigen::MatrixXd> llt((Hi * PHt + Rm).eval());
        if (llt.info() != Eigen::Success) break;
        const Eigen::VectorXd dx_new = PHt * llt.solve(ri + Hi * dx);
        const bool converged = (dx_new - dx).norm() < 1e-9;
        x_ = x0;
        tags_ = tags0;
        T_imu_cam_ = E0;
        offsets_ = offsets0;
        common_ = common0;
        clones_ = clones0;
        applyCorrection(dx_new);
        ekf::Vec8 zi;
        ekf::Mat8x6 Hi_imu, Hi_tag, Hi_extr;
        const Pose T_i = estimated ? tags_.at(det.id) : T_tag;
        const bool ok = ekf::predictCorners(calib_.camera, x_.T_ref_imu, T_imu_cam_, T_i, sizeOf(det.id), &zi, &Hi_imu,
                                            &Hi_tag, &Hi_extr);
        Eigen::MatrixXd Bi;
        const Eigen::Matrix<double, 8, 6> Qi =
            usesModeBasis() ? ekf::cornerModeBasis(zi, Hi_tag) : Eigen::Matrix<double, 8, 6>::Zero().eval();
        if (oc >= 0) {
          Bi = offsetBasis(Qi);
          zi += Bi * offsets_.at(det.id);
        }
        if (og >= 0) zi += Qi.leftCols<3>() * common_;
        x_ = x0;
        tags_ = tags0;
        T_imu_cam_ = E0;
        offsets_ = offsets0;
        common_ = common0;
        clones_ = clones0;
        if (!ok) break;
        dx = dx_new;
        Hi.leftCols<6>() = Hi_imu;
        if (estimated) Hi.middleCols<6>(tagOffset(det.id)) = Hi_tag;
        if (cfg_.estimate_extrinsics) Hi.middleCols<6>(extrOffset()) = Hi_extr;
        if (oc >= 0) Hi.middleCols(oc, offsetDim()) = Bi;
        if (og >= 0) Hi.middleCols<3>(og) = Qi.leftCols<3>();
        for (int i = 0; i < 4; ++i) ri.segment<2>(2 * i) = det.corners_px[i] - zi.segment<2>(2 * i);
        if (converged) break;
      }
      // last step and the covariance (Joseph) with the last linearisation; no second gate
      res = ekf::kalmanUpdate(P_, Hi, (ri + Hi * dx).eval(), Rm, std::numeric_limits<double>::infinity());
      res.nis = nis0;
    }
  }
  rec.nis = res.nis;
  rec.accepted = res.accepted;
  rec.innovation = r;
  if (res.accepted) {
    if (!stacking_) applyCorrection(res.dx);
    info.consecutive_rejections = 0;
    ++info.times_seen;
    ++counters_.updates_accepted;
  } else {
    ++counters_.outliers_gated;
    ++info.consecutive_rejections;
  }
  last_updates_.push_back(rec);
  return res.accepted;
}

void TagEkf::handleRejections(const std::vector<const TagDetection*>& seen, bool any_accepted) {
  // tags gated max_consecutive_rejections times in a row
  std::vector<const TagDetection*> lost;
  for (const TagDetection* d : seen)
    if (info_[d->id].consecutive_rejections >= cfg_.max_consecutive_rejections) lost.push_back(d);
  if (lost.empty()) return;
  auto markReinit = [&](int id) {
    for (auto& u : last_updates_)
      if (u.tag_id == id) u.reinitialised = true;
    info_[id].consecutive_rejections = 0;
    ++counters_.reinitialisations;
  };
  if (!any_accepted) {
    // no tag of this frame agrees with the IMU pose: the pose is lost (e.g. after a long outage), not the tags.
    // Re-seed it from the best-known rejected tag (a fixed one, else the smallest position covariance); the
    // others are kept and updated against the new pose from the next frame on.
    const TagDetection* best = nullptr;
    double best_var = std::numeric_limits<double>::infinity();
    for (const TagDetection* d : lost) {
      const double var = fixed_tags_.count(d->id) ? 0.0 : P_.block<3, 3>(tagOffset(d->id), tagOffset(d->id)).trace();
      if (var < best_var) {
        best_var = var;
        best = d;
      }
    }
    if (relocalise(*best, seen)) markReinit(best->id);
    for (const TagDetection* d : lost) info_[d->id].consecutive_rejections = 0;
    return;
  }
  // other tags vouch for the pose: an estimated tag that keeps failing is wrong (e.g. the other IPPE solution):
  // marginalise it and re-add it from this detection's PnP; a fixed tag cannot be wrong: re-seed the pose
  for (const TagDetection* d : lost) {
    if (tags_.count(d->id)) {
      removeTag(d->id);
      initTag(*d, false);
      markReinit(d->id);
    } else if (relocalise(*d, seen)) {
      markReinit(d->id);
    }
  }
}

void TagEkf::addFrame(int64_t t_ns, const std::vector<TagDetection>& raw_dets) {
  // undo the detector's systematic inward corner bias (corner_bias_px, outward from the corner centroid)
  std::vector<TagDetection> dets = raw_dets;
  if (cfg_.corner_bias_px != 0.0) {
    for (auto& d : dets) {
      const Vec2 c = 0.25 * (d.corners_px[0] + d.corners_px[1] + d.corners_px[2] + d.corners_px[3]);
      for (auto& p : d.corners_px) {
        const double r = (p - c).norm();
        if (r > 0.0) p += (cfg_.corner_bias_px / r) * (p - c);
      }
    }
  }
  ++counters_.frames;
  last_updates_.clear();
  if (!dets.empty()) ++counters_.frames_with_detections;
  counters_.detections += static_cast<long>(dets.size());
  if (!initialised_) {
    if (!(cfg_.startup_window_s > 0.0 ? windowStartUp(t_ns, dets) : startUp(t_ns, dets))) {
      ++counters_.frames_skipped;
      return;
    }
  } else {
    if (t_ns < t_ns_) {
      ++counters_.frames_skipped;
      return;
    }
    // extrapolate from the newest sample to the frame time (zero when frames sit on IMU samples)
    if (last_imu_ && t_ns > t_ns_) propagateTo(t_ns, last_imu_->gyro, last_imu_->accel);
    flushCovariance();
    if (cfg_.corner_offset_sigma_px > 0.0) decayCornerOffsets(t_ns);

    // one detection per id: duplicates in one frame are ambiguous and dropped
    std::map<int, int> count;
    for (const auto& d : dets) ++count[d.id];
    // updates of known tags first, then new tags from the updated pose
    std::vector<const TagDetection*> seen;
    bool any_accepted = false;
    // with the observability constraint every known tag of the frame is linearised at the same prior (the point
    // the constraint assumes); the accepted corrections are accumulated and applied after the last one
    stacking_ = cfg_.observability_constraint;
    if (stacking_ && cfg_.corner_offset_sigma_px > 0.0) {
      for (const auto& d : dets)
        if (count[d.id] == 1 && (tags_.count(d.id) || fixed_tags_.count(d.id)) && cornersUsable(d) &&
            cornerOffsetIndex(d.id) < 0)
          addCornerOffsets(d.id);
    }
    if (stacking_) stack_dx_ = Eigen::VectorXd::Zero(stateDim());
    for (const auto& d : dets) {
      if (count[d.id] == 1 && (tags_.count(d.id) || fixed_tags_.count(d.id))) {
        seen.push_back(&d);
        any_accepted = updateTag(d) || any_accepted;
      }
    }
    if (stacking_) {
      stacking_ = false;
      applyCorrection(stack_dx_);
    }
    handleRejections(seen, any_accepted);
    for (const auto& d : dets) {
      if (count[d.id] == 1 && !tags_.count(d.id) && !fixed_tags_.count(d.id) && observeNewTag(d)) {
        info_[d.id].times_seen = 1;
      }
    }
    if (!clones_.empty() || !tag_views_.empty()) pruneClones();
  }
  // the covariance must stay positive definite: the caller decides what to do if not
  // (a clone of this frame equals the current pose, exactly correlated with it until the next propagation: left out)
  const int checked = stateDim() - (!clones_.empty() && clones_.back().t_ns == t_ns_ ? 6 : 0);
  const Eigen::LLT<Eigen::MatrixXd> llt(P_.topLeftCorner(checked, checked));
  if (llt.info() != Eigen::Success || !P_.allFinite()) {
    throw RuntimeFailure("TagEkf: covariance is no longer positive definite at t = " + std::to_string(t_ns) + " ns");
  }
  last_frame_state_ = makeState();
}

}  // namespace tagvio
