#pragma once
/// @file geometry.hpp
/// SO(3) / SE(3) helpers on Eigen, Hamilton quaternions (Eigen's own convention).
///
/// Frames: a transform `T_a_b` maps points from frame b to frame a: `p_a = T_a_b * p_b`,
/// so names cancel: `T_world_imu * T_imu_cam = T_world_cam`.
///
/// Perturbation convention (the only one in tagvio), **right perturbation** on the local tangent space:
///
///   SO(3):  R [+] dtheta  = R * Exp(dtheta),           R2 [-] R1 = Log(R1^T R2)
///   Pose :  T [+] [dp; dtheta] = ( p + dp, R * Exp(dtheta) )   (product manifold R^3 x SO(3), *not* SE(3) Exp)
///           T2 [-] T1 = [ p2 - p1 ; Log(R1^T R2) ]
///   SE(3):  T [+]_se3 xi = T * Exp_se3(xi), xi = [rho; phi]   (offered for completeness, used by tests/eval)
///
/// Jacobians are derivatives with respect to these perturbations: for f: M -> N,
///   f(x [+] d) = f(x) [+] J d + O(|d|^2).
/// Right Jacobian Jr(phi): Exp(phi + d) = Exp(phi) Exp(Jr(phi) d) + O(|d|^2);  Jl(phi) = Jr(-phi).
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace tagvio {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat2 = Eigen::Matrix2d;
using Mat3 = Eigen::Matrix3d;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Quat = Eigen::Quaterniond;

/// Rigid transform T_a_b = (R_a_b, p_a_b) with p_a = R_a_b p_b + p_a_b.
struct Pose {
  Quat q = Quat::Identity();  ///< rotation R_a_b (unit Hamilton quaternion)
  Vec3 p = Vec3::Zero();      ///< translation: origin of b expressed in a [m]

  Pose() = default;
  Pose(const Quat& q_, const Vec3& p_) : q(q_.normalized()), p(p_) {}
  Pose(const Mat3& R, const Vec3& p_) : q(Quat(R).normalized()), p(p_) {}
  static Pose Identity() { return Pose(); }

  Mat3 R() const { return q.toRotationMatrix(); }
  Pose inverse() const;
  Pose operator*(const Pose& o) const;
  Vec3 operator*(const Vec3& x) const { return q * x + p; }
  Eigen::Matrix4d matrix() const;
  static Pose fromMatrix(const Eigen::Matrix4d& T);
};

/// Skew-symmetric matrix: hat(a) b = a x b.
Mat3 hat(const Vec3& w);
/// Inverse of hat for a skew-symmetric matrix.
Vec3 vee(const Mat3& W);

/// SO(3) exponential (Rodrigues), numerically safe near 0.
Mat3 expSO3(const Vec3& phi);
Quat expQuat(const Vec3& phi);
/// SO(3) logarithm, angle in [0, pi], safe near 0 and near pi.
Vec3 logSO3(const Mat3& R);
Vec3 logQuat(const Quat& q);
/// Right Jacobian of SO(3) and its inverse.
Mat3 rightJacobianSO3(const Vec3& phi);
Mat3 rightJacobianInvSO3(const Vec3& phi);
/// Left Jacobian of SO(3) and its inverse (Jl(phi) = Jr(-phi)).
Mat3 leftJacobianSO3(const Vec3& phi);
Mat3 leftJacobianInvSO3(const Vec3& phi);

/// SO(3) right-perturbation boxplus / boxminus.
Quat boxplus(const Quat& q, const Vec3& dtheta);
Vec3 boxminus(const Quat& q2, const Quat& q1);
/// Pose boxplus / boxminus on R^3 x SO(3); tangent order [dp; dtheta].
Pose boxplus(const Pose& T, const Vec6& d);
Vec6 boxminus(const Pose& T2, const Pose& T1);

/// SE(3) exponential / logarithm, tangent xi = [rho; phi].
Pose expSE3(const Vec6& xi);
Vec6 logSE3(const Pose& T);

/// Rotation that takes unit vector a onto unit vector b (minimal rotation).
Quat rotationBetween(const Vec3& a, const Vec3& b);

/// d(T * x)/d(T perturbation), 3x6 in the Pose tangent [dp; dtheta]: [ I, -R hat(x) ]. (d/dx is R.)
Eigen::Matrix<double, 3, 6> jacobianTransformPoint(const Pose& T, const Vec3& x);
/// d(T^-1)/d(T perturbation), 6x6, Pose tangent on both sides: [[-R^T, -hat(R^T p)], [0, -R]].
Mat6 jacobianInverse(const Pose& T);

}  // namespace tagvio
