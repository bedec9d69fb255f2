#pragma once
/// @file states.hpp
/// Trajectory samples shared by the estimator's outputs, the simulator's ground truth and the evaluation:
/// a true IMU state in the simulator's `world` frame, an estimated one in the workspace frame `ref`, and a tag pose.
#include <cstdint>
#include <string>

#include "tagvio/core/geometry.hpp"

namespace tagvio {

/// One ground-truth sample of the IMU frame, simulator world frame.
struct GtState {
  int64_t t_ns = 0;
  Pose T_world_imu;
  Vec3 v_world = Vec3::Zero();   ///< [m/s]
  Vec3 omega_imu = Vec3::Zero(); ///< body rate in imu [rad/s] (NaN if the ground truth has none)
  Vec3 bg = Vec3::Zero();        ///< true gyro bias [rad/s]
  Vec3 ba = Vec3::Zero();        ///< true accel bias [m/s^2]
};

/// One estimate of the IMU state in `ref`, with its covariance blocks.
struct EstState {
  int64_t t_ns = 0;
  Pose T_ref_imu;
  Vec3 v_ref = Vec3::Zero();
  Vec3 omega_imu = Vec3::Zero();
  Vec3 bg = Vec3::Zero(), ba = Vec3::Zero();
  Vec3 g_ref = Vec3::Zero();     ///< gravity in ref [m/s^2] (zero when the source of the estimate has none)
  Mat6 P_pose = Mat6::Zero();    ///< tangent [dp; dtheta]
  Mat3 P_vel = Mat3::Zero();
};

/// A tag pose with covariance.
struct TagPose {
  int id = -1;
  std::string family;             ///< tag family of a ground-truth tag (tags_groundtruth); empty for estimates
  double size = 0;
  Pose T;                         ///< T_world_tag (ground truth) or T_ref_tag (estimate)
  Mat6 P = Mat6::Zero();          ///< tangent [dp; dtheta]; zero for ground truth
};

}  // namespace tagvio
