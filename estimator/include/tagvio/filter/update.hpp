#pragma once
/// @file update.hpp
/// The EKF update as one small function over (P, H, r, R): gated on the NIS, no explicit inverse, and structured:
/// H is given by its nonzero column blocks, so the cost is O(n w m) for P H^T plus one symmetric rank-m downdate of
/// P, with no n x n temporary (docs/filter.md, "Update").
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
/// one, so P stays exactly symmetric. A sequence of updates may pass mirror = false and call mirrorLower once
/// after the last (one pass over P instead of one per update).
/// Throws RuntimeFailure if S is not positive definite or the NIS is not finite.
KalmanResult kalmanUpdate(Eigen::MatrixXd& P, const BlockJacobian& H, const Eigen::VectorXd& r,
                          const Eigen::MatrixXd& Rm, double gate, bool mirror = true);

/// Copy P's lower triangle to its upper one.
void mirrorLower(Eigen::MatrixXd& P);

}  // namespace tagvio::ekf
