#pragma once
/// @file trajectory.hpp
/// Smooth prescribed motions of the IMU (body) frame with analytic derivatives (at least C3).
///
/// World frame "world": MuJoCo's world frame, z up, gravity (0, 0, -g).
#include <memory>
#include <string>
#include <vector>

#include "tagvio/core/geometry.hpp"

namespace tagvio::sim {

/// The state of the IMU frame at one instant, all derivatives exact.
struct TrajectorySample {
  double t = 0;                     ///< time since trajectory start [s]
  Pose T_world_imu;                 ///< IMU pose in world
  Vec3 v_world = Vec3::Zero();      ///< velocity of the IMU origin in world [m/s]
  Vec3 a_world = Vec3::Zero();      ///< acceleration of the IMU origin in world [m/s^2] (no gravity)
  Vec3 omega_imu = Vec3::Zero();    ///< angular rate of imu w.r.t. world, in imu [rad/s]
  Vec3 alpha_imu = Vec3::Zero();    ///< angular acceleration, in imu [rad/s^2]
};

/// What a preset motion is built around: where the tags are and how the camera sits on the rig.
struct MotionAnchor {
  Vec3 target = Vec3::Zero();       ///< point the camera should look at (centre of the tags) [m]
  double distance = 1.0;            ///< nominal camera-to-target distance [m]
  double spread = 0.3;              ///< half extent of the tag layout [m]
  Pose T_imu_cam;                   ///< camera in the IMU frame (so presets aim the camera, not the IMU)
  /// Unit direction from the target towards the nominal camera position (the face normal of the tag layout),
  /// world frame. Default +z: tags on a table, camera above. Need not be normalised; must be non-zero.
  Vec3 normal = Vec3::UnitZ();
};

class Trajectory {
 public:
  virtual ~Trajectory() = default;
  /// Exact sample at time t in [0, duration()]; throws ConfigError outside.
  virtual TrajectorySample sample(double t) const = 0;
  virtual double duration() const = 0;
  virtual std::string name() const = 0;
};

/// The part of another trajectory that starts `offset` seconds into it: sample(t) = inner.sample(t + offset).
class OffsetTrajectory : public Trajectory {
 public:
  OffsetTrajectory(std::unique_ptr<Trajectory> inner, double offset_s);
  TrajectorySample sample(double t) const override;
  double duration() const override;
  std::string name() const override;

 private:
  std::unique_ptr<Trajectory> inner_;
  double offset_;
};

/// Presets: "handheld" (slow sweep over the tags), "fast" (peaks of 2-3 rad/s and ~10 m/s^2), "orbit".
/// Throws ConfigError for an unknown name.
std::unique_ptr<Trajectory> makePresetTrajectory(const std::string& name, const MotionAnchor& anchor,
                                                 double duration_s);
/// A TUM waypoint file (`t x y z qx qy qz qw`, seconds, IMU pose in world) fitted by a C3 spline.
/// Throws InputError naming file and line on malformed rows, NaN, or non-increasing time.
std::unique_ptr<Trajectory> loadTumTrajectory(const std::string& path);
/// Names accepted by makePresetTrajectory.
std::vector<std::string> presetTrajectoryNames();

}  // namespace tagvio::sim
