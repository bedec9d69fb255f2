// New tags into the state (tag_init.hpp; docs/filter.md, "New tags").
#include "tagvio/filter/tag_init.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>

#include <Eigen/Cholesky>
#include <Eigen/QR>

#include "tagvio/frontend/corner_prediction.hpp"

namespace tagvio::ekf {

namespace {
// RMS attitude sigma of a 6x6 pose covariance [rad]
double rotSigma(const Mat6& P) { return std::sqrt(P.bottomRightCorner<3, 3>().trace() / 3.0); }
}  // namespace

bool tagPnpPose(const TagDetection& det, double size, const CameraModel& cam, double sigma_px, double ambiguity_px,
                bool unambiguous_only, Pose* T_cam_tag, Mat6* cov) {
  const auto sols = solveTagPnp(det.corners_px, size, cam, sigma_px);
  if (sols.empty()) return false;
  if (unambiguous_only && sols.size() > 1) {
    // the other IPPE solution must be less likely by a factor 1000: its chi-square (sum of squared residuals
    // = 4 rms^2, rms over the 4 corners of |r_i|) exceeds the better one's by chi2_2(0.999) = 13.82
    const double d2 = sols[1].reprojection_rms_px * sols[1].reprojection_rms_px -
                      sols[0].reprojection_rms_px * sols[0].reprojection_rms_px;
    if (4.0 * std::abs(d2) / (sigma_px * sigma_px) < kPnpDecisionChi2) return false;
  }
  size_t best = 0;
  if (sols.size() > 1 && std::abs(sols[1].reprojection_rms_px - sols[0].reprojection_rms_px) < ambiguity_px) {
    // ambiguous: take the solution whose face normal points more towards the camera
    auto facing = [](const PnpSolution& s) { return -s.T_cam_tag.R().col(2).dot(s.T_cam_tag.p.normalized()); };
    if (facing(sols[1]) > facing(sols[0])) best = 1;
  }
  *T_cam_tag = sols[best].T_cam_tag;
  *cov = sols[best].covariance;
  return true;
}

void augmentTag(EkfState& s, int id, const Pose& C, const Mat6& Sigma, const CameraModel& cam, double size,
                const CornerNoiseModel& noise, double rate) {
  // T_ref_tag = (T_ref_imu * T_imu_cam) * T_cam_tag and its Jacobians
  Mat6 J_X1, J_E1, J_XE, J_C;
  const Pose XE = compose(s.x.imu.T_ref_imu, s.x.T_imu_cam(), &J_X1, &J_E1);
  const Pose T = compose(XE, C, &J_XE, &J_C);
  const int n = s.dim();
  // the new block's error as a linear function of the state's errors, e_T = A e_x + J_C e_C(noise)
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(6, n);
  A.leftCols<6>() = J_XE * J_X1;
  if (const int e = s.x.extrinsicsIndex(); e >= 0) A.middleCols<6>(e) = J_XE * J_E1;
  Mat6 Sigma_C = Sigma;
  Vec8 z;
  Mat8x6 J;
  if (noise.gaussMarkov() && predictCorners(cam, Pose(), Pose(), C, size, &z, nullptr, &J)) {
    // the view's corner error is Q c + Q_s g + n, so its PnP error is -G (Q c + Q_s g + n) with
    // G = (J^T J)^-1 J^T (J: the corners w.r.t. T_cam_tag): the block enters correlated with the offsets, or the
    // next views (same offsets, decayed) would read as independent confirmations of it
    const Eigen::Matrix<double, 6, 8> G = (J.transpose() * J).ldlt().solve(J.transpose());
    const Eigen::Matrix<double, 8, 6> Q = cornerModeBasis(z, J);
    if (const int o = s.x.tagOffsetIndex(id); o >= 0) A.middleCols<6>(o) = -J_C * G * Q;
    if (const int g = s.x.sharedOffsetIndex(); g >= 0) A.middleCols<3>(g) = -J_C * G * Q.leftCols<3>();
    Sigma_C = G * noise.whiteCovariance(Q, rate) * G.transpose();
  }
  // augmentation: P_tx = A P, P_tt = A P A^T + J_C Sigma_C J_C^T
  const Eigen::MatrixXd Cx = A * s.P;
  const Mat6 P_tt = Cx * A.transpose() + J_C * Sigma_C * J_C.transpose();
  s.addTag(id, T, Cx, P_tt);
}

namespace {
// X = A * C^-1 * E^-1 and its Jacobians w.r.t. A (tag), C (T_cam_tag), E (T_imu_cam)
Pose poseChain(const Pose& A, const Pose& C, const Pose& E, Mat6* J_A, Mat6* J_C, Mat6* J_E) {
  Mat6 J_A1, J_Ci, J_AC, J_Ei;
  const Pose ACi = compose(A, C.inverse(), &J_A1, &J_Ci);
  const Pose X = compose(ACi, E.inverse(), &J_AC, &J_Ei);
  if (J_A) *J_A = J_AC * J_A1;
  if (J_C) *J_C = J_AC * J_Ci * jacobianInverse(C);
  if (J_E) *J_E = J_Ei * jacobianInverse(E);
  return X;
}
}  // namespace

Pose imuPoseFromTag(const Pose& T_ref_tag, const Pose& T_cam_tag, const Pose& T_imu_cam, const Mat6& Sigma,
                    Mat6* covariance) {
  Mat6 J_C;
  const Pose X = poseChain(T_ref_tag, T_cam_tag, T_imu_cam, nullptr, &J_C, nullptr);
  if (covariance) *covariance = J_C * Sigma * J_C.transpose();
  return X;
}

void seedImuPoseFromTag(EkfState& s, int id, const Pose& A, const Pose& C, const Mat6& Sigma) {
  Mat6 J_A, J_C, J_E;
  s.x.imu.T_ref_imu = poseChain(A, C, s.x.T_imu_cam(), &J_A, &J_C, &J_E);
  Eigen::MatrixXd Jx = Eigen::MatrixXd::Zero(6, s.dim());
  if (const int o = s.x.tagIndex(id); o >= 0) Jx.middleCols<6>(o) = J_A;
  if (const int e = s.x.extrinsicsIndex(); e >= 0) Jx.middleCols<6>(e) = J_E;
  // Jx has no pose columns, so P stays positive definite
  const Eigen::MatrixXd Cx = Jx * s.P;
  s.P.topRows<6>() = Cx;
  s.P.leftCols<6>() = Cx.transpose();
  s.P.topLeftCorner<6, 6>() = Cx * Jx.transpose() + J_C * Sigma * J_C.transpose();
}

void TagInitialiser::forget(int id) {
  hypotheses_.erase(id);
  views_.erase(id);
  seeds_.erase(id);
}

bool TagInitialiser::initialise(EkfState& s, const TagDetection& det, const Pose& C, const Mat6& Sigma,
                                double size, double rate) {
  augmentTag(s, det.id, C, Sigma, cam_, size, noise_, rate);
  forget(det.id);
  return true;
}

bool TagInitialiser::observe(EkfState& s, int64_t t_ns, const TagDetection& det, double size, double rate) {
  sigma_px_ = noise_.singleViewSigma(rate);
  const auto sols = solveTagPnp(det.corners_px, size, cam_, sigma_px_);
  if (sols.empty()) return false;
  // a tag whose single-view attitude is poorly determined (far, small, face-on) waits for a better view or for
  // the multi-view fit: its single-view PnP is far from Gaussian there
  if (rotSigma(sols[0].covariance) > opt_.max_rot_sigma) {
    return opt_.window_s > 0.0 && observeMultiView(s, t_ns, det, size, sols);
  }
  const double s2 = sigma_px_ * sigma_px_;
  // chi-square of a solution's own fit: 4 corners, sum of squared residuals = 4 rms^2
  auto fitCost = [&](const PnpSolution& p) { return 4.0 * p.reprojection_rms_px * p.reprojection_rms_px / s2; };
  // this view alone tells the two IPPE solutions apart (likelihood ratio > 1000): initialise now
  if (sols.size() == 1 || fitCost(sols[1]) - fitCost(sols[0]) > kPnpDecisionChi2) {
    return initialise(s, det, sols[0].T_cam_tag, sols[0].covariance, size, rate);
  }
  // tag pose hypotheses of this view, T_ref_tag = T_ref_imu * T_imu_cam * T_cam_tag, with the covariance of that
  // chain (IMU pose and, if estimated, extrinsics; cross terms with the state are not needed for the test)
  Mat6 J_X1, J_E1;
  const Pose XE = compose(s.x.imu.T_ref_imu, s.x.T_imu_cam(), &J_X1, &J_E1);
  const Mat6 P_xx = s.P.topLeftCorner<6, 6>();
  const int e = s.x.extrinsicsIndex();
  const Mat6 P_ee = e >= 0 ? Mat6(s.P.block<6, 6>(e, e)) : Mat6::Zero();
  auto hypothesis = [&](const PnpSolution& p) {
    Mat6 J_XE, J_C;
    Hypothesis h;
    h.T_ref_tag = compose(XE, p.T_cam_tag, &J_XE, &J_C);
    const Mat6 J_X = J_XE * J_X1, J_E = J_XE * J_E1;
    h.cov = J_X * P_xx * J_X.transpose() + J_E * P_ee * J_E.transpose() + J_C * p.covariance * J_C.transpose();
    h.cost = fitCost(p);
    return h;
  };
  auto it = hypotheses_.find(det.id);
  if (it == hypotheses_.end()) {
    hypotheses_[det.id] = {hypothesis(sols[0]), hypothesis(sols[1])};
    return false;
  }
  // score each stored hypothesis on this view: -2 log likelihood of the corners, S = H_x P_xx H_x^T +
  // H_t P_h H_t^T (+ extrinsics) + sigma_px^2 I (the hypothesis' correlation with the current pose is ignored,
  // which over-states S alike for both)
  std::vector<Hypothesis>& hyps = it->second;
  bool any_plausible = false;
  for (Hypothesis& h : hyps) {
    Vec8 z;
    Mat8x6 H_x, H_t, H_e;
    if (!predictCorners(cam_, s.x.imu.T_ref_imu, s.x.T_imu_cam(), h.T_ref_tag, size, &z, &H_x, &H_t, &H_e)) {
      h.cost += 1e6;
      continue;
    }
    Vec8 r;
    for (int i = 0; i < 4; ++i) r.segment<2>(2 * i) = det.corners_px[i] - z.segment<2>(2 * i);
    const Eigen::Matrix<double, 8, 8> S = H_x * P_xx * H_x.transpose() + H_t * h.cov * H_t.transpose() +
                                          H_e * P_ee * H_e.transpose() + s2 * Eigen::Matrix<double, 8, 8>::Identity();
    const Eigen::LLT<Eigen::Matrix<double, 8, 8>> llt(S);
    const double nis = r.dot(llt.solve(r));
    const double logdet = 2.0 * Eigen::Matrix<double, 8, 8>(llt.matrixL()).diagonal().array().log().sum();
    h.cost += nis + logdet;
    if (nis < gate_) any_plausible = true;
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
  return initialise(s, det, sols[pick].T_cam_tag, sols[pick].covariance, size, rate);
}

void TagInitialiser::dropOldViews(std::vector<View>& views, int64_t t_ns) const {
  const int64_t window_ns = static_cast<int64_t>(opt_.window_s * 1e9);
  views.erase(std::remove_if(views.begin(), views.end(), [&](const View& v) { return t_ns - v.t_ns > window_ns; }),
              views.end());
}

void TagInitialiser::prune(EkfState& s, int64_t t_ns) {
  if (s.x.clones().empty() && views_.empty()) return;
  std::set<int64_t> used;
  for (auto it = views_.begin(); it != views_.end();) {
    auto& views = it->second;
    dropOldViews(views, t_ns);
    for (const View& v : views) used.insert(v.t_ns);
    it = views.empty() ? views_.erase(it) : std::next(it);
  }
  s.pruneClones([&](int64_t t) { return used.count(t) > 0; });
}

bool TagInitialiser::observeMultiView(EkfState& s, int64_t t_ns, const TagDetection& det, double size,
                                      const std::vector<PnpSolution>& sols) {
  // keep this view (its frame's IMU pose cloned into the state), drop those older than the window
  if (s.x.cloneIndex(t_ns) < 0) s.addClone(t_ns);
  std::vector<View>& views = views_[det.id];
  dropOldViews(views, t_ns);
  views.push_back({t_ns, det.corners_px});
  if (views.size() < 3) return false;
  const double s2 = sigma_px_ * sigma_px_;
  const int n = s.dim();
  const Pose& T_imu_cam = s.x.T_imu_cam();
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
      for (const View& v : views) {
        Vec8 z;
        Mat8x6 H_x, H_t;
        if (!predictCorners(cam_, s.x.clone(v.t_ns).T_ref_imu, T_imu_cam, T, size, &z, &H_x, &H_t)) return Fit{};
        Vec8 r;
        for (int i = 0; i < 4; ++i) r.segment<2>(2 * i) = v.corners_px[i] - z.segment<2>(2 * i);
        const int c = s.x.cloneIndex(v.t_ns);
        const Eigen::Matrix<double, 8, 8> R =
            H_x * s.P.block<6, 6>(c, c) * H_x.transpose() + s2 * Eigen::Matrix<double, 8, 8>::Identity();
        const Eigen::LLT<Eigen::Matrix<double, 8, 8>> lr(R);
        const Mat8x6 W = lr.solve(H_t);
        H += H_t.transpose() * W;
        g += W.transpose() * r;
        cost += r.dot(lr.solve(r));
      }
      f.T = T;
      f.cost = cost;
      const Vec6 step = H.ldlt().solve(g);
      if (!step.allFinite()) return Fit{};
      T = tagvio::boxplus(T, step);
      if (step.norm() < 1e-9) break;
    }
    return f;
  };
  // seeds: this view's IPPE solutions and the basins of the previous fit (a view may return only one solution)
  const Pose XE = s.x.imu.T_ref_imu * T_imu_cam;
  std::vector<Pose> seeds;
  for (const PnpSolution& p : sols) seeds.push_back(XE * p.T_cam_tag);
  for (const Pose& T : seeds_[det.id]) seeds.push_back(T);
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
  seeds_[det.id].clear();
  for (const Fit& f : fits) seeds_[det.id].push_back(f.T);
  const Fit& best = fits.front();
  const int m = 8 * static_cast<int>(views.size());
  // plausible (RMS whitened residual below 3) and unambiguous (likelihood ratio of the two basins > 1000)
  if (best.cost > 9.0 * m) return false;
  if (fits.size() > 1 && fits[1].cost - best.cost <= kPnpDecisionChi2) return false;

  // delayed initialisation against the clones: r = H_x e_x + H_t e_T + n stacked over the views (n white at the
  // single-view sigma: the corner offsets of the Gauss-Markov model are not carried back to the clones' frames); with
  // H_t = Q1 R1 (QR), the Q1 rows give e_T = -R1^-1 Q1^T (H_x e_x + n): P_tt = A P A^T + sigma^2 (R1^T R1)^-1,
  // P_tx = -A P, A = R1^-1 Q1^T H_x (the Q2 rows, information on the clones alone, are not used)
  Eigen::MatrixXd Hx = Eigen::MatrixXd::Zero(m, n);
  Eigen::MatrixXd Ht(m, 6);
  Eigen::VectorXd r(m);
  const int e = s.x.extrinsicsIndex();
  for (size_t k = 0; k < views.size(); ++k) {
    const View& v = views[k];
    Vec8 z;
    Mat8x6 H_x, H_t, H_e;
    if (!predictCorners(cam_, s.x.clone(v.t_ns).T_ref_imu, T_imu_cam, best.T, size, &z, &H_x, &H_t, &H_e))
      return false;
    const int row = 8 * static_cast<int>(k);
    Hx.block<8, 6>(row, s.x.cloneIndex(v.t_ns)) = H_x;
    if (e >= 0) Hx.block<8, 6>(row, e) = H_e;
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
  const Pose T = tagvio::boxplus(best.T, dT);
  const Mat6 R1inv = R1u.solve(Mat6::Identity());
  const Eigen::MatrixXd AP = A * s.P;
  Mat6 P_tt = AP * A.transpose() + s2 * R1inv * R1inv.transpose();
  P_tt = 0.5 * (P_tt + P_tt.transpose()).eval();
  if (rotSigma(P_tt) > opt_.max_rot_sigma) return false;
  s.addTag(det.id, T, -AP, P_tt);
  forget(det.id);
  return true;
}

}  // namespace tagvio::ekf
