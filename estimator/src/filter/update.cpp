// The gated, structured Kalman update (update.hpp).
#include "tagvio/filter/update.hpp"

#include <algorithm>
#include <cmath>
#include <string>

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
  UpdateSequence seq(P);
  KalmanResult res = seq.update(H, r, Rm, gate);
  if (res.accepted) seq.apply(mirror);  // (a gated update leaves P as it was)
  return res;
}

UpdateSequence::UpdateSequence(Eigen::MatrixXd& P, Eigen::Index max_rows) : P_(P), max_rows_(max_rows) {}

KalmanResult UpdateSequence::update(const BlockJacobian& H, const Eigen::VectorXd& r, const Eigen::MatrixXd& Rm,
                                    double gate) {
  KalmanResult res;
  const Eigen::Index n = P_.rows(), m = r.size();
  if (Rm.rows() != m || Rm.cols() != m) throw RuntimeFailure("EKF update: noise covariance of the wrong size");
  for (const auto& b : H)
    if (b.col < 0 || b.col + b.H.cols() > n || b.H.rows() != m)
      throw RuntimeFailure("EKF update: Jacobian block at column " + std::to_string(b.col) + " (" +
                           std::to_string(b.H.rows()) + " x " + std::to_string(b.H.cols()) +
                           ") does not fit the state (" + std::to_string(n) + ") and the residual (" +
                           std::to_string(m) + ")");
  // P H^T from the involved columns only, read from the lower triangle: rows above the block from the block's
  // rows (P symmetric), the diagonal block as self-adjoint, the rows below as they are
  Eigen::MatrixXd PHt = Eigen::MatrixXd::Zero(n, m);
  for (const auto& b : H) {
    const Eigen::Index c = b.col, w = b.H.cols(), below = n - c - w;
    if (c > 0) PHt.topRows(c).noalias() += P_.block(c, 0, w, c).transpose() * b.H.transpose();
    PHt.middleRows(c, w).noalias() += P_.block(c, c, w, w).selfadjointView<Eigen::Lower>() * b.H.transpose();
    if (below > 0) PHt.bottomRows(below).noalias() += P_.block(c + w, c, below, w) * b.H.transpose();
  }
  // minus what the kept downdates took: W_acc (W_acc^T H^T), W_acc^T H^T from H's columns of W_acc
  if (rows_ > 0) {
    Eigen::MatrixXd WtHt = Eigen::MatrixXd::Zero(rows_, m);
    for (const auto& b : H) WtHt.noalias() += W_.block(b.col, 0, b.H.cols(), rows_).transpose() * b.H.transpose();
    PHt.noalias() -= W_.leftCols(rows_) * WtHt;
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
  // W = P H^T L^-T (n x m), kept for the deferred downdate P <- P - W W^T
  if (W_.rows() != n || W_.cols() < rows_ + m) W_.conservativeResize(n, std::max(rows_ + m, max_rows_ + m));
  auto Wk = W_.middleCols(rows_, m);
  Wk = llt.matrixL().solve(PHt.transpose()).transpose();
  res.dx.noalias() = Wk * w;
  rows_ += m;
  if (rows_ >= max_rows_) applyRows();
  return res;
}

void UpdateSequence::applyRows() {
  if (rows_ == 0) return;
  P_.selfadjointView<Eigen::Lower>().rankUpdate(W_.leftCols(rows_), -1.0);
  rows_ = 0;
}

void UpdateSequence::apply(bool mirror) {
  applyRows();
  if (mirror) mirrorLower(P_);
}

}  // namespace tagvio::ekf
