#pragma once
/// @file detector.hpp
/// AprilTag 3 detection front end (Debian libapriltag 3.3). One TagDetector per thread: a detector is not
/// thread-safe and two threads sharing one corrupt each other.
///
/// Output corners follow tagvio's pixel convention (OpenCV/Kalibr: pixel centres at integer coordinates).
/// AprilTag itself reports pixel centres at +0.5, so detect() subtracts 0.5 px from every corner.
#include <array>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "tagvio/core/sensor.hpp"

namespace tagvio {

struct DetectorConfig {
  std::string family = "tag36h11";  ///< tag36h11 | tag25h9 | tag16h5 | aprilgrid
  double quad_decimate = 2.0;       ///< AprilTag quad_decimate (2.0 is more robust under blur)
  double quad_sigma = 0.0;          ///< Gaussian blur before quad detection [px]
  bool refine_edges = true;         ///< AprilTag refine_edges
  /// Re-fit each corner after AprilTag (refineTagCorners): one blurred-step line fitted to the pixels of each
  /// border edge, corners at the lines' intersections. Assumes straight edges (no lens distortion over the tag).
  bool subpixel_edges = false;
  int threads = 1;                  ///< AprilTag worker threads inside one detector
  int max_hamming = 1;              ///< reject detections that corrected more bits than this
  double min_decision_margin = 20.0;///< reject weaker detections
};

/// The corner re-fit behind DetectorConfig::subpixel_edges, exposed for tests. `corners` (tagvio convention, in
/// AprilTag's order: the quad's outer black-border corners) are replaced when every edge fits and no corner moves
/// more than `max_shift_px`; `border_cells` is the family's width at the border (8 for tag36h11). Each border edge
/// is fitted to the pixels within +-0.45 cell of it (12-88 % of its length) as a blurred step
/// I = a + (b - a) Phi((n . x - rho) / w) (Gauss-Newton over angle, offset, both levels and the width w >= 0.3 px);
/// the model is symmetric about the line, so an edge sampled at every phase of the pixel grid gives an unbiased
/// line, where per-row crossings carry a phase sawtooth of up to ~0.1 px. Corners are the adjacent lines'
/// intersections. Assumes straight edges (no lens distortion over the tag). Returns whether it replaced them.
bool refineTagCorners(const cv::Mat& gray, std::array<Vec2, 4>& corners, int border_cells, double max_shift_px = 1.5);

class TagDetector {
 public:
  /// Throws ConfigError for an unknown family or a bad parameter.
  explicit TagDetector(const DetectorConfig& cfg = {});
  ~TagDetector();
  TagDetector(TagDetector&&) noexcept;
  TagDetector& operator=(TagDetector&&) noexcept;
  TagDetector(const TagDetector&) = delete;
  TagDetector& operator=(const TagDetector&) = delete;

  /// Detect on an 8-bit gray image (CV_8UC1; throws InputError otherwise). Sorted by id.
  std::vector<TagDetection> detect(const cv::Mat& gray) const;
  const DetectorConfig& config() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace tagvio
