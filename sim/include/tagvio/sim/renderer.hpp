#pragma once
/// @file renderer.hpp
/// Off-screen rendering of a Scene's camera `cam0` with OSMesa (software GL), into a tagvio::CameraModel.
///
/// MuJoCo 2.2.2 renders only pinhole images with square pixels and the principal point at the image centre
/// (OpenCV convention: c = ((W-1)/2, (H-1)/2)), fx = fy = (H/2)/tan(fovy/2). When the target CameraModel is
/// exactly that (model None, fx == fy, centred principal point) and no supersampling is asked for, the MuJoCo
/// image is returned as is. Otherwise an intermediate pinhole image that covers the whole target field of view
/// is rendered (optionally supersampled and box-filtered down), and resampled with cv::remap through
/// CameraModel::unprojectNormalized, so distortion and off-centre principal points come out exactly as the
/// camera model defines them.
///
/// Output: CV_8UC1, 8-bit luminance (ITU-R 601 weights of the rendered RGB), OpenCV pixel convention.
/// One Renderer per thread: the OSMesa context is made current on every render() call.
#include <array>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/geometry.hpp"
#include "tagvio/sim/scene.hpp"

namespace tagvio::sim {

struct RenderOptions {
  /// Supersampling factor of the intermediate image (1 = none). With s > 1 the target pixel's footprint (a 1 px box
  /// as a Gaussian of sigma sqrt(1/12) px) and the optics blur are applied at the raw resolution, which is then
  /// sampled bilinearly: no phase beat between the target and intermediate pixel grids.
  int supersample = 1;
  /// MSAA samples of MuJoCo's offscreen buffer (model->vis.quality.offsamples).
  int msaa_samples = 4;
  /// Optics blur: Gaussian point-spread function applied to the intermediate image before the remap, standard
  /// deviation in target pixels (0 = none). The remap samples the intermediate bilinearly; without a blur the
  /// near-step edges of MuJoCo's render move by a fraction of a pixel that depends on where the target pixel falls
  /// between intermediate pixels, and with fx != fy that phase drifts across the image (a slowly varying,
  /// geometry-dependent corner error). Only used on the remap path.
  double optics_blur_px = 0.0;
  /// Extra field of view of the intermediate image, so remap never reads outside it [fraction of size].
  double fov_margin = 0.04;
  /// Headlight (a light at the camera) diffuse and ambient intensity [0..1]; scene lights come on top.
  /// Negative: keep the scene's `<visual><headlight>` values.
  double headlight_diffuse = -1.0;
  double headlight_ambient = -1.0;
  /// Force the remap path even for a camera MuJoCo can render directly (tests compare both paths).
  bool force_remap = false;
};

/// RAII owner of an OSMesa context, MuJoCo's mjrContext, mjvScene and mjvOption for one Scene.
/// The Scene must outlive the Renderer; the Renderer changes the scene's camera fovy and offscreen size.
class Renderer {
 public:
  /// Throws RuntimeFailure when OSMesa or MuJoCo's GL context cannot be created, ConfigError on a bad
  /// camera (non-positive size or focal length, a field of view of 180 deg or more).
  Renderer(Scene& scene, const CameraModel& camera, const RenderOptions& opts = {});
  ~Renderer();
  Renderer(Renderer&&) noexcept;
  Renderer& operator=(Renderer&&) noexcept;
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /// Move the rig to T_world_imu and render cam0 into the target camera model (CV_8UC1, width x height).
  cv::Mat render(const Pose& T_world_imu);
  /// Render at the scene's current rig pose.
  cv::Mat renderCurrent();
  /// Bare MuJoCo pinhole image (CV_8UC3 RGB, rows top-down) of the intermediate camera at the current rig pose.
  cv::Mat renderRawRgb();

  /// Analytic pixel of a world point for the rig pose T_world_imu through CameraModel::project
  /// (distortion included); false when the point is behind the camera (z <= 1 mm) or outside the image.
  bool project(const Pose& T_world_imu, const Vec3& p_world, Vec2& px, double margin = 0.0) const;
  /// The four corners of a tag, projected (AprilTag order); false unless all four are in front and inside.
  bool projectTag(const Pose& T_world_imu, const TagInfo& tag, std::array<Vec2, 4>& corners_px,
                  double margin = 0.0) const;

  const CameraModel& camera() const;
  /// True when render() goes through the intermediate image and cv::remap.
  bool usesRemap() const;
  /// Size [px] and focal length [px] of MuJoCo's image (supersampling included).
  int rawWidth() const;
  int rawHeight() const;
  double rawFocal() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace tagvio::sim
