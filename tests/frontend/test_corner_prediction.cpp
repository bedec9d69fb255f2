// Corner prediction and pose composition: analytic Jacobians against numerical ones in the tangent convention of
// geometry.hpp, through a radial-tangential lens at an oblique view.
#include <gtest/gtest.h>

#include "tagvio/frontend/corner_prediction.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio {
namespace {

CameraModel radtanCamera() {
  CameraModel cam;
  cam.model = DistortionModel::RadTan;
  cam.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  return cam;
}

// a camera looking at a 12 cm tag from about 0.5 m, oblique, through a radial-tangential lens
struct ObliqueView {
  CameraModel cam = radtanCamera();
  Pose T_imu_cam{expQuat(Vec3(0.02, -0.01, 1.57)), Vec3(-0.02, -0.06, 0.01)};
  Pose T_ref_tag{expQuat(Vec3(0.3, 0.1, -0.2)), Vec3(0.1, 0.05, 0.0)};
  Pose T_ref_cam{expQuat(Vec3(M_PI, 0.0, 0.0)) * expQuat(Vec3(0.2, -0.1, 0.05)), Vec3(0.05, 0.1, 0.5)};
  Pose T_ref_imu = T_ref_cam * T_imu_cam.inverse();
  double size = 0.12;
};

TEST(CornerPrediction, CornerJacobiansMatchNumerical) {
  const ObliqueView v;
  const CameraModel& cam = v.cam;
  const Pose &T_imu_cam = v.T_imu_cam, &T_ref_tag = v.T_ref_tag, &T_ref_imu = v.T_ref_imu;
  const double size = v.size;
  Vec8 z;
  Mat8x6 Hi, Ht, He;
  ASSERT_TRUE(predictCorners(cam, T_ref_imu, T_imu_cam, T_ref_tag, size, &z, &Hi, &Ht, &He));
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(cam.inImage(z.segment<2>(2 * i)));
  const double eps = 1e-6;
  for (int k = 0; k < 6; ++k) {
    Vec6 d = Vec6::Zero();
    d(k) = eps;
    Vec8 zp, zm;
    predictCorners(cam, boxplus(T_ref_imu, d), T_imu_cam, T_ref_tag, size, &zp);
    predictCorners(cam, boxplus(T_ref_imu, Vec6(-d)), T_imu_cam, T_ref_tag, size, &zm);
    EXPECT_LT(((zp - zm) / (2 * eps) - Hi.col(k)).norm(), 1e-4 * (1 + Hi.col(k).norm())) << "imu " << k;
    predictCorners(cam, T_ref_imu, T_imu_cam, boxplus(T_ref_tag, d), size, &zp);
    predictCorners(cam, T_ref_imu, T_imu_cam, boxplus(T_ref_tag, Vec6(-d)), size, &zm);
    EXPECT_LT(((zp - zm) / (2 * eps) - Ht.col(k)).norm(), 1e-4 * (1 + Ht.col(k).norm())) << "tag " << k;
    predictCorners(cam, T_ref_imu, boxplus(T_imu_cam, d), T_ref_tag, size, &zp);
    predictCorners(cam, T_ref_imu, boxplus(T_imu_cam, Vec6(-d)), T_ref_tag, size, &zm);
    EXPECT_LT(((zp - zm) / (2 * eps) - He.col(k)).norm(), 1e-4 * (1 + He.col(k).norm())) << "extr " << k;
  }
  // the prediction is the projection of the tag corner through the transforms (independent composition)
  const Vec3 p_cam = (T_imu_cam.inverse() * T_ref_imu.inverse() * T_ref_tag) * tagCornerInTag(2, size);
  EXPECT_LT((cam.project(p_cam) - z.segment<2>(4)).norm(), 1e-9);
  // behind the camera
  const Pose behind = v.T_ref_cam * Pose(Quat::Identity(), Vec3(0, 0, 1.0));  // past the tag
  EXPECT_FALSE(predictCorners(cam, behind * T_imu_cam.inverse(), T_imu_cam, T_ref_tag, size, &z));
}

TEST(CornerPrediction, ComposeJacobiansMatchNumerical) {
  const Pose A(expQuat(Vec3(0.4, -0.3, 0.9)), Vec3(0.3, 0.2, -0.1));
  const Pose B(expQuat(Vec3(-0.2, 0.6, 0.1)), Vec3(-0.5, 0.1, 0.8));
  Mat6 JA, JB;
  const Pose C = compose(A, B, &JA, &JB);
  EXPECT_LT((C.matrix() - A.matrix() * B.matrix()).norm(), 1e-12);
  const double eps = 1e-6;
  for (int k = 0; k < 6; ++k) {
    Vec6 d = Vec6::Zero();
    d(k) = eps;
    const Vec6 na = (boxminus(boxplus(A, d) * B, C) - boxminus(boxplus(A, Vec6(-d)) * B, C)) / (2 * eps);
    const Vec6 nb = (boxminus(A * boxplus(B, d), C) - boxminus(A * boxplus(B, Vec6(-d)), C)) / (2 * eps);
    EXPECT_LT((na - JA.col(k)).norm(), 1e-8);
    EXPECT_LT((nb - JB.col(k)).norm(), 1e-8);
  }
}

}  // namespace
}  // namespace tagvio
