#pragma once
/// @file detector.hpp
/// AprilTag 3 detection front end (Debian libapriltag 3.3). One TagDetector per thread: a detector is not
/// thread-safe and two threads sharing one corrupt each other.
///
/// Output corners follow tagvio's pixel convention (OpenCV/Kalibr: pixel centres at integer coordinates).
/// AprilTag itself reports pixel centres at +0.5, so detect() subtracts 0.5 px from every corner.
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "tagvio/sensor.hpp"

namespace tagvio {

struct DetectorConfig {
  std::string family = "tag36h11";  ///< tag36h11 | tag25h9 | tag16h5 | aprilgrid
  double quad_decimate = 2.0;       ///< AprilTag quad_decimate (2.0 is more robust under blur)
  double quad_sigma = 0.0;          ///< Gaussian blur before quad detection [px]
  bool refine_edges = true;         ///< AprilTag refine_edges
  int threads = 1;                  ///< AprilTag worker threads inside one detector
  int max_hamming = 1;              ///< reject detections that corrected more bits than this
  double min_decision_margin = 20.0;///< reject weaker detections
};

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
