// The gated Kalman update (update.hpp).
#include "tagvio/filter/update.hpp"

#include <cmath>

#include <Eigen/Cholesky>

#include "tagvio/core/errors.hpp"

namespace tagvio::ekf {

KalmanResult kalmanUpdate(Eigen::MatrixXd& P, const Eigen::MatrixXd& H, const Eigen::VectorXd& r,
                          const Eigen::MatrixXd& Rm, double gate) {
  KalmanResult res;
  const Eigen::MatrixXd PHt = P * H.transpose();
  Eigen::MatrixXd S = H * PHt + Rm;
  S = 0.5 * (S + S.transpose());
  const Eigen::LLT<Eigen::MatrixXd> llt(S);
  if (llt.info() != Eigen::Success) throw RuntimeFailure("EKF update: innovation covariance not positive definite");
  res.nis = llt.matrixL().solve(r).squaredNorm();
  if (!std::isfinite(res.nis)) throw RuntimeFailure("EKF update: NIS is not finite");
  if (res.nis > gate) return res;
  res.accepted = true;
  // K = P H^T S^-1 by solving S K^T = H P
  const Eigen::MatrixXd K = llt.solve(PHt.transpose()).transpose();
  res.dx = K * r;
  // Joseph form (I - KH) P (I - KH)^T + K R K^T as rank-m corrections: M = P - K (HP); P+ = M - (M H^T) K^T + K R K^T
  const Eigen::MatrixXd M = P - K * PHt.transpose();
  P = M - (M * H.transpose()) * K.transpose() + K * Rm * K.transpose();
  P = 0.5 * (P + P.transpose()).eval();
  return res;
}

}  // namespace tagvio::ekf
