#pragma once
/// @file pnp.hpp
/// Camera pose from known points: single square tag (both planar-ambiguity solutions, IPPE) and general PnP.
/// Used by the EKF to initialise new tags and by evaluation as the "no IMU" baseline.
///
/// Tag frame: x right, y up, z out of the face; corner i (AprilTag p[i], see sensor.hpp) at
/// (-s,-s,0), (+s,-s,0), (+s,+s,0), (-s,+s,0) with s = size/2.
///
/// Residual of corner i: r_i = cam.project(T_cam_tag * X_i) - u_i (raw distorted pixels). Solutions are refined by
/// Gauss-Newton on these residuals; the covariance is sigma_px^2 (J^T J)^-1 with J the analytic 2N x 6 Jacobian
/// at the solution, in the right-perturbation tangent [dp; dtheta] of T_cam_tag (see geometry.hpp):
///   T_cam_tag [+] d = (p + dp, R Exp(dtheta)),  dp in the camera frame.
#include <array>
#include <optional>
#include <vector>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/geometry.hpp"

namespace tagvio {

/// One PnP solution.
struct PnpSolution {
  Pose T_cam_tag;                       ///< object (tag / board) pose in the camera frame [m]
  double reprojection_rms_px = 0.0;     ///< sqrt(mean over points of |r_i|^2) [px]
  Mat6 covariance = Mat6::Identity();   ///< of T_cam_tag, tangent [dp [m]; dtheta [rad]], sigma_px^2 (J^T J)^-1
};

/// Corner i (0..3) of a square tag of edge `size` [m] in the tag frame [m]. Throws ConfigError for i outside 0..3.
Vec3 tagCornerInTag(int i, double size);

/// Both IPPE solutions for one square tag, each refined by Gauss-Newton on the distorted-pixel reprojection error,
/// sorted by increasing reprojection RMS. Two solutions that refine to the same pose are merged, so the result
/// holds 1 or 2 entries, or none. A candidate is dropped if it puts a corner behind the camera or shows the tag's
/// back face (tag +z not pointing towards the camera), so a mirrored corner order yields no solution.
/// Degenerate corners (collinear) may still return solutions: gate on reprojection_rms_px.
/// `corners_px`: raw image pixels, corner i as in tagCornerInTag, OpenCV pixel convention.
/// `tag_size`: outer edge of the black border [m]; `sigma_px`: corner noise standard deviation [px].
/// Throws ConfigError if tag_size <= 0 or sigma_px <= 0.
std::vector<PnpSolution> solveTagPnp(const std::array<Vec2, 4>& corners_px, double tag_size, const CameraModel& cam,
                                     double sigma_px);

/// General PnP over N >= 4 points (e.g. every corner of an AprilGrid): SQPnP on undistorted normalised points,
/// then Gauss-Newton (Levenberg-Marquardt damped) on the distorted-pixel reprojection error.
/// `pts_obj` are object points [m] in the object ("tag") frame, `px` their raw image pixels.
/// Returns std::nullopt with fewer than 4 points, if the solver fails, or if a point ends up behind the camera.
/// Throws ConfigError if the two vectors differ in size or sigma_px <= 0.
std::optional<PnpSolution> solvePointsPnp(const std::vector<Vec3>& pts_obj, const std::vector<Vec2>& px,
                                          const CameraModel& cam, double sigma_px);

/// Gauss-Newton refinement of a pose on the distorted-pixel reprojection error (used by both solvers, exposed for the
/// filter and for tests). Returns the refined solution (covariance and RMS at the result); `iterations` caps the
/// number of steps. Points behind the camera make the result's rms infinite.
PnpSolution refinePnp(const Pose& T_init, const std::vector<Vec3>& pts_obj, const std::vector<Vec2>& px,
                      const CameraModel& cam, double sigma_px, int iterations = 20);

}  // namespace tagvio
