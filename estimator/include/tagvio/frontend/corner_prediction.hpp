#pragma once
/// @file corner_prediction.hpp
/// Where a tag's four corners appear in the image, with analytic Jacobians in the tangent convention of
/// geometry.hpp (T [+] [dp; dθ] = (p + dp, R Exp(dθ))). Used by the filter's tag measurement, by PnP-based
/// initialisation and by the evaluation; every Jacobian is checked numerically in tests/frontend.
#include <Eigen/Core>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/geometry.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio {

/// The 4 corners stacked (u0 v0 u1 v1 u2 v2 u3 v3) [px].
using Vec8 = Eigen::Matrix<double, 8, 1>;
/// Jacobian of the 8 corner coordinates w.r.t. one pose tangent [dp; dθ].
using Mat8x6 = Eigen::Matrix<double, 8, 6>;

/// Corners of a tag of edge `size` [m] at T_ref_tag seen from an IMU at T_ref_imu with camera T_imu_cam:
///   p_cam = T_imu_cam^-1 * T_ref_imu^-1 * T_ref_tag * tagCornerInTag(i, size),  z_i = cam.project(p_cam)
/// (distortion included: raw image pixels), and the Jacobians w.r.t. the three poses and the camera's intrinsics
/// vector (CameraModel::intrinsics(), 8 x numIntrinsics()) (each may be null).
/// Returns false if a corner is not in front of the camera (z < 1 cm).
bool predictCorners(const CameraModel& cam, const Pose& T_ref_imu, const Pose& T_imu_cam, const Pose& T_ref_tag,
                    double size, Vec8* z, Mat8x6* H_imu = nullptr, Mat8x6* H_tag = nullptr,
                    Mat8x6* H_extr = nullptr, Eigen::Matrix<double, 8, Eigen::Dynamic>* H_intr = nullptr);

/// Orthonormal basis (8x6, columns) of a tag's rigid image modes at predicted corners z [px] with tag Jacobian
/// H_tag (predictCorners): columns 0..2 the common shift in u, in v and the radial scale (each corner along the unit
/// vector from the centroid of z to it), Gram-Schmidt in that order; columns 3..5 the rotation columns of H_tag
/// (about the tag's own x, y, z) with those removed, Gram-Schmidt in that order. The two directions of the 8
/// corner coordinates it leaves out are the non-rigid ones. Continuous in z and H_tag, so coordinates in it keep
/// their meaning from frame to frame. A degenerate column (zero after the projection) is left zero.
Eigen::Matrix<double, 8, 6> cornerModeBasis(const Vec8& z, const Mat8x6& H_tag);

/// C = A * B and its Jacobians d C / d A, d C / d B (6x6, pose tangents; each may be null).
Pose compose(const Pose& A, const Pose& B, Mat6* JA = nullptr, Mat6* JB = nullptr);

}  // namespace tagvio
