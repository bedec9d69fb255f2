#pragma once
/// @file update.hpp
/// The EKF update as one small function over (P, H, r, R): gated on the NIS, Joseph form, no explicit inverse.
#include <Eigen/Core>

namespace tagvio::ekf {

struct KalmanResult {
  double nis = 0.0;       ///< r^T S^-1 r [-]
  bool accepted = false;  ///< NIS within the gate
  Eigen::VectorXd dx;     ///< correction K r (empty if rejected)
};

/// Gated Kalman update of P (n x n) with H (m x n), innovation r (m), noise Rm (m x m): S = H P H^T + Rm (LLT).
/// If NIS > gate, P is not touched and accepted = false. Else P <- (I - KH) P (I - KH)^T + K Rm K^T (Joseph, as
/// two rank-m corrections), symmetrised, and dx = K r. Throws RuntimeFailure if S is not positive definite.
KalmanResult kalmanUpdate(Eigen::MatrixXd& P, const Eigen::MatrixXd& H, const Eigen::VectorXd& r,
                          const Eigen::MatrixXd& Rm, double gate);

}  // namespace tagvio::ekf
