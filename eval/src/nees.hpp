#pragma once
// e^T P^-1 e by Cholesky (NaN if P is not positive definite): the NEES of an error e with covariance P.
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/Core>

namespace tagvio::eval {

template <int D>
double nees(const Eigen::Matrix<double, D, 1>& e, const Eigen::Matrix<double, D, D>& P) {
  Eigen::LLT<Eigen::Matrix<double, D, D>> llt(P);
  if (llt.info() != Eigen::Success) return std::numeric_limits<double>::quiet_NaN();
  return e.dot(llt.solve(e));
}

}  // namespace tagvio::eval
