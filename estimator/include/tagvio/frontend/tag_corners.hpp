#pragma once
/// @file tag_corners.hpp
/// A detected tag's corners checked against, or re-fitted to, its border edges in the image.
///
/// Both work on the four outer corners of the black border (tagvio pixel convention, in AprilTag's order) and on
/// the tag's `border_cells` (the family's width at the border: 8 for tag36h11, 10 for aprilgrid). A border edge is
/// straight in the scene, and so in undistorted pixels: given the camera's UndistortedPixels, the fits take place
/// there and the corners are distorted back; without, they assume no lens distortion over one tag. (On the EuRoC
/// camera, k1 = -0.28, the real AprilGrid image's 35 px edges bow by up to 0.10 px off their chords, median 0.03 px;
/// a tag near an image corner by tenths of a pixel, which a straight line fitted to the bowed edge carries into
/// both of its corners.)
#include <array>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/geometry.hpp"

namespace tagvio {

/// Undistorted pixel coordinates (the pinhole of the same fx, fy, cx, cy) of every pixel centre of one camera,
/// computed once (about 60 ms for 752 x 480 on a 2-core machine), and the exact maps both ways for any point.
class UndistortedPixels {
 public:
  explicit UndistortedPixels(const CameraModel& cam);
  const CameraModel& camera() const { return cam_; }
  /// Of the pixel centre (u, v), inside the camera's width x height.
  Vec2 at(int u, int v) const {
    const float* q = &table_[2 * (static_cast<size_t>(v) * static_cast<size_t>(cam_.width) + static_cast<size_t>(u))];
    return Vec2(q[0], q[1]);
  }
  Vec2 undistort(const Vec2& px) const;
  Vec2 distort(const Vec2& undistorted_px) const;

 private:
  CameraModel cam_;
  std::vector<float> table_;  // (x, y) per pixel, row-major
};

/// The corner re-fit behind DetectorConfig::subpixel_edges. `corners` are replaced when every edge fits and no
/// corner moves more than `max_shift_px`. Each border edge is fitted to the pixels within +-0.45 cell of it (12-88 %
/// of its length) as a blurred step I = a + (b - a) Phi((n . x - rho) / w) (Gauss-Newton over angle, offset, both
/// levels and the width w >= 0.3 px); the model is symmetric about the line, so an edge sampled at every phase of the
/// pixel grid gives an unbiased line, where per-row crossings carry a phase sawtooth of up to ~0.1 px. Corners are
/// the adjacent lines' intersections. Returns whether it replaced them. About 0.2 ms per tag.
/// `undistorted`: the camera's (the image must have its size), or nullptr for straight edges in pixels.
bool refineTagCorners(const cv::Mat& gray, std::array<Vec2, 4>& corners, int border_cells, double max_shift_px = 1.5,
                      const UndistortedPixels* undistorted = nullptr);

/// Each border edge of the quad `corners` sampled at 7 points (15-85 % of its length): at each, the image's
/// dark-to-bright step is the steepest rise of the intensity along the outward normal within +-0.8 of the black
/// border's thickness across the edge (`black_cells` cells: TagFamily::blackBorderCells), to about 0.2 px. A few
/// microseconds per tag.
///
/// The corners where the border edges meet, as the image shows them: a line through each edge's steps (the step
/// furthest off it dropped while its rms exceeds 0.5 px and more than 4 remain), intersected with its neighbours.
struct EdgeCorners {
  bool checkable = false;  ///< edges >= 8 px, black border >= 2.5 px thick across each, search windows in the image
  bool found = false;      ///< every edge has >= 4 steps on a line: `corners` holds the result
  std::array<Vec2, 4> corners{};
};
/// `undistorted` as for refineTagCorners (the lines are fitted through the steps' undistorted places).
EdgeCorners cornersFromEdges(const cv::Mat& gray, const std::array<Vec2, 4>& corners, int border_cells,
                             const UndistortedPixels* undistorted = nullptr, int black_cells = 1);

/// The corner outlier check behind DetectorConfig::max_edge_offset_px: the largest number, over the four edges, of
/// samples whose step lies further than `tolerance_px` from the quad's edge or is not found. A corner moved by d
/// moves the two edges next to it by up to d, so its nearest samples (85 % and 73 % of the way) move by 0.6-0.85 of
/// that across at least one edge. std::nullopt when the tag cannot be checked (see EdgeCorners::checkable).
std::optional<int> borderEdgeOutliers(const cv::Mat& gray, const std::array<Vec2, 4>& corners, int border_cells,
                                      double tolerance_px, int black_cells = 1);

}  // namespace tagvio
