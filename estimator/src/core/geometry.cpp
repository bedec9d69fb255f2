#include "tagvio/core/geometry.hpp"

#include <cmath>

namespace tagvio {
namespace {

// below this angle [rad] the trigonometric coefficients are evaluated by their Taylor series
// (the omitted terms are O(theta^6) ~ 1e-18).
constexpr double kSmallAngle = 1e-3;

// coefficients of Jr(phi) = I - a K + b K^2, K = hat(phi), theta = |phi|:
// a = (1 - cos theta) / theta^2, b = (theta - sin theta) / theta^3.
void jacobianCoeffs(double theta, double* a, double* b) {
  const double t2 = theta * theta;
  if (theta < kSmallAngle) {
    *a = 0.5 - t2 / 24.0 + t2 * t2 / 720.0;
    *b = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0;
  } else {
    *a = (1.0 - std::cos(theta)) / t2;
    *b = (theta - std::sin(theta)) / (t2 * theta);
  }
}

// coefficient of Jr^-1(phi) = I + K/2 + c K^2: c = 1/theta^2 - cot(theta/2) / (2 theta).
// cot(theta/2) stays finite at pi (it is 0 there), so this is safe on [0, 2 pi).
double inverseJacobianCoeff(double theta) {
  const double t2 = theta * theta;
  if (theta < kSmallAngle) return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0;
  const double half = 0.5 * theta;
  return 1.0 / t2 - std::cos(half) / (2.0 * theta * std::sin(half));
}

}  // namespace

Pose Pose::inverse() const {
  Pose out;
  out.q = q.conjugate();
  out.p = -(out.q * p);
  return out;
}

Pose Pose::operator*(const Pose& o) const {
  Pose out;
  out.q = (q * o.q).normalized();
  out.p = q * o.p + p;
  return out;
}

Eigen::Matrix4d Pose::matrix() const {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = R();
  T.topRightCorner<3, 1>() = p;
  return T;
}

Pose Pose::fromMatrix(const Eigen::Matrix4d& T) {
  return Pose(Mat3(T.topLeftCorner<3, 3>()), Vec3(T.topRightCorner<3, 1>()));
}

Mat3 hat(const Vec3& w) {
  Mat3 W;
  W << 0.0, -w.z(), w.y(),
       w.z(), 0.0, -w.x(),
      -w.y(), w.x(), 0.0;
  return W;
}

Vec3 vee(const Mat3& W) { return Vec3(W(2, 1), W(0, 2), W(1, 0)); }

Quat expQuat(const Vec3& phi) {
  // q = (cos(theta/2), sin(theta/2)/theta * phi), the scale by its series near 0
  const double theta = phi.norm();
  const double half = 0.5 * theta;
  double scale;
  if (theta < kSmallAngle) {
    const double t2 = theta * theta;
    scale = 0.5 - t2 / 48.0 + t2 * t2 / 3840.0;
  } else {
    scale = std::sin(half) / theta;
  }
  Quat q(std::cos(half), scale * phi.x(), scale * phi.y(), scale * phi.z());
  return q.normalized();
}

Mat3 expSO3(const Vec3& phi) { return expQuat(phi).toRotationMatrix(); }

Vec3 logQuat(const Quat& q_in) {
  // pick the hemisphere w >= 0 so the angle is in [0, pi]
  Quat q = q_in.normalized();
  if (q.w() < 0.0) q.coeffs() = -q.coeffs();
  const Vec3 v = q.vec();
  const double n = v.norm();
  const double w = q.w();
  // theta = 2 atan2(n, w); atan2 keeps relative accuracy both for tiny n and for w -> 0 (angle -> pi)
  double scale;
  if (n < 1e-12) {
    scale = 2.0 / w * (1.0 - n * n / (3.0 * w * w));
  } else {
    scale = 2.0 * std::atan2(n, w) / n;
  }
  return scale * v;
}

Vec3 logSO3(const Mat3& R) {
  // Eigen's matrix -> quaternion conversion (Shepperd's method) is accurate at every angle, including pi
  return logQuat(Quat(R));
}

Mat3 rightJacobianSO3(const Vec3& phi) {
  double a, b;
  jacobianCoeffs(phi.norm(), &a, &b);
  const Mat3 K = hat(phi);
  return Mat3::Identity() - a * K + b * K * K;
}

Mat3 rightJacobianInvSO3(const Vec3& phi) {
  const double c = inverseJacobianCoeff(phi.norm());
  const Mat3 K = hat(phi);
  return Mat3::Identity() + 0.5 * K + c * K * K;
}

Mat3 leftJacobianSO3(const Vec3& phi) { return rightJacobianSO3(-phi); }

Mat3 leftJacobianInvSO3(const Vec3& phi) { return rightJacobianInvSO3(-phi); }

Quat boxplus(const Quat& q, const Vec3& dtheta) { return (q * expQuat(dtheta)).normalized(); }

Vec3 boxminus(const Quat& q2, const Quat& q1) { return logQuat(q1.conjugate() * q2); }

Pose boxplus(const Pose& T, const Vec6& d) {
  Pose out;
  out.p = T.p + d.head<3>();
  out.q = boxplus(T.q, Vec3(d.tail<3>()));
  return out;
}

Vec6 boxminus(const Pose& T2, const Pose& T1) {
  Vec6 d;
  d.head<3>() = T2.p - T1.p;
  d.tail<3>() = boxminus(T2.q, T1.q);
  return d;
}

Pose expSE3(const Vec6& xi) {
  // T = (Exp(phi), Jl(phi) rho)
  const Vec3 rho = xi.head<3>();
  const Vec3 phi = xi.tail<3>();
  Pose out;
  out.q = expQuat(phi);
  out.p = leftJacobianSO3(phi) * rho;
  return out;
}

Vec6 logSE3(const Pose& T) {
  const Vec3 phi = logQuat(T.q);
  Vec6 xi;
  xi.head<3>() = leftJacobianInvSO3(phi) * T.p;
  xi.tail<3>() = phi;
  return xi;
}

Quat rotationBetween(const Vec3& a, const Vec3& b) {
  // Eigen handles the anti-parallel case by picking an axis orthogonal to a
  Quat q;
  q.setFromTwoVectors(a, b);
  return q.normalized();
}

Eigen::Matrix<double, 3, 6> jacobianTransformPoint(const Pose& T, const Vec3& x) {
  // (p + dp) + R Exp(dtheta) x = T x + dp - R hat(x) dtheta + O(|d|^2)
  Eigen::Matrix<double, 3, 6> J;
  const Mat3 R = T.R();
  J.leftCols<3>().setIdentity();
  J.rightCols<3>() = -R * hat(x);
  return J;
}

Mat6 jacobianInverse(const Pose& T) {
  // (R Exp(dtheta))^T = R^T Exp(-R dtheta);  -(R Exp(dtheta))^T (p + dp) = -R^T p - R^T dp - hat(R^T p) dtheta
  const Mat3 R = T.R();
  const Vec3 RTp = R.transpose() * T.p;
  Mat6 J = Mat6::Zero();
  J.topLeftCorner<3, 3>() = -R.transpose();
  J.topRightCorner<3, 3>() = -hat(RTp);
  J.bottomRightCorner<3, 3>() = -R;
  return J;
}

}  // namespace tagvio
