#pragma once
// The real AprilGrid still image of ../shared/data/euroc_aprilgrid_image (a raw EuRoC VI-Sensor cam0 frame of a
// 6 x 6 Kalibr board, 88 mm tags, spacing 0.3) and the figure its detections are judged by: each corner's distance
// from one homography of the whole board, fitted on undistorted pixels.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio::test {

inline std::string aprilGridStillImage() {
  return std::string(TAGVIO_SHARED_DATA_DIR) + "/euroc_aprilgrid_image/cam0_1403709395937837056.png";
}

/// cam0 of the EuRoC VI-Sensor as EuRoC publishes it (pinhole-radtan; ../shared/data/README.md)
inline CameraModel eurocPublishedCam0() {
  CameraModel cam;
  cam.model = DistortionModel::RadTan;
  cam.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  return cam;
}

/// corner k (tagCornerInTag order) of tag `id` of the still image's board: tag i at column i % 6, row i / 6, board
/// frame x right, y up, origin at tag 0's bottom-left corner
inline Vec2 stillBoardCorner(int id, int k) {
  const double size = 0.088, pitch = size * 1.3;
  const Vec3 X = Vec3((id % 6) * pitch + 0.5 * size, (id / 6) * pitch + 0.5 * size, 0.0) + tagCornerInTag(k, size);
  return X.head<2>();
}

/// residual [px] of each detected corner against one homography of the whole board, fitted on pixels undistorted
/// with `cam` and distorted back with it
inline std::vector<double> boardHomographyResiduals(const std::vector<TagDetection>& found, const CameraModel& cam) {
  std::vector<cv::Point2d> board, und;
  std::vector<Vec2> px;
  for (const auto& d : found)
    for (int k = 0; k < 4; ++k) {
      const Vec2 b = stillBoardCorner(d.id, k), xn = cam.unprojectNormalized(d.corners_px[k]);
      board.emplace_back(b.x(), b.y());
      und.emplace_back(cam.fx * xn.x() + cam.cx, cam.fy * xn.y() + cam.cy);
      px.push_back(d.corners_px[k]);
    }
  const cv::Matx33d H(cv::findHomography(board, und, 0));
  std::vector<double> r;
  for (size_t i = 0; i < board.size(); ++i) {
    const cv::Vec3d q = H * cv::Vec3d(board[i].x, board[i].y, 1.0);
    const Vec2 xn((q[0] / q[2] - cam.cx) / cam.fx, (q[1] / q[2] - cam.cy) / cam.fy);
    r.push_back((cam.normalizedToPixel(xn) - px[i]).norm());
  }
  return r;
}

/// How a detection of the board fits one board homography: tags found, and over their corners the RMS and worst
/// residual and the corners more than 0.5 px off
struct BoardFit {
  size_t tags = 0, corners = 0;
  double rms_px = 0, worst_px = 0;
  int over_half_px = 0;
};
inline BoardFit boardFit(const std::vector<TagDetection>& found, const CameraModel& cam) {
  const std::vector<double> r = boardHomographyResiduals(found, cam);
  BoardFit f;
  f.tags = found.size();
  f.corners = r.size();
  double ss = 0;
  for (double e : r) ss += e * e, f.worst_px = std::max(f.worst_px, e), f.over_half_px += e > 0.5;
  f.rms_px = r.empty() ? 0.0 : std::sqrt(ss / double(r.size()));
  return f;
}

}  // namespace tagvio::test
