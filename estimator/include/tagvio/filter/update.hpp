#pragma once
/// @file update.hpp
/// The EKF update as one small function over (P, H, r, R): gated on the NIS, no explicit inverse, and structured:
/// H is given by its nonzero column blocks, so the cost is O(n w m) for P H^T plus one symmetric rank-m downdate of
/// P, with no n x n temporary (docs/filter.md, "Update"); a frame's updates defer their downdates into one.
#include <vector>

#include <Eigen/Core>

namespace tagvio::ekf {

/// One nonzero block of a measurement Jacobian: rows 0..m-1, columns col .. col + H.cols() - 1 of the state.
struct JacobianBlock {
  int col = 0;
  Eigen::MatrixXd H;  ///< m x w
};

/// A measurement Jacobian (m x n) as the sum of its column blocks; columns no block names are zero.
using BlockJacobian = std::vector<JacobianBlock>;

/// H x for a state-sized vector x.
Eigen::VectorXd applyJacobian(const BlockJacobian& H, const Eigen::VectorXd& x);

/// H as a dense m x n matrix (for checks and tests; the update never forms it).
Eigen::MatrixXd denseJacobian(const BlockJacobian& H, int n);

struct KalmanResult {
  double nis = 0.0;       ///< r^T S^-1 r [-]
  bool accepted = false;  ///< NIS within the gate
  Eigen::VectorXd dx;     ///< correction K r (empty if rejected)
};

/// Gated Kalman update of the symmetric P (n x n) with H (m x n, by blocks), innovation r (m), noise Rm (m x m):
/// S = H P H^T + Rm = L L^T (Cholesky). If NIS = |L^-1 r|^2 > gate, P is not touched and accepted = false.
/// Else, with W = P H^T L^-T: dx = K r = W L^-1 r and P <- P - W W^T (= P - K S K^T, the Joseph form's value at
/// the optimal gain). Only P's lower triangle is read and written; with `mirror` it is then copied to the upper
/// one, so P stays exactly symmetric.
/// Throws RuntimeFailure if S is not positive definite or the NIS is not finite.
KalmanResult kalmanUpdate(Eigen::MatrixXd& P, const BlockJacobian& H, const Eigen::VectorXd& r,
                          const Eigen::MatrixXd& Rm, double gate, bool mirror = true);

/// A sequence of gated updates of one P, each seeing the covariance the ones before it left (the same NIS, gates
/// and corrections as calling kalmanUpdate in turn, to round-off), with their downdates deferred: the W of each
/// accepted update is kept, the next update's P H^T is P0 H^T - W_acc (W_acc^T H^T) (W_acc restricted to H's
/// columns), and P <- P - W_acc W_acc^T is applied as one rank-M product when the kept rows reach
/// `max_rows` and at apply(). One wide downdate costs the same multiply-adds as M/m narrow ones but runs at
/// matrix-product speed instead of one pass over P per update (docs/performance.md).
/// Only P's lower triangle is read and written.
class UpdateSequence {
 public:
  explicit UpdateSequence(Eigen::MatrixXd& P, Eigen::Index max_rows = kDefaultMaxRows);
  /// 4 tags' updates: the fastest on a 36-tag board (n = 450), where 8 rows (one update at a time) cost 1.17x as
  /// much and 128 rows 1.14x (the kept rows' correction of P H^T grows with their number)
  static constexpr Eigen::Index kDefaultMaxRows = 32;
  /// kalmanUpdate on the covariance the updates so far have left (P is not written until the deferred rows are
  /// applied)
  KalmanResult update(const BlockJacobian& H, const Eigen::VectorXd& r, const Eigen::MatrixXd& Rm, double gate);
  /// apply the kept downdates; with `mirror`, copy P's lower triangle to its upper one
  void apply(bool mirror = true);

 private:
  void applyRows();
  Eigen::MatrixXd& P_;
  Eigen::MatrixXd W_;  ///< n x capacity; its first rows_ columns are the kept W's
  Eigen::Index rows_ = 0, max_rows_;
};

/// Copy P's lower triangle to its upper one.
void mirrorLower(Eigen::MatrixXd& P);

}  // namespace tagvio::ekf
