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
///
/// Texture orientation (checked by rendering and detecting, tests/sim/test_render.cpp): in MuJoCo 2.2.2 a 2d
/// texture on a plane whose material has texrepeat="1 1" and texuniform="false" spans the plane once, texel row 0
/// (the image top) at +y and column 0 at -x, viewed from +z. TagFamily::render() rows are therefore written as
/// they are (row 0 = top of the printed tag), which makes the printed tag upright in the tag frame.
///
/// Texture placeholders must be square, `totalWidth * k` texels wide with k >= 24 texels per cell
/// (MuJoCo samples textures trilinearly with mipmaps; fewer texels blur the cell edges).
#include <string>
#include <vector>

#include "tagvio/core/geometry.hpp"
#include "tagvio/sim/mujoco_handles.hpp"
#include "tagvio/sim/trajectory.hpp"

namespace tagvio::sim {

struct TagInfo {
  int id = -1;
  std::string family;
  double size = 0;       ///< outer edge of the black border [m]
  Pose T_world_tag;      ///< tag frame in world
  /// Corner i in world, AprilTag order (see file comment).
  Vec3 corner(int i) const;
};

/// Minimum texels per tag cell accepted in a tag texture placeholder.
constexpr int kMinTexelsPerCell = 24;

/// A loaded scene: the model with tag textures written, its data, the tags and the rig.
/// Not copyable (owns MuJoCo handles); movable. Not thread-safe: one Scene per thread.
class Scene {
 public:
  /// Load an MJCF file. Throws InputError naming the file (and the geom) for a malformed scene: a tag plane
  /// with the wrong half size, an unknown family, an id outside the family, a missing/odd texture placeholder,
  /// a missing `rig` mocap body or `cam0` camera on it.
  static Scene fromFile(const std::string& path);
  /// Load MJCF text; `name_for_errors` stands in for the file name in messages.
  static Scene fromString(const std::string& xml, const std::string& name_for_errors = "<inline MJCF>");

  Scene(Scene&&) noexcept;
  Scene& operator=(Scene&&) noexcept;
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;
  ~Scene();

  /// File name (or the stand-in name) the scene was loaded from.
  const std::string& name() const { return name_; }
  /// The tags, in geom order, with exact poses from the model's kinematics (tags are static).
  const std::vector<TagInfo>& tags() const { return tags_; }
  /// Tag by id and family; nullptr when absent.
  const TagInfo* findTag(int id, const std::string& family = "") const;

  mjModel_* model() { return model_.get(); }
  const mjModel_* model() const { return model_.get(); }
  mjData_* data() { return data_.get(); }
  const mjData_* data() const { return data_.get(); }

  /// Summary for motion presets: centre of the tags (target), half extent of the layout (spread, tag
  /// borders included) and a viewing distance at which the layout fills most of a ~55 deg vertical view,
  /// clamped to [0.4, 2.0] m. T_imu_cam is copied in as given.
  MotionAnchor anchor(const Pose& T_imu_cam) const;

  /// Place camera `cam0` in the rig (the IMU frame): tagvio's camera frame (x right, y down, z forward) is
  /// T_imu_cam; MuJoCo's camera frame (looks along -z, +y up) is T_imu_cam * diag(1, -1, -1).
  void setCameraExtrinsics(const Pose& T_imu_cam);
  const Pose& cameraExtrinsics() const { return T_imu_cam_; }
  /// Vertical field of view of `cam0` [deg].
  void setCameraFovy(double fovy_deg);
  /// Move the mocap body `rig` (the IMU frame) to T_world_imu and update kinematics and camera/light poses.
  void setRigPose(const Pose& T_world_imu);
  /// Current rig pose (last setRigPose; identity at load).
  const Pose& rigPose() const { return T_world_imu_; }
  /// Camera pose in world in tagvio's camera frame: rigPose() * cameraExtrinsics().
  Pose cameraPose() const { return T_world_imu_ * T_imu_cam_; }
  /// MuJoCo ids of camera `cam0` and body `rig`.
  int cameraId() const { return cam_id_; }
  int rigBodyId() const { return rig_body_; }

 private:
  Scene(ModelPtr model, std::string name);
  ModelPtr model_;
  DataPtr data_;
  std::string name_;
  std::vector<TagInfo> tags_;
  Pose T_imu_cam_;
  Pose T_world_imu_;
  int cam_id_ = -1;
  int rig_body_ = -1;
  int rig_mocap_ = -1;
};

}  // namespace tagvio::sim
