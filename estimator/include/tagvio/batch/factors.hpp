#pragma once
/// @file factors.hpp
/// The Ceres pieces of the batch refinement (refine.hpp): the pose manifold in tagvio's one perturbation
/// convention, the tag-corner reprojection factor and the IMU preintegration factor.
///
/// Parameter blocks:
///   pose       7 doubles [p_x p_y p_z q_x q_y q_z q_w] (Eigen's quaternion order), T_a_b = (R(q), p), with
///              PoseManifold: x [+] [dp; dθ] = (p + dp, R Exp(dθ)) (geometry.hpp), so Ceres' tangent-space
///              covariances are tagvio's pose covariances;
///   speed_bias 9 doubles [v (in ref) [m/s]; b_g [rad/s]; b_a [m/s^2]] of a keyframe;
///   gravity    3 doubles, the unit direction of g_ref (ceres::SphereManifold<3>), scaled by |g| in the factor;
///   intrinsics CameraModel::intrinsics() [fx fy cx cy distortion...];
///   offsets    a tag's corner offsets along its image modes, kTagOffsetModes doubles [px].
#include <array>

#include <ceres/ceres.h>

#include "tagvio/batch/preintegration.hpp"
#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/geometry.hpp"
#include "tagvio/core/sensor.hpp"

namespace tagvio::batch {

/// Pose block <-> Pose.
Pose poseFromBlock(const double* x);
void poseToBlock(const Pose& T, double* x);

/// R^3 x SO(3) with the right perturbation of geometry.hpp. Minus is Plus's inverse, and MinusJacobian the
/// pseudo-inverse of PlusJacobian (an analytic factor's ambient Jacobian is its tangent Jacobian times it).
class PoseManifold final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 7; }
  int TangentSize() const override { return 6; }
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override;
  bool PlusJacobian(const double* x, double* jacobian) const override;
  bool Minus(const double* y, const double* x, double* y_minus_x) const override;
  bool MinusJacobian(const double* x, double* jacobian) const override;
};

/// The 6x7 map from a tangent Jacobian to an ambient one for a pose block at x (PoseManifold::MinusJacobian).
Eigen::Matrix<double, 6, 7> poseTangentToAmbient(const double* x);

/// A tag's corner offsets: shift u, shift v, scale and rotation along its image modes (cornerModeBasis, columns 0-3),
/// the per-tag offsets of the filter's Gauss-Markov corner model, held constant over a recording [px].
constexpr int kTagOffsetModes = 4;

/// One detected tag's 4 corners (8 residuals) against their prediction (corner_prediction.hpp) plus the tag's corner
/// offsets, whitened by the view's corner sigma [px]. Blocks: T_ref_imu (pose), T_ref_tag (pose), T_imu_cam (pose),
/// intrinsics, the tag's offsets (kTagOffsetModes). The offsets' Jacobian is the mode basis; the basis' own change
/// with the poses is left out (second order: offsets of hundredths of a pixel). A corner predicted behind the
/// camera makes the evaluation fail (Ceres then shortens the step).
class TagCornersFactor final : public ceres::CostFunction {
 public:
  /// `camera`: model and distortion (its intrinsics come from the block); `size` the tag's edge [m].
  TagCornersFactor(const CameraModel& camera, const std::array<Vec2, 4>& corners_px, double size, double sigma_px);
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override;

 private:
  CameraModel camera_;
  Eigen::Matrix<double, 8, 1> z_;
  double size_;
  double inv_sigma_;
};

/// The zero-mean prior of a tag's corner offsets: residual c_j / sigma_j.
class TagOffsetPrior final : public ceres::SizedCostFunction<kTagOffsetModes, kTagOffsetModes> {
 public:
  explicit TagOffsetPrior(const std::array<double, kTagOffsetModes>& sigma_px) : sigma_(sigma_px) {}
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override;

 private:
  std::array<double, kTagOffsetModes> sigma_;
};

/// The preintegrated IMU between keyframes i and j (15 residuals: [r_θ; r_v; r_p; r_bg; r_ba]) whitened by the
/// preintegration covariance and the bias random walk over dt. Blocks: pose_i, speed_bias_i, pose_j, speed_bias_j,
/// gravity direction.
struct ImuFactor {
  ImuFactor(const ImuPreintegration& pre, double gravity);

  template <typename T>
  bool operator()(const T* pose_i, const T* sb_i, const T* pose_j, const T* sb_j, const T* g_dir, T* residuals) const;

  /// An autodiff Ceres cost function of it.
  static ceres::CostFunction* create(const ImuPreintegration& pre, double gravity);

  ImuPreintegration pre;
  double gravity;
  Eigen::Matrix<double, 15, 15> sqrt_info;  ///< upper-triangular U with U^T U = covariance^-1
};

}  // namespace tagvio::batch
