// The gated, structured Kalman update (update.hpp).
#include "tagvio/filter/update.hpp"

#include <cmath>

#include <Eigen/Cholesky>

#include "tagvio/core/errors.hpp"

namespace tagvio::ekf {

Eigen::VectorXd applyJacobian(const BlockJacobian& H, const Eigen::VectorXd& x) {
  Eigen::VectorXd y = Eigen::VectorXd::Zero(H.empty() ? 0 : H.front().H.rows());
  for (const auto& b : H) y.noalias() += b.H * x.segment(b.col, b.H.cols());
  return y;
}

Eigen::MatrixXd denseJacobian(const BlockJacobian& H, int n) {
  Eigen::MatrixXd D = Eigen::MatrixXd::Zero(H.empty() ? 0 : H.front().H.rows(), n);
  for (const auto& b : H) D.middleCols(b.col, b.H.cols()) += b.H;
  return D;
}

KalmanResult kalmanUpdate(Eigen::MatrixXd& P, const BlockJacobian& H, const Eigen::VectorXd& r,
                          const Eigen::MatrixXd& Rm, double gate) {
  KalmanResult res;
  const Eigen::Index n = P.rows(), m = r.size();
  // P H^T from the involved columns only
  Eigen::MatrixXd PHt = Eigen::MatrixXd::Zero(n, m);
  for (const auto& b : H) PHt.noalias() += P.middleCols(b.col, b.H.cols()) * b.H.transpose();
  Eigen::MatrixXd S = Rm;
  for (const auto& b : H) S.noalias() += b.H * PHt.middleRows(b.col, b.H.cols());
  S = 0.5 * (S + S.transpose()).eval();
  const Eigen::LLT<Eigen::MatrixXd> llt(S);
  if (llt.info() != Eigen::Success) throw RuntimeFailure("EKF update: innovation covariance not positive definite");
  const Eigen::VectorXd w = llt.matrixL().solve(r);
  res.nis = w.squaredNorm();
  if (!std::isfinite(res.nis)) throw RuntimeFailure("EKF update: NIS is not finite");
  if (res.nis > gate) return res;
  res.accepted = true;
  // W^T = L^-1 (P H^T)^T (m x n)
  const Eigen::MatrixXd Wt = llt.matrixL().solve(PHt.transpose());
  res.dx.noalias() = Wt.transpose() * w;
  P.selfadjointView<Eigen::Lower>().rankUpdate(Wt.transpose(), -1.0);
  P.triangularView<Eigen::StrictlyUpper>() = P.transpose();
  return res;
}

}  // namespace tagvio::ekf
