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
#include "tagvio/frontend/tag_corners.hpp"

namespace tagvio {

/// Several families in one detector: the k-th (0-based) reports its tag `i` as id `k * kFamilyIdStride + i`, so
/// the ids stay unique in the filter and in every output (tags.yaml, states, sizes in the config).
constexpr int kFamilyIdStride = 1000;

struct DetectorConfig {
  /// tag36h11 | tag25h9 | tag16h5 | aprilgrid, or several separated by commas (YAML: a list), e.g.
  /// "tag36h11,tag25h9" (ids: kFamilyIdStride; aprilgrid only alone)
  std::string family = "tag36h11";
  double quad_decimate = 2.0;       ///< AprilTag quad_decimate (2.0 is more robust under blur)
  double quad_sigma = 0.0;          ///< Gaussian blur before quad detection [px]
  bool refine_edges = true;         ///< AprilTag refine_edges
  /// Re-fit each corner after AprilTag (refineTagCorners): one blurred-step line fitted to the pixels of each
  /// border edge, corners at the lines' intersections; in undistorted pixels when detect() is given the camera.
  bool subpixel_edges = false;
  int threads = 1;                  ///< AprilTag worker threads inside one detector
  int max_hamming = 1;              ///< reject detections that corrected more bits than this
  double min_decision_margin = 20.0;///< reject weaker detections
  /// Corner outlier check (borderEdgeOutliers): a detection is dropped when, on one of its border edges, two of the
  /// 7 samples find the image's edge further than this from the quad's edge, or no edge at all: a corner 4-10 px
  /// off never reaches the filter. Tags whose black border is under 2.5 px thick across an edge (tag36h11, one
  /// cell, under ~20 px; aprilgrid, two cells, under ~12 px), where AprilTag's own corners are 1-2 px off and a
  /// corner 4 px off is a quarter of the tag, and tags at the image border are not checked. Family aprilgrid
  /// also drops a detection with a corner more than 0.8 px from where the lines through its edges' steps meet
  /// (cornersFromEdges): a far tag's corner pulled a little into a grid square. 0: no check [px].
  double max_edge_offset_px = 1.5;
  /// Family `aprilgrid` only: the gap between tags over the tag size (Kalibr's tagSpacing). The grid's black
  /// squares touch the tags' corners, and where blur merges one with a tag's border AprilTag finds no quad; the
  /// detector paints the squares at each found tag's corners white and looks again while a found tag has a
  /// neighbour place with a dark border ring and no tag (up to 3 more passes, each costing about one detection),
  /// taking a newly found tag's corners from its border edges. 0: one pass.
  double grid_spacing = 0.3;
};

/// Throws ConfigError naming the first bad parameter (an unknown family, a family twice, aprilgrid with others).
void validateDetectorConfig(const DetectorConfig& cfg);
/// The families of `cfg.family`, in order.
std::vector<std::string> detectorFamilies(const DetectorConfig& cfg);

/// Undo a detector's systematic inward corner bias: every corner moved `bias_px` outward from the corners' centroid
/// (filter `update.corner_bias_px`).
void moveCornersOutward(TagDetection& d, double bias_px);

class TagDetector {
 public:
  /// Throws ConfigError for an unknown family or a bad parameter.
  explicit TagDetector(const DetectorConfig& cfg = {});
  ~TagDetector();
  TagDetector(TagDetector&&) noexcept;
  TagDetector& operator=(TagDetector&&) noexcept;
  TagDetector(const TagDetector&) = delete;
  TagDetector& operator=(const TagDetector&) = delete;

  /// Detect on an 8-bit gray image (CV_8UC1; throws InputError otherwise). Sorted by id. `camera`: the image's
  /// camera, whose distortion the corner re-fits then undo (the image must have its size; InputError otherwise);
  /// its table of undistorted pixels is made on first use and kept for later images of the same camera.
  std::vector<TagDetection> detect(const cv::Mat& gray, const CameraModel* camera = nullptr) const;
  const DetectorConfig& config() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace tagvio
