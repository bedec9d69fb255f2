// New tags into the state: the single-view decision between the two IPPE hypotheses (tag_init.hpp; docs/filter.md,
// "New tags").
#include "tagvio/filter/tag_init.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>

#include <Eigen/Cholesky>

#include "tagvio/frontend/corner_prediction.hpp"

namespace tagvio::ekf {

void TagInitialiser::forget(int id) {
  hypotheses_.erase(id);
  views_.erase(id);
  seeds_.erase(id);
}

bool TagInitialiser::initialise(EkfState& s, const TagDetection& det, const Pose& C, const Mat6& Sigma,
                                double size, const Vec3& gyro) {
  augmentTag(s, det.id, C, Sigma, camera(s), size, noise_, gyro);
  forget(det.id);
  return true;
}

double TagInitialiser::viewCost(const Hypothesis& h, const TagDetection& det, double size, const CameraModel& cam,
                                const Pose& T_ref_imu, const Pose& T_imu_cam, const Mat6& J_E, const Mat6& P_xx,
                                const Mat6& P_ee, double s2, double* nis) {
  Vec8 z;
  Mat8x6 H_x, H_t, H_e;
  if (!predictCorners(cam, T_ref_imu, T_imu_cam, h.T_ref_tag, size, &z, &H_x, &H_t, &H_e)) {
    *nis = std::numeric_limits<double>::infinity();
    return 1e6;
  }
  H_e = (H_e * J_E).eval();
  Vec8 r;
  for (int i = 0; i < 4; ++i) r.segment<2>(2 * i) = det.corners_px[i] - z.segment<2>(2 * i);
  const Eigen::Matrix<double, 8, 8> S = H_x * P_xx * H_x.transpose() + H_t * h.cov * H_t.transpose() +
                                        H_e * P_ee * H_e.transpose() + s2 * Eigen::Matrix<double, 8, 8>::Identity();
  const Eigen::LLT<Eigen::Matrix<double, 8, 8>> llt(S);
  *nis = r.dot(llt.solve(r));
  return *nis + 2.0 * Eigen::Matrix<double, 8, 8>(llt.matrixL()).diagonal().array().log().sum();
}

bool TagInitialiser::observe(EkfState& s, int64_t t_ns, const TagDetection& det, double size, const Vec3& gyro,
                             const std::vector<std::pair<const TagDetection*, const SecondaryCamera*>>& others) {
  const double sigma_px = noise_.singleViewSigma((gyro - s.x.imu.bg).norm(), tagSidePx(det.corners_px));
  const CameraModel& cam = camera(s);
  const auto sols = solveTagPnp(det.corners_px, size, cam, sigma_px);
  if (sols.empty()) return false;
  // a tag whose single-view attitude is poorly determined (far, small, face-on) waits for a better view or for
  // the multi-view fit: its single-view PnP is far from Gaussian there
  if (attitudeSigma(sols[0].covariance) > opt_.max_rot_sigma) {
    return opt_.window_s > 0.0 && observeMultiView(s, t_ns, det, size, sols, sigma_px);
  }
  const double s2 = sigma_px * sigma_px;
  Mat6 J_X1, J_E1;
  const Pose XE = compose(s.x.imu.T_ref_imu, s.x.T_imu_cam(), &J_X1, &J_E1);
  // chi-square of a solution's own fit: 4 corners, sum of squared residuals = 4 rms^2; plus, for the other cameras'
  // views of the tag in this frame, their corners' squared errors under that solution, seen from there
  // (T_camk_tag = T_cam0_camk^-1 T_cam0_tag: the rig's calibration, not the IMU pose and its error)
  auto fitCost = [&](const PnpSolution& p) {
    double c = 4.0 * p.reprojection_rms_px * p.reprojection_rms_px / s2;
    for (const auto& [d, cam] : others) {
      Vec8 z;
      if (!predictCorners(cam->camera, Pose::Identity(), cam->T_cam0_cam, p.T_cam_tag, size, &z)) {
        c += 1e6;
        continue;
      }
      for (int i = 0; i < 4; ++i) c += (d->corners_px[i] - z.segment<2>(2 * i)).squaredNorm() / s2;
    }
    return c;
  };
  std::vector<PnpSolution> ranked = sols;
  if (ranked.size() == 2 && fitCost(ranked[1]) < fitCost(ranked[0])) std::swap(ranked[0], ranked[1]);
  // this view alone tells the two IPPE solutions apart (likelihood ratio > 1000): initialise now
  if (ranked.size() == 1 || fitCost(ranked[1]) - fitCost(ranked[0]) > kPnpDecisionChi2) {
    return initialise(s, det, ranked[0].T_cam_tag, ranked[0].covariance, size, gyro);
  }
  // tag pose hypotheses of this view, T_ref_tag = T_ref_imu * T_imu_cam * T_cam_tag, with the covariance of that
  // chain (IMU pose and, if estimated, extrinsics; cross terms with the state are not needed for the test)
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
    double nis = 0.0;
    h.cost += viewCost(h, det, size, cam, s.x.imu.T_ref_imu, s.x.T_imu_cam(), Mat6::Identity(), P_xx, P_ee, s2, &nis);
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
  return initialise(s, det, sols[pick].T_cam_tag, sols[pick].covariance, size, gyro);
}

void TagInitialiser::observeOtherCamera(const EkfState& s, const TagDetection& det, double size,
                                        const SecondaryCamera& other, const Vec3& gyro) {
  // a tag still between its two IPPE hypotheses: this camera's view of it scores them like a view of cam0 (the
  // decision comes in cam0's next view); a view neither explains is left out
  auto it = hypotheses_.find(det.id);
  if (it == hypotheses_.end()) return;
  const double sigma_px = noise_.singleViewSigma((gyro - s.x.imu.bg).norm(), tagSidePx(det.corners_px));
  const double s2 = sigma_px * sigma_px;
  Mat6 J_E0;
  const Pose E = compose(s.x.T_imu_cam(), other.T_cam0_cam, &J_E0);
  const Mat6 P_xx = s.P.topLeftCorner<6, 6>();
  const int e = s.x.extrinsicsIndex();
  const Mat6 P_ee = e >= 0 ? Mat6(s.P.block<6, 6>(e, e)) : Mat6::Zero();
  std::vector<double> cost;
  bool any_plausible = false;
  for (const Hypothesis& h : it->second) {
    double nis = 0.0;
    cost.push_back(viewCost(h, det, size, other.camera, s.x.imu.T_ref_imu, E, J_E0, P_xx, P_ee, s2, &nis));
    if (nis < gate_) any_plausible = true;
  }
  if (!any_plausible) return;
  for (size_t j = 0; j < cost.size(); ++j) it->second[j].cost += cost[j];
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

}  // namespace tagvio::ekf
