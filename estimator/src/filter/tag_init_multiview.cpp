// Delayed initialisation of a far tag over a window of views against cloned IMU poses (tag_init.hpp; docs/filter.md,
// "New tags").
#include "tagvio/filter/tag_init.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/QR>

#include "tagvio/frontend/corner_prediction.hpp"

namespace tagvio::ekf {

bool TagInitialiser::observeMultiView(EkfState& s, int64_t t_ns, const TagDetection& det, double size,
                                      const std::vector<PnpSolution>& sols, double sigma_px) {
  // keep this view (its frame's IMU pose cloned into the state), drop those older than the window
  if (s.x.cloneIndex(t_ns) < 0) s.addClone(t_ns);
  std::vector<View>& views = views_[det.id];
  dropOldViews(views, t_ns);
  views.push_back({t_ns, det.corners_px});
  if (views.size() < 3) return false;
  const double s2 = sigma_px * sigma_px;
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
        if (!predictCorners(camera(s), s.x.clone(v.t_ns).T_ref_imu, T_imu_cam, T, size, &z, &H_x, &H_t)) return Fit{};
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
      if (step.norm() < 1e-7) break;  // [m, rad]: far below any tag's uncertainty
    }
    return f;
  };
  // seeds: the basins of the previous fit, warm; while fewer than the two basins of a planar pose are known, also
  // this view's IPPE solutions (a view may return only one), unless one lies in a basin found already (attitudes
  // within 2 deg are the same basin)
  const Pose XE = s.x.imu.T_ref_imu * T_imu_cam;
  std::vector<Pose> seeds = seeds_[det.id];
  if (seeds.size() < 2)
    for (const PnpSolution& p : sols) seeds.push_back(XE * p.T_cam_tag);
  const size_t n_previous = seeds_[det.id].size();
  std::vector<Fit> fits;
  for (size_t k = 0; k < seeds.size(); ++k) {
    const Pose& T0 = seeds[k];
    auto sameBasin = [](const Pose& a, const Pose& b) { return logQuat(a.q.inverse() * b.q).norm() < 0.035; };
    if (k >= n_previous &&
        std::any_of(fits.begin(), fits.end(), [&](const Fit& g) { return sameBasin(g.T, T0); }))
      continue;
    Fit f = fit(T0);
    if (!std::isfinite(f.cost)) continue;
    bool same = false;
    for (Fit& g : fits) {
      if (sameBasin(g.T, f.T)) {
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
  // P_tx = -A P, A = R1^-1 Q1^T H_x (the Q2 rows, information on the clones alone, are not used). H_x has columns
  // only at the views' clones and the extrinsics: it is kept as those k columns (`cols`), so the attitude test costs
  // O(k^2) and only an accepted tag pays the O(k n) cross-covariance.
  std::vector<int> cols;  // state column of each 6-column block of the compact H_x
  auto block = [&](int state_col) {
    for (size_t b = 0; b < cols.size(); ++b)
      if (cols[b] == state_col) return 6 * static_cast<int>(b);
    cols.push_back(state_col);
    return 6 * static_cast<int>(cols.size() - 1);
  };
  const int e = s.x.extrinsicsIndex();
  for (const View& v : views) block(s.x.cloneIndex(v.t_ns));
  if (e >= 0) block(e);
  const int k = 6 * static_cast<int>(cols.size());
  Eigen::MatrixXd Hx = Eigen::MatrixXd::Zero(m, k);
  Eigen::MatrixXd Ht(m, 6);
  Eigen::VectorXd r(m);
  for (size_t j = 0; j < views.size(); ++j) {
    const View& v = views[j];
    Vec8 z;
    Mat8x6 H_x, H_t, H_e;
    if (!predictCorners(camera(s), s.x.clone(v.t_ns).T_ref_imu, T_imu_cam, best.T, size, &z, &H_x, &H_t, &H_e))
      return false;
    const int row = 8 * static_cast<int>(j);
    Hx.block<8, 6>(row, block(s.x.cloneIndex(v.t_ns))) = H_x;
    if (e >= 0) Hx.block<8, 6>(row, block(e)) = H_e;
    Ht.middleRows<8>(row) = H_t;
    for (int i = 0; i < 4; ++i) r.segment<2>(row + 2 * i) = v.corners_px[i] - z.segment<2>(2 * i);
  }
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(Ht);
  const Eigen::MatrixXd Q1 = qr.householderQ() * Eigen::MatrixXd::Identity(m, 6);
  const Mat6 R1 = qr.matrixQR().topLeftCorner<6, 6>().triangularView<Eigen::Upper>();
  if (!(R1.diagonal().cwiseAbs().minCoeff() > 1e-12)) return false;
  const auto R1u = R1.triangularView<Eigen::Upper>();
  const Eigen::MatrixXd A = R1u.solve(Eigen::MatrixXd(Q1.transpose() * Hx));  // 6 x k
  // the white-noise least-squares optimum at the clones' means (one Gauss-Newton step from the basin's fit)
  const Vec6 dT = R1u.solve(Vec6(Q1.transpose() * r));
  const Pose T = tagvio::boxplus(best.T, dT);
  const Mat6 R1inv = R1u.solve(Mat6::Identity());
  // P restricted to the compact columns: its rows (k x n) and its k x k block
  Eigen::MatrixXd P_rows(k, n);
  for (size_t b = 0; b < cols.size(); ++b) P_rows.middleRows<6>(6 * static_cast<int>(b)) = s.P.middleRows<6>(cols[b]);
  Eigen::MatrixXd P_kk(k, k);
  for (size_t b = 0; b < cols.size(); ++b) P_kk.middleCols<6>(6 * static_cast<int>(b)) = P_rows.middleCols<6>(cols[b]);
  Mat6 P_tt = A * P_kk * A.transpose() + s2 * R1inv * R1inv.transpose();
  P_tt = 0.5 * (P_tt + P_tt.transpose()).eval();
  if (attitudeSigma(P_tt) > opt_.max_rot_sigma) return false;
  s.addTag(det.id, T, -A * P_rows, P_tt);
  forget(det.id);
  return true;
}

}  // namespace tagvio::ekf
