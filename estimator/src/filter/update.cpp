// The gated, structured Kalman update (update.hpp).
#include "tagvio/filter/update.hpp"

#include <cmath>

#include <Eigen/Cholesky>

#include "tagvio/core/errors.hpp"

namespace tagvio::ekf {

void mirrorLower(Eigen::MatrixXd& P) { P.triangularView<Eigen::StrictlyUpper>() = P.transpose(); }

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
                          const Eigen::MatrixXd& Rm, double gate, bool mirror) {
  KalmanResult res;
  const Eigen::Index n = P.rows(), m = r.size();
  // P H^T from the involved columns only, read from the lower triangle: rows above the block from the block's
  // rows (P symmetric), the diagonal block as self-adjoint, the rows below as they are
  Eigen::MatrixXd PHt = Eigen::MatrixXd::Zero(n, m);
  for (const auto& b : H) {
    const Eigen::Index c = b.col, w = b.H.cols(), below = n - c - w;
    if (c > 0) PHt.topRows(c).noalias() += P.block(c, 0, w, c).transpose() * b.H.transpose();
    PHt.middleRows(c, w).noalias() += P.block(c, c, w, w).selfadjointView<Eigen::Lower>() * b.H.transpose();
    if (below > 0) PHt.bottomRows(below).noalias() += P.block(c + w, c, below, w) * b.H.transpose();
  }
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
  if (mirror) mirrorLower(P);
  return res;
}

}  // namespace tagvio::ekf
