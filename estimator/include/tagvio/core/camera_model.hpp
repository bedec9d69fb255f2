#pragma once
/// @file camera_model.hpp
/// Pinhole camera with optional distortion (Kalibr / OpenCV conventions).
///
/// Pixel convention: OpenCV/Kalibr — the centre of the top-left pixel is (0, 0), x right, y down.
/// (AprilTag reports corners with pixel centres at +0.5: subtract 0.5 px to convert; see detector.hpp.)
/// Camera frame: x right, y down, z forward (optical axis).
///
/// Models:
///  - `none`: pure pinhole, u = fx x/z + cx, v = fy y/z + cy.
///  - `radtan` (Kalibr `radial-tangential`, OpenCV plumb_bob) with [k1 k2 p1 p2].
///  - `equidistant` (Kalibr `equidistant`, OpenCV fisheye) with [k1 k2 k3 k4].
#include <string>
#include <vector>

#include "tagvio/core/geometry.hpp"

namespace tagvio {

enum class DistortionModel { None, RadTan, Equidistant };

/// Parse "none" | "radtan" | "radial-tangential" | "plumb_bob" | "equidistant" | "fisheye"; throws ConfigError.
DistortionModel parseDistortionModel(const std::string& name);
std::string toString(DistortionModel m);

struct CameraModel {
  int width = 752;   ///< image width [px]
  int height = 480;  ///< image height [px]
  double fx = 458.654, fy = 457.296;  ///< focal lengths [px]
  double cx = 367.215, cy = 248.375;  ///< principal point [px], OpenCV pixel-centre convention
  DistortionModel model = DistortionModel::None;
  std::vector<double> coeffs;  ///< distortion coefficients (4 for radtan and equidistant)

  /// Distort normalised coordinates (x/z, y/z) -> distorted normalised coordinates; J = d(out)/d(in).
  Vec2 distort(const Vec2& xn, Mat2* J = nullptr) const;
  /// Inverse of distort() by Gauss-Newton; throws nothing, returns best estimate.
  Vec2 undistort(const Vec2& xd) const;
  /// Project a point in the camera frame to pixels; J = d(pixel)/d(p_cam) (2x3), J_intr = d(pixel)/d(intrinsics())
  /// (2 x numIntrinsics()). Requires z > 0.
  Vec2 project(const Vec3& p_cam, Eigen::Matrix<double, 2, 3>* J = nullptr,
               Eigen::Matrix<double, 2, Eigen::Dynamic>* J_intr = nullptr) const;
  /// The intrinsics as one vector [fx fy cx cy coeffs...] (the online-calibration state, filter/state.hpp).
  int numIntrinsics() const { return 4 + static_cast<int>(coeffs.size()); }
  Eigen::VectorXd intrinsics() const;
  /// Set them from such a vector (of numIntrinsics() entries).
  void setIntrinsics(const Eigen::VectorXd& v);
  /// Undistorted normalised coordinates of a pixel (ray direction (x, y, 1)).
  Vec2 unprojectNormalized(const Vec2& px) const;
  /// Pixel of undistorted normalised coordinates (distortion applied).
  Vec2 normalizedToPixel(const Vec2& xn) const;
  /// True if the pixel lies inside the image (with `margin` pixels of slack inwards).
  bool inImage(const Vec2& px, double margin = 0.0) const;
};

}  // namespace tagvio
