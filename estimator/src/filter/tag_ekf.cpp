// TagEkf: ties state, propagation, tag measurement, new tags and start-up together (tag_ekf.hpp).
#include "tagvio/filter/tag_ekf.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Cholesky>

#include "tagvio/core/errors.hpp"
#include "tagvio/filter/update.hpp"
#include "tagvio/frontend/corner_prediction.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio {

using ekf::kImuDim;

namespace {

ImuNoise scaledNoise(const ImuNoise& n, double scale) {
  ImuNoise s = n;
  s.gyro_noise *= scale;
  s.gyro_walk *= scale;
  s.accel_noise *= scale;
  s.accel_walk *= scale;
  return s;
}

const FilterConfig& validated(const FilterConfig& c) {
  c.validate();
  return c;
}

}  // namespace

TagEkf::TagEkf(const Calibration& calib, const FilterConfig& config)
    : calib_(calib),
      cfg_(validated(config)),
      noise_(config.corner_noise, config.update.sigma_px, config.update.sigma_px_per_radps),
      prop_(scaledNoise(calib.imu, config.imu.noise_scale), calib.gravity),
      startup_(calib.camera, calib.T_imu_cam, calib.gravity, calib.imu.rate_hz, config.startup, config.extrinsics,
               noise_, config.new_tags.pnp_ambiguity_px, config.intrinsics, config.time_offset, config.tag_size),
      tag_init_(calib.camera, config.new_tags, noise_, config.update.chi2_threshold) {
  s_.x.setCalibratedExtrinsics(calib.T_imu_cam);
  s_.x.setCalibratedCamera(calib.camera);
  for (int k = 0; k < calib.numCameras(); ++k) {
    const CameraCalibration cc = calib.cameraCalibration(k);
    const CameraModel& c = cc.camera;
    zone_radius_px_.push_back(
        std::hypot(std::max(c.cx + 0.5, c.width - 0.5 - c.cx), std::max(c.cy + 0.5, c.height - 0.5 - c.cy)));
    if (k > 0) others_.push_back({c, calib.T_imu_cam.inverse() * cc.T_imu_cam});
  }
  if (cfg_.tags.reference_id >= 0) known_.reference_id = cfg_.tags.reference_id;
}

void TagEkf::loadMap(const TagMap& map, MapPriorMode mode) {
  if (initialised_) throw ConfigError("TagEkf::loadMap must be called before the first frame");
  if (cfg_.tag_size.estimate)
    throw ConfigError("filter key 'tag_size.estimate' does not go with a map: the map's tag poses were made with its "
                      "sizes (estimate the size without --map, or turn tag_size.estimate off)");
  known_.have_map = true;
  known_.reference_id = map.reference_tag;
  for (const auto& t : map.tags) {
    fixed_sizes_[t.id] = t.size;
    if (mode == MapPriorMode::Fixed || t.id == map.reference_tag) {
      known_.fixed[t.id] = t.T_ref_tag;
    } else {
      known_.priors.push_back(t);
    }
  }
}

double TagEkf::sizeOf(int id) const {
  auto it = fixed_sizes_.find(id);
  return it != fixed_sizes_.end() ? it->second : cfg_.tags.sizeOf(id) * s_.x.tagScale();
}

bool TagEkf::cornersUsable(const TagDetection& det) const {
  for (const auto& c : det.corners_px) {
    if (!std::isfinite(c.x()) || !std::isfinite(c.y()) || !cameraOf(det).inImage(c, cfg_.update.image_margin_px))
      return false;
  }
  return true;
}

const Pose& TagEkf::fixedPose(int id) const {
  static const Pose kNone;
  auto it = known_.fixed.find(id);
  return it == known_.fixed.end() ? kNone : it->second;
}

// ---------------------------------------------------------------------------------------------------------------
// propagation

void TagEkf::flushCovariance() {
  if (s_.P.rows() == 0) return;
  const int r = s_.dim() - kImuDim;
  // observability constraint (docs/filter.md): P carries the rotation of the whole estimate about the reference
  // as N(x_lin_) (the last frame's corrected mean, correctWithReset), this frame's updates are at the current
  // mean. The attitude columns of Phi are solved so that Phi N(x_lin) = N(x): the transition carries it exactly
  if (x_lin_) {
    ekf::Mat17& Phi = prop_.Phi();
    const Eigen::Matrix<double, kImuDim, 3> N0 = ekf::rotationNullspace(*x_lin_, calib_.gravity);
    const Eigen::Matrix<double, kImuDim, 3> N1 = ekf::rotationNullspace(s_.x.imu, calib_.gravity);
    Eigen::Matrix<double, kImuDim, 3> rest = N1;
    for (int c = 0; c < kImuDim; ++c)
      if (c < 3 || c >= 6) rest -= Phi.col(c) * N0.row(c);
    Phi.middleCols<3>(3) = rest * x_lin_->T_ref_imu.R();
  }
  x_lin_ = s_.x.imu;
  const ekf::Mat17& Phi = prop_.Phi();
  s_.P.topLeftCorner<kImuDim, kImuDim>() = prop_.carry(s_.P.topLeftCorner<kImuDim, kImuDim>());
  if (r > 0) {
    s_.P.topRightCorner(kImuDim, r) = Phi * s_.P.topRightCorner(kImuDim, r);
    s_.P.bottomLeftCorner(r, kImuDim) = s_.P.topRightCorner(kImuDim, r).transpose();
  }
  s_.symmetrise();
  prop_.reset();
}

void TagEkf::addImu(const ImuSample& s) {
  ++counters_.imu_samples;
  if (!initialised_) {
    startup_.addImu(s);
    last_imu_ = s;
    return;
  }
  if (last_imu_ && s.t_ns > t_ns_) {
    // midpoint of the part of [last, s] after the mean's time
    const int64_t t0 = std::max(t_ns_, last_imu_->t_ns);
    const ImuSample mid = ekf::interpolateImu(*last_imu_, s, t0 + (s.t_ns - t0) / 2);
    prop_.propagate(s_.x.imu, t_ns_, s.t_ns, mid.gyro, mid.accel);
  }
  last_imu_ = s;
  last_rate_ = s.gyro - s_.x.imu.bg;
}

// ---------------------------------------------------------------------------------------------------------------
// outputs

ekf::Mat17 TagEkf::imuCovariance() const {
  if (s_.P.rows() == 0) return ekf::Mat17::Zero();
  return prop_.carry(s_.P.topLeftCorner<kImuDim, kImuDim>());
}
Mat6 TagEkf::poseCovariance() const { return imuCovariance().topLeftCorner<6, 6>(); }
Mat3 TagEkf::velocityCovariance() const { return imuCovariance().block<3, 3>(6, 6); }

std::optional<Mat6> TagEkf::tagCovariance(int id) const {
  const int o = s_.x.tagIndex(id);
  if (o < 0) return std::nullopt;
  return Mat6(s_.P.block<6, 6>(o, o));
}

std::optional<Pose> TagEkf::tagPose(int id) const {
  if (s_.x.hasTag(id)) return s_.x.tag(id);
  if (auto it = known_.fixed.find(id); it != known_.fixed.end()) return it->second;
  return std::nullopt;
}

const FilterCounters& TagEkf::counters() const {
  counters_.anchor_views = startup_.anchorViews();
  counters_.best_anchor_rot_sigma = startup_.bestAnchorRotSigma();
  counters_.corner_noise_scale = noise_.scale();
  return counters_;
}

FilterState TagEkf::makeState() const {
  FilterState st;
  st.t_ns = t_ns_;
  st.T_ref_imu = s_.x.imu.T_ref_imu;
  st.v_ref = s_.x.imu.v;
  st.body_rate = last_rate_;
  st.accel_bias = s_.x.imu.ba;
  st.gyro_bias = s_.x.imu.bg;
  st.g_ref = ekf::gravityRef(s_.x.imu.R_g, calib_.gravity);
  st.T_imu_cam = s_.x.T_imu_cam();
  st.camera = s_.x.camera();
  st.time_offset_s = calib_.timeshift_cam_imu + s_.x.timeOffset();
  if (const int k = s_.x.intrinsicsIndex(); k >= 0)
    st.intrinsics_sigma = s_.P.block(k, k, st.camera.numIntrinsics(), st.camera.numIntrinsics()).diagonal().cwiseSqrt();
  if (const int d = s_.x.timeOffsetIndex(); d >= 0) st.time_offset_sigma_s = std::sqrt(s_.P(d, d));
  st.tag_scale = s_.x.tagScale();
  if (const int c = s_.x.tagScaleIndex(); c >= 0) st.tag_scale_sigma = std::sqrt(s_.P(c, c));
  if (const int e = s_.x.extrinsicsIndex(); e >= 0) st.extrinsics_cov = s_.P.block<6, 6>(e, e);
  return st;
}
FilterState TagEkf::state() const { return makeState(); }

TagMap TagEkf::map() const {
  TagMap m;
  m.reference_tag = known_.reference_id;
  for (const auto& [id, T] : known_.fixed) {
    TagMapEntry e;
    e.id = id;
    e.size = sizeOf(id);
    e.T_ref_tag = T;
    if (auto it = info_.find(id); it != info_.end()) e.times_seen = it->second.times_seen;
    m.tags.push_back(e);
  }
  for (int id : s_.x.tagIds()) {
    TagMapEntry e;
    e.id = id;
    e.size = sizeOf(id);
    e.T_ref_tag = s_.x.tag(id);
    e.covariance = *tagCovariance(id);
    e.times_seen = info_.count(id) ? info_.at(id).times_seen : 0;
    m.tags.push_back(e);
  }
  std::sort(m.tags.begin(), m.tags.end(), [](const TagMapEntry& a, const TagMapEntry& b) { return a.id < b.id; });
  return m;
}

// ---------------------------------------------------------------------------------------------------------------
// tags in and out of the state

bool TagEkf::removeTag(int id) { return s_.removeTag(id); }

void TagEkf::setTagPrior(int id, const Pose& T_ref_tag, const Mat6& covariance) {
  if (!initialised_) throw ConfigError("TagEkf::setTagPrior needs an initialised filter");
  if (known_.fixed.count(id)) throw ConfigError("TagEkf::setTagPrior: tag " + std::to_string(id) + " is fixed");
  flushCovariance();
  s_.removeTag(id);
  s_.addTag(id, T_ref_tag, Eigen::MatrixXd::Zero(6, s_.dim()), covariance);
  info_[id].consecutive_rejections = 0;
}

void TagEkf::newTag(const TagDetection& det, const std::vector<TagDetection>& other_dets) {
  if (!cornersUsable(det)) return;
  std::vector<std::pair<const TagDetection*, const ekf::SecondaryCamera*>> others;
  for (const TagDetection& d : other_dets)
    if (d.id == det.id && cornersUsable(d)) others.emplace_back(&d, &secondary(d));
  if (tag_init_.observe(s_, t_ns_, det, sizeOf(det.id), lastGyro(), others)) {
    info_[det.id].consecutive_rejections = 0;
    info_[det.id].times_seen = 1;
    ++counters_.tags_initialised;
  }
}

bool TagEkf::probation(const TagDetection& det) {
  // the view's pose of the tag (either IPPE solution) against the first of the run, within their summed PnP
  // covariances (the IMU pose's error, common to both views, is left out: counted twice it would pass a tag of a
  // wrong size, whose views drift by a tenth of the camera's motion); a view that agrees with neither starts a run
  HeldOut& h = held_out_.at(det.id);
  if (!cornersUsable(det)) return false;
  const double sigma = noise_.singleViewSigma(last_rate_.norm(), ekf::tagSidePx(det.corners_px));
  const auto sols = solveTagPnp(det.corners_px, sizeOf(det.id), s_.x.camera(), sigma);
  if (sols.empty()) return false;
  const Pose XE = compose(s_.x.imu.T_ref_imu, s_.x.T_imu_cam());
  auto viewPose = [&](const PnpSolution& p, Mat6* S) {
    Mat6 J_XE, J_C;
    const Pose T = compose(XE, p.T_cam_tag, &J_XE, &J_C);
    *S = J_C * p.covariance * J_C.transpose();
    return T;
  };
  if (h.has_first)
    for (const PnpSolution& p : sols) {
      Mat6 S;
      const Vec6 d = boxminus(viewPose(p, &S), h.T_ref_tag);
      const Eigen::LDLT<Mat6> ldlt(S + h.cov);
      if (ldlt.info() == Eigen::Success && d.dot(ldlt.solve(d)) < ekf::kViewAgreesChi2) {
        const double need_s = ekf::kReadmitAgreementS * std::ldexp(1.0, std::max(0, info_[det.id].removals - 1));
        return 1e-9 * double(t_ns_ - h.since_ns) >= need_s;
      }
    }
  h.has_first = true;
  h.T_ref_tag = viewPose(sols[0], &h.cov);
  h.since_ns = t_ns_;
  return false;
}

std::vector<int> TagEkf::tagsOut() const {
  std::vector<int> ids;
  for (int id : disabled_)
    if (held_out_.count(id)) ids.push_back(id);
  return ids;
}

bool TagEkf::reinitialiseTag(const TagDetection& det) {
  // an estimated tag the other tags of the frame outvote: take it out of the state and let it enter again as a
  // new tag, from this view if it tells its two IPPE solutions apart, else from the later views that do
  // (TagInitialiser: the same evidence a new tag needs; a far or face-on view re-added from a guessed solution
  // would be outvoted again at once). Unless one of this view's two solutions agrees with the estimate within
  // their summed covariance (chi2_6(0.999)): then the estimate is not wrong (as after a flipped IPPE start), the
  // views are merely worse than the model says (motion blur), and they are dropped instead
  if (!cornersUsable(det)) return false;
  const double rate = last_rate_.norm();
  const double sigma = noise_.singleViewSigma(rate, ekf::tagSidePx(det.corners_px));
  const auto sols = solveTagPnp(det.corners_px, sizeOf(det.id), s_.x.camera(), sigma);
  if (sols.empty()) return false;
  if (const int o = s_.x.tagIndex(det.id); o >= 0) {
    Mat6 J_X1, J_E1;
    const Pose XE = compose(s_.x.imu.T_ref_imu, s_.x.T_imu_cam(), &J_X1, &J_E1);
    for (const PnpSolution& p : sols) {
      Mat6 J_XE, J_C;
      const Pose T = compose(XE, p.T_cam_tag, &J_XE, &J_C);
      const Mat6 J_X = J_XE * J_X1;
      const Mat6 S = s_.P.block<6, 6>(o, o) + J_X * s_.P.topLeftCorner<6, 6>() * J_X.transpose() +
                     J_C * p.covariance * J_C.transpose();
      const Vec6 d = boxminus(T, s_.x.tag(det.id));
      const Eigen::LDLT<Mat6> ldlt(S);
      if (ldlt.info() == Eigen::Success && d.dot(ldlt.solve(d)) < ekf::kViewAgreesChi2) return false;
    }
  }
  s_.removeTag(det.id);
  tag_init_.forget(det.id);
  info_[det.id].consecutive_rejections = 0;
  if (tag_init_.observe(s_, t_ns_, det, sizeOf(det.id), lastGyro())) info_[det.id].times_seen = 1;
  return true;
}

// ---------------------------------------------------------------------------------------------------------------
// corner offsets (Gauss-Markov corner model)

void TagEkf::decayOffsets(int64_t t_ns) {
  if (!noise_.gaussMarkov()) return;
  const double dt = static_cast<double>(t_ns - t_offsets_ns_) * 1e-9;
  t_offsets_ns_ = t_ns;
  if (!(dt > 0.0)) return;
  Vec3 phi_s, q_s;
  Vec6 phi_t;
  for (int j = 0; j < 3; ++j) {
    phi_s(j) = noise_.sharedDecay(j, dt);
    q_s(j) = (1.0 - phi_s(j) * phi_s(j)) * noise_.sharedSigma(j) * noise_.sharedSigma(j);
  }
  for (int j = 0; j < 6; ++j) phi_t(j) = noise_.tagDecay(j, dt);
  // towards each tag's stationary variance at its last view's size
  s_.decayOffsets(phi_s, q_s, phi_t, [&](int id) {
    const auto it = info_.find(id);
    const double side = it != info_.end() ? it->second.side_px : ekf::CornerNoiseModel::kLargeTag;
    Vec6 q;
    for (int j = 0; j < 6; ++j) q(j) = (1.0 - phi_t(j) * phi_t(j)) * std::pow(noise_.tagSigma(j, side), 2);
    return q;
  });
}

void TagEkf::addOffsets(const std::vector<TagDetection>& dets) {
  // before any update of the frame, so the layout is fixed while its updates are stacked
  if (!noise_.gaussMarkov()) return;
  bool any = false;
  for (const auto& d : dets) {
    if (!cornersUsable(d)) continue;
    any = true;
    const double side = ekf::tagSidePx(d.corners_px);
    info_[d.id].side_px = side;
    Vec6 sigma;
    for (int j = 0; j < 6; ++j) sigma(j) = noise_.tagSigma(j, side);
    s_.addTagOffsets(d.id, sigma);
  }
  if (any) s_.addSharedOffsets(Vec3(noise_.sharedSigma(0), noise_.sharedSigma(1), noise_.sharedSigma(2)));
}

// ---------------------------------------------------------------------------------------------------------------
// start-up

void TagEkf::start(const ekf::StartResult& r, const std::vector<TagDetection>& dets,
                   const std::vector<TagDetection>& other_dets) {
  s_ = r.state;
  known_.reference_id = r.reference_id;
  t_ns_ = r.t_ns;
  initialised_ = true;
  counters_.start_t_ns = r.t_ns;
  counters_.anchor_wait_expired = startup_.anchorWaitExpired();
  x_lin_ = s_.x.imu;
  prop_.reset();
  last_rate_ = r.body_rate;
  t_offsets_ns_ = r.t_ns;
  // (the start view's pose enters uncorrelated with its tags' offsets: docs/filter.md, "Corner noise")
  addOffsets(dets);
  for (const auto& [id, n] : r.views) info_[id].times_seen += n;
  // the other tags of the start frame: known ones are updated, new ones initialised from the start pose
  std::map<int, int> count;
  for (const auto& d : dets) ++count[d.id];
  for (const auto& d : dets) {
    if (r.used_ids.count(d.id) || (r.from_window && count[d.id] != 1)) continue;
    if (known(d.id)) {
      updateTag(d);
    } else {
      newTag(d, other_dets);
    }
  }
}

// ---------------------------------------------------------------------------------------------------------------
// updates

bool TagEkf::updateTag(const TagDetection& det) {
  if (!cornersUsable(det)) return false;
  UpdateRecord rec;
  rec.t_ns = t_ns_;
  rec.tag_id = det.id;
  TagInfo& info = info_[det.id];
  // the views of cam1, cam2, ... update, but only cam0's count towards a re-initialisation (handleRejections)
  const bool primary = det.camera == 0;
  const ekf::TagMeasurement m =
      ekf::measureTag(s_.x, calib_.camera, det, fixedPose(det.id), sizeOf(det.id), noise_, lastGyro(),
                      primary ? nullptr : &secondary(det));
  if (!m.valid) {
    // the tag is seen but predicted behind the camera: the estimate is far off, count it as a gated update
    rec.nis = std::numeric_limits<double>::infinity();
    ++counters_.outliers_gated;
    if (primary) ++info.consecutive_rejections;
    last_updates_.push_back(rec);
    return false;
  }
  const ekf::BlockJacobian H = m.jacobian();
  rec.image_zone = imageZone(det);
  const Eigen::MatrixXd Rm = m.R * std::exp(log_zone_f2_[static_cast<size_t>(rec.image_zone)]);
  const Eigen::VectorXd r = m.r;
  ekf::KalmanResult res;
  if (stack_) {
    // linearised at the frame's prior (the mean is not moved until all known tags are done), sequential in the
    // covariance and the accumulated correction: equal to one stacked update at the prior
    // (P's upper triangle is mirrored once after the frame's last update)
    res = stack_->update(H, (r - ekf::applyJacobian(H, stack_dx_)).eval(), Rm, cfg_.update.chi2_threshold);
    if (res.accepted) stack_dx_ += res.dx;
  } else {
    // (the start frame's other tags: one at a time)
    res = ekf::kalmanUpdate(s_.P, H, r, Rm, cfg_.update.chi2_threshold);
    if (res.accepted) {
      s_.correctWithReset(res.dx, calib_.gravity);
      x_lin_ = s_.x.imu;
    }
  }
  rec.nis = res.nis;
  rec.accepted = res.accepted;
  rec.innovation = m.r;
  if (res.accepted) {
    if (primary) info.consecutive_rejections = 0;
    ++info.times_seen;
    ++counters_.updates_accepted;
  } else {
    ++counters_.outliers_gated;
    if (primary) ++info.consecutive_rejections;
  }
  last_updates_.push_back(rec);
  return res.accepted;
}

bool TagEkf::relocalise(const TagDetection& det, const std::vector<const TagDetection*>& frame) {
  // the IMU pose is lost: re-seed it (and the velocity) from this tag's PnP composed with the tag's pose, with the
  // covariance of that chain (as at start-up): X = T_ref_tag * T_cam_tag^-1 * T_imu_cam^-1
  Pose C;
  Mat6 Sigma;
  const double side = ekf::tagSidePx(det.corners_px);
  if (!cornersUsable(det) ||
      !ekf::tagPnpPose(det, sizeOf(det.id), s_.x.camera(), noise_.singleViewSigma(last_rate_.norm(), side),
                       cfg_.new_tags.pnp_ambiguity_px, false, &C, &Sigma))
    return false;
  const bool estimated = s_.x.hasTag(det.id);
  const Pose A = estimated ? s_.x.tag(det.id) : known_.fixed.at(det.id);
  const Pose& E = s_.x.T_imu_cam();
  // one small tag is often ambiguous (IPPE): if other known tags are in view, or this tag in another camera, take
  // the solution under which they reproject best (mean squared corner error, own fit included)
  if (frame.size() > 1) {
    const auto sols =
        solveTagPnp(det.corners_px, sizeOf(det.id), s_.x.camera(), noise_.singleViewSigma(last_rate_.norm(), side));
    double best = std::numeric_limits<double>::infinity();
    for (const auto& sol : sols) {
      const Pose X = A * sol.T_cam_tag.inverse() * E.inverse();
      double se = 4.0 * sol.reprojection_rms_px * sol.reprojection_rms_px;
      int n = 4;
      for (const TagDetection* o : frame) {
        if (o->id == det.id && o->camera == det.camera) continue;
        const Pose T_o = s_.x.hasTag(o->id) ? s_.x.tag(o->id) : known_.fixed.at(o->id);
        const bool other = o->camera > 0;
        const ekf::SecondaryCamera* k = other ? &secondary(*o) : nullptr;
        Vec8 z;
        if (!predictCorners(other ? k->camera : s_.x.camera(), X, other ? E * k->T_cam0_cam : E, T_o, sizeOf(o->id),
                            &z)) {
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
  Mat6 Pc;
  const Pose X = ekf::imuPoseFromTag(A, C, E, Sigma, &Pc);
  Eigen::MatrixXd& P = s_.P;
  const double sv2 = cfg_.startup.sigma_velocity * cfg_.startup.sigma_velocity;
  {
    // does this view prove the estimate wrong? If the PnP pose and the estimate agree within their combined
    // uncertainty (chi2_6(0.999)), the view is merely worse determined than the estimate it contradicts (a small,
    // far tag): keep the mean and widen the pose by the view's uncertainty and the velocity by its prior instead
    // of replacing a good mean by a poor one. Else (e.g. an IMU glitch moved the pose) re-seed from the view.
    const Vec6 d = boxminus(X, s_.x.imu.T_ref_imu);
    const Mat6 S = (P.topLeftCorner<6, 6>() + Pc).eval();
    const Eigen::LDLT<Mat6> ldlt(S);
    if (ldlt.info() == Eigen::Success && d.dot(ldlt.solve(d)) < ekf::kViewAgreesChi2) {
      P.topLeftCorner<6, 6>() += Pc;
      P.block<3, 3>(6, 6).diagonal().array() += sv2;
      s_.symmetrise();
      return true;
    }
  }
  x_lin_.reset();  // a new pose, not a correction: no transition constraint from the old linearisation point
  // forget the old pose (rows and columns), then seed the new pose by augmentation; the velocity keeps its mean
  // (zeroing it mid-motion puts the next frame's prediction far off) with its prior variance added
  P.topRows<6>().setZero();
  P.leftCols<6>().setZero();
  ekf::seedImuPoseFromTag(s_, det.id, A, C, Sigma,
                          s_.x.intrinsicsIndex() >= 0 ? ekf::pnpIntrinsicsJacobian(s_.x.camera(), C, sizeOf(det.id))
                                                      : Eigen::MatrixXd());
  P.block<3, 3>(6, 6).diagonal().array() += sv2;
  s_.symmetrise();
  return true;
}

void TagEkf::handleRejections(const std::vector<const TagDetection*>& seen, bool any_accepted,
                              const std::vector<const TagDetection*>& others) {
  // tags gated max_consecutive_rejections times in a row
  std::vector<const TagDetection*> lost;
  for (const TagDetection* d : seen)
    if (info_[d->id].consecutive_rejections >= rejectionLimit(d->id)) lost.push_back(d);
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
      const int o = s_.x.tagIndex(d->id);
      const double var = o < 0 ? 0.0 : s_.P.block<3, 3>(o, o).trace();
      if (var < best_var) {
        best_var = var;
        best = d;
      }
    }
    std::vector<const TagDetection*> frame = seen;
    frame.insert(frame.end(), others.begin(), others.end());
    if (relocalise(*best, frame)) markReinit(best->id);
    for (const TagDetection* d : lost) info_[d->id].consecutive_rejections = 0;
    return;
  }
  // other tags vouch for the pose: an estimated tag that keeps failing is wrong (e.g. the other IPPE solution) and
  // is re-initialised from this detection's PnP, unless that view agrees with it (reinitialiseTag). A fixed tag (the reference, a fixed map) cannot be wrong, and the
  // pose is not either: its detections are (motion blur shrinks and smears a quad), so they are dropped. Re-seeding
  // the pose from that one view instead would replace a pose the other tags confirm by a single blurred PnP.
  for (const TagDetection* d : lost) {
    if (s_.x.hasTag(d->id)) {
      if (++info_[d->id].reinitialisations >= cfg_.update.max_tag_reinitialisations) {
        // outvoted again and again: inconsistent with the other tags, not merely re-seeded badly; out on probation
        s_.removeTag(d->id);
        tag_init_.forget(d->id);
        if (std::find(disabled_.begin(), disabled_.end(), d->id) == disabled_.end()) disabled_.push_back(d->id);
        held_out_[d->id].removed_ns = t_ns_;
        ++info_[d->id].removals;
        info_[d->id].reinitialisations = 0;
        markReinit(d->id);
      } else if (reinitialiseTag(*d)) {
        markReinit(d->id);
      } else {
        --info_[d->id].reinitialisations;
        info_[d->id].consecutive_rejections = 0;
      }
    } else {
      info_[d->id].consecutive_rejections = 0;
    }
  }
}

void TagEkf::measureCornerNoise(const std::vector<TagDetection>& dets) {
  // with `corner_noise.scale: auto`, before the start: the PnP residual of a few views per frame (taken in turn, so
  // every tag of a large board is sampled), their median over the meter's window against the model's
  // pnp_residual_px
  if (!cfg_.corner_noise.estimate_scale || initialised_ || dets.empty()) return;
  constexpr size_t kViewsPerFrame = 4;
  const size_t n = dets.size(), first = static_cast<size_t>(counters_.frames) % n;
  size_t measured = 0;
  for (size_t i = 0; i < n && measured < kViewsPerFrame; ++i) {
    const TagDetection& d = dets[(first + i) % n];
    if (!cornersUsable(d)) continue;
    const double side = ekf::tagSidePx(d.corners_px);
    double best = std::numeric_limits<double>::infinity();
    for (const PnpSolution& p :
         solveTagPnp(d.corners_px, sizeOf(d.id), calib_.camera, noise_.singleViewSigma(last_rate_.norm(), side)))
      best = std::min(best, p.reprojection_rms_px);
    if (!std::isfinite(best)) continue;
    // rms over the 4 corners -> sum of squares, a small tag's larger residual taken back to a large tag's
    const double f = noise_.pnpResidualFactor(side);
    meter_.add(4.0 * best * best / (f * f));
    ++measured;
  }
  if (meter_.views() == 0 || !(noise_.pnpResidualSigma() > 0.0)) return;
  const double measured_px = meter_.sigmaPx();
  if (!(measured_px > 0.0)) return;
  setNoiseScale(measured_px / noise_.pnpResidualSigma());
  counters_.corner_noise_px = measured_px;
  counters_.corner_noise_views = meter_.views();
  // the start value weighs as much as as many updates as views were measured
  scale_updates_ = meter_.views();
}

void TagEkf::setNoiseScale(double k) {
  log_k2_ = 2.0 * std::log(k);
  applyNoiseScale(k);
}

void TagEkf::applyNoiseScale(double k) {
  noise_.setScale(k);
  if (!initialised_) startup_.setNoise(noise_);
  tag_init_.setNoise(noise_);
}

void TagEkf::adaptNoiseScale() {
  // once running: the scale at which the updates' NIS, each clipped at the gate, average 8 (chi2_8's mean; the
  // clipping moves it by < 0.1 % at the default gate). A stochastic approximation over the last updates, gated
  // ones included (a model too confident gates most of them): ln k^2 += a (min(NIS, gate) / 8 - 1), so one
  // outlier pulls by at most a (gate / 8 - 1). A mean of ln NIS instead follows the bulk of a heavy-tailed NIS and
  // ends too confident (the aprilgrid orbit render: scale 0.59, 1320 gated, against 0.96 and 720).
  // The outer image rings: the same approximation on their own updates, for the factor over the scale their white
  // noise needs (never below 1). A calibration's distortion model fits the periphery least (the real EuRoC
  // recording: 27 % of the gated updates have a corner beyond 330 px from the principal point, against 1.3 % of the
  // accepted ones); there the detector's corners carry a model error the centre's scale does not cover
  if (!cfg_.corner_noise.estimate_scale) return;
  constexpr double kWindow = 300.0;  // updates
  auto step = [&](double& log_f2, long& n, double nis) {
    const double a = 1.0 / std::min(kWindow, static_cast<double>(++n));
    log_f2 += a * (std::min(nis, cfg_.update.chi2_threshold) / 8.0 - 1.0);
  };
  bool any = false;
  for (const UpdateRecord& u : last_updates_) {
    if (!std::isfinite(u.nis) || !(u.nis > 0.0) || u.reinitialised) continue;
    step(log_k2_, scale_updates_, u.nis);
    any = true;
    if (const size_t z = static_cast<size_t>(u.image_zone); z > 0) {
      step(log_zone_f2_[z], zone_updates_[z], u.nis);
      log_zone_f2_[z] = std::max(0.0, log_zone_f2_[z]);
    }
  }
  if (any) applyNoiseScale(std::exp(0.5 * log_k2_));
}

int TagEkf::rejectionLimit(int id) const {
  // an estimated tag's evidence grows with its accepted views: a few gated views in a row (blur, the image's
  // periphery) then say more about the views than about the tag, and replacing it by one such view's PnP put it
  // centimetres off (the real EuRoC recording: 40 re-initialisations with a fixed limit of 3, 2 with this)
  auto it = info_.find(id);
  const int seen = it == info_.end() ? 0 : it->second.times_seen;
  const int limit = cfg_.update.max_consecutive_rejections;
  if (!s_.x.hasTag(id)) return limit;
  return std::max(limit, static_cast<int>(cfg_.update.rejections_per_view * seen));
}

int TagEkf::imageZone(const TagDetection& det) const {
  const CameraModel& c = cameraOf(det);
  double r = 0.0;
  for (const Vec2& p : det.corners_px) r = std::max(r, std::hypot(p.x() - c.cx, p.y() - c.cy));
  const double rho = r / zone_radius_px_[static_cast<size_t>(det.camera)];
  return rho < 0.5 ? 0 : rho < 0.65 ? 1 : rho < 0.8 ? 2 : 3;
}

std::vector<const TagDetection*> TagEkf::usableOthers(const std::vector<TagDetection>& dets) {
  // the known tags the other cameras see once each (an id twice in one camera's image is printed twice)
  std::map<std::pair<int, int>, int> count;
  for (const auto& d : dets) ++count[{d.camera, d.id}];
  std::vector<const TagDetection*> out;
  for (const auto& d : dets) {
    if (count[{d.camera, d.id}] > 1) {
      duplicated_.insert(d.id);
      continue;
    }
    if (known(d.id) && std::find(disabled_.begin(), disabled_.end(), d.id) == disabled_.end()) out.push_back(&d);
  }
  return out;
}

void TagEkf::checkCovariance(int64_t t_ns) {
  // the covariance must stay positive definite: the caller decides what to do if not. Every frame: finite, and
  // the blocks the outputs read (the IMU state, each tag's pose) positive definite; the whole P every
  // kFullCheckFrames frames. Its Cholesky factor costs n^3 / 6 multiply-adds, on a 36-tag board with its corner
  // offsets (n = 450) more than a quarter of the filter's time when done every frame (docs/performance.md)
  constexpr int kFullCheckFrames = 10;
  auto fail = [&] {
    throw RuntimeFailure("TagEkf: covariance is no longer positive definite at t = " + std::to_string(t_ns) + " ns");
  };
  if (!s_.P.allFinite()) fail();
  if (--frames_to_full_check_ < 0) {
    frames_to_full_check_ = kFullCheckFrames - 1;
    // (a clone of this frame equals the current pose, exactly correlated with it until the next propagation: left
    // out)
    const auto& clones = s_.x.clones();
    const int checked = s_.dim() - (!clones.empty() && clones.back().t_ns == t_ns_ ? 6 : 0);
    if (Eigen::LLT<Eigen::MatrixXd>(s_.P.topLeftCorner(checked, checked)).info() != Eigen::Success) fail();
    return;
  }
  if (Eigen::LLT<ekf::Mat17>(s_.P.topLeftCorner<kImuDim, kImuDim>()).info() != Eigen::Success) fail();
  for (int id : s_.x.tagIds()) {
    const int o = s_.x.tagIndex(id);
    if (Eigen::LLT<Mat6>(s_.P.block<6, 6>(o, o)).info() != Eigen::Success) fail();
  }
}

void TagEkf::addFrame(int64_t t_ns, const std::vector<TagDetection>& raw_dets) {
  // undo the detector's systematic inward corner bias (corner_bias_px, outward from the corner centroid), and
  // split cam0's detections (the primary camera) from those of the other cameras
  std::vector<TagDetection> dets, other_dets;
  for (TagDetection d : raw_dets) {
    if (d.camera < 0 || d.camera >= calib_.numCameras())
      throw ConfigError("a detection of camera " + std::to_string(d.camera) + ", but the calibration has " +
                        std::to_string(calib_.numCameras()) + (calib_.numCameras() == 1 ? " camera" : " cameras"));
    moveCornersOutward(d, cfg_.update.corner_bias_px);
    (d.camera == 0 ? dets : other_dets).push_back(d);
  }
  ++counters_.frames;
  last_updates_.clear();
  stack_.reset();  // (left engaged only by an update that threw)
  if (!raw_dets.empty()) ++counters_.frames_with_detections;
  counters_.detections += static_cast<long>(raw_dets.size());
  measureCornerNoise(dets);
  if (!initialised_) {
    const std::optional<ekf::StartResult> r =
        startup_.addFrame(t_ns, dets, known_, [this](int id) { return sizeOf(id); },
                          [this](const TagDetection& d) { return cornersUsable(d); });
    if (!r) {
      ++counters_.frames_skipped;
      return;
    }
    start(*r, dets, other_dets);
    // the other cameras' views of the tags known now, one at a time (as the start frame's other tags)
    for (const auto& d : usableOthers(other_dets)) updateTag(*d);
  } else {
    if (t_ns < t_ns_) {
      ++counters_.frames_skipped;
      return;
    }
    // extrapolate from the newest sample to the frame time (zero when frames sit on IMU samples)
    if (last_imu_ && t_ns > t_ns_) prop_.propagate(s_.x.imu, t_ns_, t_ns, last_imu_->gyro, last_imu_->accel);
    flushCovariance();
    decayOffsets(t_ns);
    addOffsets(dets);

    // one detection per id: duplicates in one frame are ambiguous and dropped; a disabled tag is not used
    std::map<int, int> count;
    for (const auto& d : dets) ++count[d.id];
    for (const auto& [id, n] : count)
      if (n > 1) duplicated_.insert(id);
    const std::map<int, int> views_of = count;
    for (const auto& h : held_out_) count[h.first] = 0;
    // updates of known tags first, then new tags from the updated pose
    std::vector<const TagDetection*> seen;
    bool any_accepted = false;
    // every known tag of the frame is linearised at the same prior (the point the observability constraint
    // assumes); the accepted corrections are accumulated and applied after the last one
    stack_.emplace(s_.P);
    stack_dx_ = Eigen::VectorXd::Zero(s_.dim());
    for (const auto& d : dets) {
      if (count[d.id] == 1 && known(d.id)) {
        seen.push_back(&d);
        any_accepted = updateTag(d) || any_accepted;
      }
    }
    const std::vector<const TagDetection*> others = usableOthers(other_dets);
    for (const TagDetection* d : others) any_accepted = updateTag(*d) || any_accepted;
    stack_->apply();
    stack_.reset();
    // the covariance's rotation direction moves with the mean (the next frame's updates, and the new tags below,
    // are linearised at the corrected mean): the transition carries it on from there (flushCovariance)
    s_.correctWithReset(stack_dx_, calib_.gravity);
    x_lin_ = s_.x.imu;
    handleRejections(seen, any_accepted, others);
    // the other cameras' views of tags not yet in the state help decide their pose hypotheses, then cam0's views
    // bring them in
    // (not a tag taken out of the map until its views agree again, the view that took it out least of all: it
    // would come straight back)
    for (const auto& d : dets)
      if (const auto h = held_out_.find(d.id);
          h != held_out_.end() && h->second.removed_ns < t_ns_ && views_of.at(d.id) == 1 && probation(d)) {
        held_out_.erase(h);
        count[d.id] = 1;
      }
    auto out = [this](int id) { return held_out_.count(id) > 0; };
    for (const auto& d : other_dets)
      if (!known(d.id) && !out(d.id) && cornersUsable(d))
        tag_init_.observeOtherCamera(s_, d, sizeOf(d.id), secondary(d), lastGyro());
    for (const auto& d : dets)
      if (count[d.id] == 1 && !known(d.id) && !out(d.id)) newTag(d, other_dets);
    tag_init_.prune(s_, t_ns_);
    adaptNoiseScale();
  }
  checkCovariance(t_ns);
  last_frame_state_ = makeState();
}

}  // namespace tagvio
