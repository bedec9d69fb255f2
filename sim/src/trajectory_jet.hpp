#pragma once
/// @file trajectory_jet.hpp
/// Private to tagvio::sim: forward-mode jets in one variable (time) carrying a value and its first three exact
/// time derivatives. Trajectories are written once as ordinary formulas on jets; velocity, acceleration, jerk,
/// angular rate and angular acceleration then follow by the chain and Leibniz rules, exactly (no differencing).
#include <array>
#include <cmath>

#include "tagvio/core/geometry.hpp"
#include "tagvio/sim/trajectory.hpp"

namespace tagvio::sim::detail {

/// f(t) with d[k] = d^k f / dt^k, k = 0..3.
struct Jet {
  std::array<double, 4> d{0.0, 0.0, 0.0, 0.0};
  Jet() = default;
  explicit Jet(double c) : d{c, 0.0, 0.0, 0.0} {}
  Jet(double a, double b, double c, double e) : d{a, b, c, e} {}
  /// the independent variable t itself
  static Jet variable(double t) { return Jet(t, 1.0, 0.0, 0.0); }
  double value() const { return d[0]; }
};

inline Jet operator+(const Jet& a, const Jet& b) {
  return Jet(a.d[0] + b.d[0], a.d[1] + b.d[1], a.d[2] + b.d[2], a.d[3] + b.d[3]);
}
inline Jet operator-(const Jet& a, const Jet& b) {
  return Jet(a.d[0] - b.d[0], a.d[1] - b.d[1], a.d[2] - b.d[2], a.d[3] - b.d[3]);
}
inline Jet operator-(const Jet& a) { return Jet(-a.d[0], -a.d[1], -a.d[2], -a.d[3]); }
inline Jet operator*(double s, const Jet& a) { return Jet(s * a.d[0], s * a.d[1], s * a.d[2], s * a.d[3]); }
inline Jet operator*(const Jet& a, double s) { return s * a; }
inline Jet operator+(const Jet& a, double s) { return Jet(a.d[0] + s, a.d[1], a.d[2], a.d[3]); }
inline Jet operator+(double s, const Jet& a) { return a + s; }
inline Jet operator-(const Jet& a, double s) { return a + (-s); }
inline Jet operator-(double s, const Jet& a) { return (-a) + s; }

// leibniz rule up to the third derivative
inline Jet operator*(const Jet& u, const Jet& v) {
  const auto& a = u.d;
  const auto& b = v.d;
  return Jet(a[0] * b[0], a[1] * b[0] + a[0] * b[1], a[2] * b[0] + 2.0 * a[1] * b[1] + a[0] * b[2],
             a[3] * b[0] + 3.0 * a[2] * b[1] + 3.0 * a[1] * b[2] + a[0] * b[3]);
}

/// g(u(t)) given g and its first three derivatives at u(t) (Faa di Bruno up to order 3).
inline Jet compose(const Jet& u, double g0, double g1, double g2, double g3) {
  const double u1 = u.d[1], u2 = u.d[2], u3 = u.d[3];
  return Jet(g0, g1 * u1, g2 * u1 * u1 + g1 * u2, g3 * u1 * u1 * u1 + 3.0 * g2 * u1 * u2 + g1 * u3);
}

inline Jet sin(const Jet& u) {
  const double s = std::sin(u.d[0]), c = std::cos(u.d[0]);
  return compose(u, s, c, -s, -c);
}
inline Jet cos(const Jet& u) {
  const double s = std::sin(u.d[0]), c = std::cos(u.d[0]);
  return compose(u, c, -s, -c, s);
}
inline Jet sqrt(const Jet& u) {
  const double x = u.d[0], r = std::sqrt(x);
  return compose(u, r, 0.5 / r, -0.25 / (r * x), 0.375 / (r * x * x));
}
inline Jet reciprocal(const Jet& u) {
  const double x = u.d[0], i = 1.0 / x;
  return compose(u, i, -i * i, 2.0 * i * i * i, -6.0 * i * i * i * i);
}
inline Jet operator/(const Jet& a, const Jet& b) { return a * reciprocal(b); }

/// 3-vector of jets.
struct JetVec3 {
  std::array<Jet, 3> c;
  JetVec3() = default;
  JetVec3(const Jet& x, const Jet& y, const Jet& z) : c{x, y, z} {}
  explicit JetVec3(const Vec3& v) : c{Jet(v.x()), Jet(v.y()), Jet(v.z())} {}
  const Jet& operator[](int i) const { return c[static_cast<size_t>(i)]; }
  Jet& operator[](int i) { return c[static_cast<size_t>(i)]; }
  /// k-th time derivative as a plain vector
  Vec3 deriv(int k) const {
    return Vec3(c[0].d[static_cast<size_t>(k)], c[1].d[static_cast<size_t>(k)], c[2].d[static_cast<size_t>(k)]);
  }
};

inline JetVec3 operator+(const JetVec3& a, const JetVec3& b) { return JetVec3(a[0] + b[0], a[1] + b[1], a[2] + b[2]); }
inline JetVec3 operator-(const JetVec3& a, const JetVec3& b) { return JetVec3(a[0] - b[0], a[1] - b[1], a[2] - b[2]); }
inline JetVec3 operator*(const Jet& s, const JetVec3& a) { return JetVec3(s * a[0], s * a[1], s * a[2]); }
/// a constant direction scaled by a jet
inline JetVec3 operator*(const Jet& s, const Vec3& v) { return JetVec3(s * v.x(), s * v.y(), s * v.z()); }
inline Jet dot(const JetVec3& a, const JetVec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline JetVec3 cross(const JetVec3& a, const JetVec3& b) {
  return JetVec3(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]);
}
inline JetVec3 normalized(const JetVec3& a) { return reciprocal(sqrt(dot(a, a))) * a; }

/// 3x3 matrix of jets, row-major m[r][c].
struct JetMat3 {
  std::array<std::array<Jet, 3>, 3> m;
  static JetMat3 fromColumns(const JetVec3& x, const JetVec3& y, const JetVec3& z) {
    JetMat3 r;
    for (int i = 0; i < 3; ++i) {
      r.m[static_cast<size_t>(i)] = {x[i], y[i], z[i]};
    }
    return r;
  }
  static JetMat3 constant(const Mat3& a) {
    JetMat3 r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r.m[static_cast<size_t>(i)][static_cast<size_t>(j)] = Jet(a(i, j));
    return r;
  }
  const Jet& operator()(int i, int j) const { return m[static_cast<size_t>(i)][static_cast<size_t>(j)]; }
  Jet& operator()(int i, int j) { return m[static_cast<size_t>(i)][static_cast<size_t>(j)]; }
  /// k-th time derivative as a plain matrix
  Mat3 deriv(int k) const {
    Mat3 r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r(i, j) = (*this)(i, j).d[static_cast<size_t>(k)];
    return r;
  }
};

inline JetMat3 operator*(const JetMat3& a, const JetMat3& b) {
  JetMat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = a(i, 0) * b(0, j) + a(i, 1) * b(1, j) + a(i, 2) * b(2, j);
  return r;
}
inline JetVec3 operator*(const JetMat3& a, const JetVec3& v) {
  JetVec3 r;
  for (int i = 0; i < 3; ++i) r[i] = a(i, 0) * v[0] + a(i, 1) * v[1] + a(i, 2) * v[2];
  return r;
}

/// elementary rotations about the coordinate axes by a jet angle
inline JetMat3 rotX(const Jet& a) {
  const Jet c = cos(a), s = sin(a);
  JetMat3 r = JetMat3::constant(Mat3::Identity());
  r(1, 1) = c; r(1, 2) = -s;
  r(2, 1) = s; r(2, 2) = c;
  return r;
}
inline JetMat3 rotY(const Jet& a) {
  const Jet c = cos(a), s = sin(a);
  JetMat3 r = JetMat3::constant(Mat3::Identity());
  r(0, 0) = c; r(0, 2) = s;
  r(2, 0) = -s; r(2, 2) = c;
  return r;
}
inline JetMat3 rotZ(const Jet& a) {
  const Jet c = cos(a), s = sin(a);
  JetMat3 r = JetMat3::constant(Mat3::Identity());
  r(0, 0) = c; r(0, 1) = -s;
  r(1, 0) = s; r(1, 1) = c;
  return r;
}

/// Rotation R_world_body from a quaternion jet (w, x, y, z), normalising it (the jet need not be unit).
inline JetMat3 rotationFromQuaternion(const Jet& w0, const Jet& x0, const Jet& y0, const Jet& z0) {
  const Jet inv = reciprocal(sqrt(w0 * w0 + x0 * x0 + y0 * y0 + z0 * z0));
  const Jet w = inv * w0, x = inv * x0, y = inv * y0, z = inv * z0;
  JetMat3 r;
  r(0, 0) = 1.0 - 2.0 * (y * y + z * z); r(0, 1) = 2.0 * (x * y - w * z); r(0, 2) = 2.0 * (x * z + w * y);
  r(1, 0) = 2.0 * (x * y + w * z); r(1, 1) = 1.0 - 2.0 * (x * x + z * z); r(1, 2) = 2.0 * (y * z - w * x);
  r(2, 0) = 2.0 * (x * z - w * y); r(2, 1) = 2.0 * (y * z + w * x); r(2, 2) = 1.0 - 2.0 * (x * x + y * y);
  return r;
}

/// Body-frame rates of R(t): omega = vee(R^T dR), alpha = d/dt omega = vee(dR^T dR + R^T d2R),
/// jerk of rotation (d alpha / dt) = vee(d2R^T dR + 2 dR^T d2R + R^T d3R) (skew parts taken).
struct BodyRates {
  Vec3 omega, alpha, alpha_dot;
};
inline Vec3 veeSkewPart(const Mat3& a) {
  return 0.5 * Vec3(a(2, 1) - a(1, 2), a(0, 2) - a(2, 0), a(1, 0) - a(0, 1));
}
inline BodyRates bodyRates(const JetMat3& R) {
  const Mat3 r0 = R.deriv(0), r1 = R.deriv(1), r2 = R.deriv(2), r3 = R.deriv(3);
  BodyRates b;
  b.omega = veeSkewPart(r0.transpose() * r1);
  b.alpha = veeSkewPart(r1.transpose() * r1 + r0.transpose() * r2);
  b.alpha_dot = veeSkewPart(r2.transpose() * r1 + 2.0 * r1.transpose() * r2 + r0.transpose() * r3);
  return b;
}

}  // namespace tagvio::sim::detail


namespace tagvio::sim::detail {

/// Sample of the IMU frame from jets of its position and orientation in world.
inline TrajectorySample sampleFromJets(double t, const JetVec3& p_world_imu, const JetMat3& R_world_imu) {
  TrajectorySample s;
  s.t = t;
  s.T_world_imu = Pose(Mat3(R_world_imu.deriv(0)), p_world_imu.deriv(0));
  s.v_world = p_world_imu.deriv(1);
  s.a_world = p_world_imu.deriv(2);
  const BodyRates rates = bodyRates(R_world_imu);
  s.omega_imu = rates.omega;
  s.alpha_imu = rates.alpha;
  return s;
}

}  // namespace tagvio::sim::detail
