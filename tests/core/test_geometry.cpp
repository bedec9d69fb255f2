// property suites for SO(3), the R^3 x SO(3) pose manifold and SE(3), and every analytic Jacobian of geometry.hpp
// checked against central finite differences in the tangent space at the hard cases by name.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include <unsupported/Eigen/MatrixFunctions>

#include "tagvio/core/geometry.hpp"

namespace tagvio {
namespace {

constexpr double kPi = 3.14159265358979323846;

// a fixed generic unit axis (not aligned with any coordinate axis)
Vec3 genericAxis() { return Vec3(0.36, -0.48, 0.8).normalized(); }

// rotation vectors at the named hard cases: identity, 1e-8 rad, generic, near pi
std::vector<Vec3> hardRotationVectors() {
  const Vec3 a = genericAxis();
  return {Vec3::Zero(), 1e-8 * a, Vec3(0.3, -0.7, 1.1), (kPi - 1e-6) * a, (kPi - 1e-6) * Vec3::UnitX()};
}

// ---------------------------------------------------------------------------------------------------------------------
// group traits for the typed property suite

struct SO3Group {
  using Element = Quat;
  using Tangent = Vec3;
  static constexpr int kDim = 3;
  static Element exp(const Tangent& d) { return expQuat(d); }
  static Tangent log(const Element& x) { return logQuat(x); }
  static Element plus(const Element& x, const Tangent& d) { return boxplus(x, d); }
  static Tangent minus(const Element& a, const Element& b) { return boxminus(a, b); }
  static double distance(const Element& a, const Element& b) {
    return (a.toRotationMatrix() - b.toRotationMatrix()).norm();
  }
};

struct PoseGroup {  // R^3 x SO(3), tangent [dp; dtheta]
  using Element = Pose;
  using Tangent = Vec6;
  static constexpr int kDim = 6;
  static Element exp(const Tangent& d) { return boxplus(Pose::Identity(), d); }
  static Tangent log(const Element& x) { return boxminus(x, Pose::Identity()); }
  static Element plus(const Element& x, const Tangent& d) { return boxplus(x, d); }
  static Tangent minus(const Element& a, const Element& b) { return boxminus(a, b); }
  static double distance(const Element& a, const Element& b) { return (a.matrix() - b.matrix()).norm(); }
};

struct SE3Group {  // SE(3), tangent [rho; phi]
  using Element = Pose;
  using Tangent = Vec6;
  static constexpr int kDim = 6;
  static Element exp(const Tangent& d) { return expSE3(d); }
  static Tangent log(const Element& x) { return logSE3(x); }
  static Element plus(const Element& x, const Tangent& d) { return x * expSE3(d); }
  static Tangent minus(const Element& a, const Element& b) { return logSE3(b.inverse() * a); }
  static double distance(const Element& a, const Element& b) { return (a.matrix() - b.matrix()).norm(); }
};

template <class G>
class GroupProperties : public ::testing::Test {
 protected:
  using Tangent = typename G::Tangent;

  // tangent samples: the hard rotation cases (with a translation part for poses) plus seeded random ones
  std::vector<Tangent> samples() const {
    std::vector<Tangent> out;
    for (const Vec3& phi : hardRotationVectors()) out.push_back(make(Vec3(0.4, -1.2, 2.5), phi));
    std::mt19937 rng(12345);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (int k = 0; k < 200; ++k) {
      Vec3 axis(u(rng), u(rng), u(rng));
      axis.normalize();
      const double angle = (kPi - 1e-3) * std::abs(u(rng));
      out.push_back(make(Vec3(3 * u(rng), 3 * u(rng), 3 * u(rng)), angle * axis));
    }
    return out;
  }

  static Tangent make(const Vec3& t, const Vec3& phi) {
    Tangent d;
    if constexpr (G::kDim == 3) {
      d = phi;
    } else {
      d << t, phi;
    }
    return d;
  }
};

using Groups = ::testing::Types<SO3Group, PoseGroup, SE3Group>;
TYPED_TEST_SUITE(GroupProperties, Groups);

TYPED_TEST(GroupProperties, ExpOfLogIsIdentityMap) {
  for (const auto& d : this->samples()) {
    const auto X = TypeParam::exp(d);
    EXPECT_LT(TypeParam::distance(TypeParam::exp(TypeParam::log(X)), X), 1e-12);
  }
}

TYPED_TEST(GroupProperties, LogOfExpRecoversTangentBelowPi) {
  for (const auto& d : this->samples()) {
    EXPECT_LT((TypeParam::log(TypeParam::exp(d)) - d).norm(), 1e-9) << d.transpose();
  }
}

TYPED_TEST(GroupProperties, MinusSelfIsZero) {
  for (const auto& d : this->samples()) {
    const auto X = TypeParam::exp(d);
    EXPECT_LT(TypeParam::minus(X, X).norm(), 1e-14);
  }
}

TYPED_TEST(GroupProperties, PlusZeroIsSelf) {
  for (const auto& d : this->samples()) {
    const auto X = TypeParam::exp(d);
    EXPECT_LT(TypeParam::distance(TypeParam::plus(X, TypeParam::Tangent::Zero()), X), 1e-14);
  }
}

TYPED_TEST(GroupProperties, PlusThenMinusRecoversIncrement) {
  const auto s = this->samples();
  for (size_t k = 0; k + 1 < s.size(); ++k) {
    const auto X = TypeParam::exp(s[k]);
    const auto& d = s[k + 1];
    EXPECT_LT((TypeParam::minus(TypeParam::plus(X, d), X) - d).norm(), 1e-9) << d.transpose();
  }
}

// ---------------------------------------------------------------------------------------------------------------------
// SO(3) against independent references (Eigen's AngleAxis, closed-form rotation by pi)

TEST(SO3, ExpMatchesAngleAxis) {
  for (const Vec3& phi : hardRotationVectors()) {
    const double theta = phi.norm();
    const Mat3 ref = theta > 0 ? Mat3(Eigen::AngleAxisd(theta, phi / theta)) : Mat3::Identity();
    EXPECT_LT((expSO3(phi) - ref).norm(), 1e-15);
  }
}

TEST(SO3, LogNearPiMatchesAngleAxis) {
  const Vec3 a = genericAxis();
  for (const double eps : {1e-6, 1e-9, 1e-12}) {
    const Mat3 R(Eigen::AngleAxisd(kPi - eps, a));
    const Vec3 phi = logSO3(R);
    EXPECT_NEAR(phi.norm(), kPi - eps, 1e-13) << "eps " << eps;
    EXPECT_LT((phi.normalized() - a).norm(), 1e-9) << "eps " << eps;
  }
}

TEST(SO3, LogAtExactlyPiGivesAxisUpToSign) {
  // R = 2 a a^T - I is the rotation by pi about a
  for (const Vec3& a : {genericAxis(), Vec3(Vec3::UnitX()), Vec3(Vec3::UnitY()), Vec3(Vec3::UnitZ())}) {
    const Mat3 R = 2.0 * a * a.transpose() - Mat3::Identity();
    const Vec3 phi = logSO3(R);
    EXPECT_NEAR(phi.norm(), kPi, 1e-12);
    EXPECT_NEAR(std::abs(phi.normalized().dot(a)), 1.0, 1e-12);
    EXPECT_LT((expSO3(phi) - R).norm(), 1e-12);
  }
}

TEST(SO3, HatVeeRoundTripAndCrossProduct) {
  const Vec3 a(0.3, -2.0, 1.5), b(-0.7, 0.1, 4.0);
  EXPECT_LT((vee(hat(a)) - a).norm(), 1e-15);
  EXPECT_LT((hat(a) * b - a.cross(b)).norm(), 1e-14);
  EXPECT_LT((hat(a) + hat(a).transpose()).norm(), 1e-15);
}

TEST(SO3, RotationBetweenIncludingAntiparallel) {
  const Vec3 a = genericAxis();
  for (const Vec3& b : {Vec3(Vec3::UnitZ()), Vec3(-a), Vec3(a), Vec3(Vec3(1, 2, -3).normalized())}) {
    EXPECT_LT((rotationBetween(a, b) * a - b).norm(), 1e-12);
  }
}

// ---------------------------------------------------------------------------------------------------------------------
// poses and SE(3)

TEST(Pose, ComposeInverseAndMatrixAgree) {
  const Pose A(expQuat(Vec3(0.3, -0.7, 1.1)), Vec3(1, 2, 3));
  const Pose B(expQuat(Vec3(-2.0, 0.4, 0.2)), Vec3(-0.5, 0.25, 4));
  EXPECT_LT(((A * B).matrix() - A.matrix() * B.matrix()).norm(), 1e-14);
  EXPECT_LT((A.inverse().matrix() - A.matrix().inverse()).norm(), 1e-14);
  EXPECT_LT(((A * A.inverse()).matrix() - Eigen::Matrix4d::Identity()).norm(), 1e-14);
  EXPECT_LT((Pose::fromMatrix(A.matrix()).matrix() - A.matrix()).norm(), 1e-15);
  const Vec3 x(0.5, -1, 2);
  EXPECT_LT((A * x - (A.matrix() * x.homogeneous()).head<3>()).norm(), 1e-14);
}

TEST(SE3, ExpMatchesMatrixExponentialOfTwist) {
  for (const Vec3& phi : hardRotationVectors()) {
    Vec6 xi;
    xi << 0.4, -1.2, 2.5, phi;
    Eigen::Matrix4d twist = Eigen::Matrix4d::Zero();
    twist.topLeftCorner<3, 3>() = hat(phi);
    twist.topRightCorner<3, 1>() = xi.head<3>();
    const Eigen::Matrix4d ref = twist.exp();
    EXPECT_LT((expSE3(xi).matrix() - ref).norm(), 1e-12) << phi.transpose();
  }
}

// ---------------------------------------------------------------------------------------------------------------------
// jacobians against central finite differences, step h in the tangent

constexpr double kH = 1e-7;
constexpr double kJacTol = 1e-7;

TEST(Jacobians, RightJacobian) {
  // Exp(phi + d) = Exp(phi) Exp(Jr d)
  for (const Vec3& phi : hardRotationVectors()) {
    Mat3 num;
    for (int j = 0; j < 3; ++j) {
      const Vec3 e = kH * Vec3::Unit(j);
      num.col(j) = (boxminus(expQuat(phi + e), expQuat(phi)) - boxminus(expQuat(phi - e), expQuat(phi))) / (2 * kH);
    }
    EXPECT_LT((rightJacobianSO3(phi) - num).norm(), kJacTol) << phi.transpose();
  }
}

TEST(Jacobians, RightJacobianInverse) {
  // Log(Exp(phi) Exp(d)) = phi + Jr^-1 d
  for (const Vec3& phi : hardRotationVectors()) {
    Mat3 num;
    for (int j = 0; j < 3; ++j) {
      const Vec3 e = kH * Vec3::Unit(j);
      num.col(j) = (logQuat(expQuat(phi) * expQuat(e)) - logQuat(expQuat(phi) * expQuat(-e))) / (2 * kH);
    }
    EXPECT_LT((rightJacobianInvSO3(phi) - num).norm(), kJacTol) << phi.transpose();
    EXPECT_LT((rightJacobianInvSO3(phi) * rightJacobianSO3(phi) - Mat3::Identity()).norm(), 1e-12);
  }
}

TEST(Jacobians, LeftJacobian) {
  // Exp(phi + d) = Exp(Jl d) Exp(phi)
  for (const Vec3& phi : hardRotationVectors()) {
    const Quat R = expQuat(phi);
    Mat3 num;
    for (int j = 0; j < 3; ++j) {
      const Vec3 e = kH * Vec3::Unit(j);
      num.col(j) = (logQuat(expQuat(phi + e) * R.conjugate()) - logQuat(expQuat(phi - e) * R.conjugate())) / (2 * kH);
    }
    EXPECT_LT((leftJacobianSO3(phi) - num).norm(), kJacTol) << phi.transpose();
  }
}

TEST(Jacobians, LeftJacobianInverse) {
  // Log(Exp(d) Exp(phi)) = phi + Jl^-1 d
  for (const Vec3& phi : hardRotationVectors()) {
    Mat3 num;
    for (int j = 0; j < 3; ++j) {
      const Vec3 e = kH * Vec3::Unit(j);
      num.col(j) = (logQuat(expQuat(e) * expQuat(phi)) - logQuat(expQuat(-e) * expQuat(phi))) / (2 * kH);
    }
    EXPECT_LT((leftJacobianInvSO3(phi) - num).norm(), kJacTol) << phi.transpose();
    EXPECT_LT((leftJacobianInvSO3(phi) * leftJacobianSO3(phi) - Mat3::Identity()).norm(), 1e-12);
  }
}

TEST(Jacobians, TransformPoint) {
  const Vec3 x(0.5, -1.5, 2.0);
  for (const Vec3& phi : hardRotationVectors()) {
    const Pose T(expQuat(phi), Vec3(1, -2, 0.5));
    Eigen::Matrix<double, 3, 6> num;
    for (int j = 0; j < 6; ++j) {
      const Vec6 e = kH * Vec6::Unit(j);
      num.col(j) = (boxplus(T, e) * x - boxplus(T, -e) * x) / (2 * kH);
    }
    EXPECT_LT((jacobianTransformPoint(T, x) - num).norm(), kJacTol) << phi.transpose();
  }
}

TEST(Jacobians, PoseInverse) {
  for (const Vec3& phi : hardRotationVectors()) {
    const Pose T(expQuat(phi), Vec3(1, -2, 0.5));
    const Pose Ti = T.inverse();
    Mat6 num;
    for (int j = 0; j < 6; ++j) {
      const Vec6 e = kH * Vec6::Unit(j);
      num.col(j) = (boxminus(boxplus(T, e).inverse(), Ti) - boxminus(boxplus(T, -e).inverse(), Ti)) / (2 * kH);
    }
    EXPECT_LT((jacobianInverse(T) - num).norm(), kJacTol) << phi.transpose();
  }
}

}  // namespace
}  // namespace tagvio
