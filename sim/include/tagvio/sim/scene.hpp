#pragma once
/// @file scene.hpp
/// A MuJoCo scene with AprilTag planes and a camera/IMU rig.
///
/// Scene convention (MJCF, see docs/architecture.md):
///  - a tag is a `plane` geom named `tag:<family>:<id>:<size_m>` (e.g. `tag:tag36h11:3:0.16`) whose material
///    uses a texture of the same name declared with `builtin="flat"` as a placeholder; its half-size must be
///    size/2 * totalWidth/widthAtBorder (the white quiet zone included). The texels are written from the
///    AprilTag code tables when the scene loads (no tag images in the repo).
///  - tag frame: the geom frame: x right, y up (as seen printed, viewed from +z), z out of the tag face;
///    corner i (AprilTag p[i]): 0 (-s,-s), 1 (+s,-s), 2 (+s,+s), 3 (-s,+s), s = size/2.
///  - the rig: a mocap body named `rig` (the IMU frame) holding camera `cam0`; the loader sets the camera's
///    pose in the rig from T_imu_cam and its fovy from the intrinsics.
#include <string>
#include <vector>

#include "tagvio/geometry.hpp"
#include "tagvio/sim/mujoco_handles.hpp"

namespace tagvio::sim {

struct TagInfo {
  int id = -1;
  std::string family;
  double size = 0;       ///< outer edge of the black border [m]
  Pose T_world_tag;      ///< tag frame in world
  /// Corner i in world, AprilTag order (see file comment).
  Vec3 corner(int i) const;
};

}  // namespace tagvio::sim
