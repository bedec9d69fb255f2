#pragma once
/// @file sources.hpp
/// Sensor sources that read recorded data from disk (see sensor.hpp for the interface and the time convention).
///
/// Both sources merge IMU samples and camera frames into one stream ordered by IMU-clock time; a frame's
/// IMU-clock time is t_cam + timeshift_cam_imu. At equal times the IMU sample comes first, so the estimator has
/// propagated up to a frame before it sees it. Input is checked strictly: missing files, malformed rows, NaN/inf,
/// timestamps that do not strictly increase -> InputError naming the file and the 1-based line.
#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <functional>
#include <future>
#include <string>
#include <vector>

#include "tagvio/core/sensor.hpp"
#include "tagvio/core/tag_map.hpp"

namespace tagvio {

/// Options shared by the file sources.
struct SourceOptions {
  /// Use this calibration instead of the one stored with the data.
  std::optional<Calibration> calibration;
  /// Emit only events with IMU-clock time in [t_begin_ns, t_end_ns] [ns].
  int64_t t_begin_ns = INT64_MIN;
  int64_t t_end_ns = INT64_MAX;
  /// The longest interval between IMU samples a recording may have [s]; a longer gap is refused (checkStreams).
  double max_imu_gap_s = 0.05;
  /// Read at most this many cameras (cam0, cam1, ...) [-]; 0 = every camera the recording has (with `calibration`
  /// given: as many as it has).
  int max_cameras = 0;
};

/// The checks every recorded source makes on its streams before the first event, each an InputError naming the
/// file (and the line of the offending sample): IMU samples exist; their rate measured from the timestamps agrees
/// with the stated `rate_hz` within 25 % (a factor ~1e3 or ~1e6 is reported as timestamps in microseconds or
/// milliseconds instead of nanoseconds); no gap between samples is longer than max_imu_gap_s; camera frames exist
/// and lie within the IMU's time span (0.5 s of slack at either end, on the IMU clock).
/// imu_lines[i] is the file line of imu[i]; frames_imu_ns are the frame times on the IMU clock.
void checkStreams(const std::vector<ImuSample>& imu, const std::vector<long>& imu_lines, const std::string& imu_file,
                  const std::vector<int64_t>& frames_imu_ns, const std::string& cam_file, const Calibration& calib,
                  const SourceOptions& opts);

/// The cameras of a recording in `root`: cam0 and then cam1, cam2, ... while the folder `root/camK` exists, at most
/// opts.max_cameras (0: no limit) and, with opts.calibration given, at most as many as it has. Sets
/// calib.extra_cameras to them: read from `sensor_yaml(k)` (with imu0's `imu_yaml`) without a given calibration,
/// else the given ones cut to that number. Returns the number of cameras.
int recordingCameras(const std::string& root, const std::function<std::string(int)>& sensor_yaml,
                     const std::string& imu_yaml, const SourceOptions& opts, Calibration& calib);

/// EuRoC / ASL folder: `<dir>/mav0/{imu0,cam0}/...` (or `dir` being `mav0` itself).
///  - `imu0/data.csv`: `#timestamp [ns],w_x,w_y,w_z [rad/s],a_x,a_y,a_z [m/s^2]`
///  - `cam0/data.csv`: `#timestamp [ns],filename`, images in `cam0/data/<filename>`
///  - `cam0/sensor.yaml`, `imu0/sensor.yaml`: calibration (see calibration_io.hpp; optional tagvio key
///    `timeshift_cam_imu` in the camera file).
///  - `cam1/`, `cam2/`, ...: further cameras with the same files, all read (SourceOptions::max_cameras limits them);
///    their frames come in IMU-clock order, the cameras of one instant one after the other in camera order.
/// Images are read lazily as CV_8UC1, the next one decoded on a second thread while the caller works on the
/// current one (reading a PNG costs about as much as detecting a few tags); an unreadable image throws InputError
/// naming it, from the next() call that reaches it.
class EurocSource : public SensorSource {
 public:
  explicit EurocSource(const std::string& dataset_dir, const SourceOptions& opts = {});
  // the read-ahead holds `this`: the source stays where it was made
  EurocSource(const EurocSource&) = delete;
  EurocSource& operator=(const EurocSource&) = delete;
  const Calibration& calibration() const override { return calib_; }
  std::optional<SensorEvent> next() override;
  std::string describe() const override;
  long sizeHint() const override { return static_cast<long>(imu_.size() + frames_.size()); }

  size_t numImu() const { return imu_.size(); }
  size_t numFrames() const { return frames_.size(); }

 private:
  struct FrameRef {
    int64_t t_ns;      // camera clock
    int64_t t_imu_ns;  // IMU clock
    int camera;
    std::string path;
  };
  std::string dir_;
  Calibration calib_;
  std::vector<ImuSample> imu_;
  std::vector<FrameRef> frames_;
  size_t i_imu_ = 0, i_frame_ = 0;
  std::future<cv::Mat> ahead_;  ///< frames_[i_frame_] being decoded, if valid()
  cv::Mat readFrame(size_t i) const;
};

/// The Kalibr AprilGrid a corner CSV folder was recorded with.
struct AprilGridSpec {
  int rows = 0;            ///< tag rows
  int cols = 0;            ///< tag columns
  double tag_size = 0.0;   ///< outer edge of the black border [m]
  double spacing = 0.0;    ///< gap between tags / tag size [-]
  /// The same board as the map's AprilGridBoard (first id 0).
  AprilGridBoard board() const {
    AprilGridBoard b;
    b.rows = rows;
    b.cols = cols;
    b.tag_size = tag_size;
    b.spacing_ratio = spacing;
    return b;
  }
};

/// Per-frame AprilGrid corner CSVs (the layout of `shared/data/euroc_imu_april`):
///  - `imu0.csv`: `#ts,wx,wy,wz,ax,ay,az` [ns, rad/s, m/s^2]
///  - `cam0/<ts>.csv`, one per frame: `ts,tag_rows,tag_cols,tag_size,tag_spacing,kp_x,kp_y,p_x,p_y,p_z,tag_id,corner_idx`
///    (a frame without detections has only the header line). Without a board (`tagvio detect`): tag_rows =
///    tag_cols = 0, tag_size the tag's printed size [m], spacing and p zero, any tag id.
///  - `cam0_sensor.yaml`, `imu0_sensor.yaml`: EuRoC sensor.yaml calibration.
///  - `cam1/`, `cam2/`, ... with `cam1_sensor.yaml`, ...: further cameras, all read (SourceOptions::max_cameras
///    limits them); their frames come in IMU-clock order, the cameras of one instant in camera order.
///
/// Frames carry precomputed detections (CameraFrame::detections, no image), tags with all four corners only.
/// Corner order: the file's corner_idx 0..3 = bottom-left, bottom-right, top-right, top-left of the tag, with the
/// board frame x right, y up, z out of the board: this is tagvio's corner order and tag frame, so corner i maps to
/// TagDetection::corners_px[i] unchanged and every tag's frame is the board frame translated to the tag centre.
///
/// Pixel convention: kp_x, kp_y are taken as already in the OpenCV/Kalibr convention (pixel centres at integers),
/// NOT AprilTag's +0.5, and pass through unchanged (`pixel_shift_px` = 0). Evidence
/// (tests/io/test_sources.cpp `CornerCsvPixelConvention`): a per-frame PnP of the whole board (279 frames with
/// >= 12 tags, EuRoC cam0 intrinsics + radtan) gives a mean reprojection RMS of 0.5023 px as given, 0.5038 px after
/// removing a supposed +0.5 px (shift -0.5) and 0.5010 px with +0.5; the as-given corners fit better than the
/// shifted-by-(-0.5) ones in 231 of 279 frames. A common shift is nearly absorbed by the pose, so the data alone only
/// weakly says "not AprilTag's convention"; it agrees with the producer (yac: an ethz/Kaess-style AprilTag detector
/// refined by cv::cornerSubPix, both in the OpenCV convention) and with the intrinsics having been calibrated from
/// such corners.
class CornerCsvSource : public SensorSource {
 public:
  /// Shift added to kp_x and kp_y to reach tagvio's pixel convention [px].
  static constexpr double pixel_shift_px = 0.0;

  explicit CornerCsvSource(const std::string& dir, const SourceOptions& opts = {});
  const Calibration& calibration() const override { return calib_; }
  std::optional<SensorEvent> next() override;
  std::string describe() const override;
  long sizeHint() const override { return static_cast<long>(imu_.size() + frames_.size()); }

  size_t numImu() const { return imu_.size(); }
  size_t numFrames() const { return frames_.size(); }
  /// Grid parameters found in the files (InputError at load if files disagree); rows = cols = 0 without a board.
  const AprilGridSpec& grid() const { return grid_; }
  bool hasBoard() const { return grid_.rows > 0; }
  /// Without a board: the printed size of every tag seen [m].
  const std::map<int, double>& tagSizes() const { return sizes_; }
  /// Board position of every tag corner seen in any frame [m], board frame (corner order as in TagDetection).
  const std::map<int, std::array<Vec3, 4>>& boardCorners() const { return board_; }
  /// Pose of each seen tag in the board frame (identity rotation, origin at the tag centre) [m].
  std::map<int, Pose> boardTagPoses() const;

 private:
  struct Frame {
    int64_t t_ns;      // camera clock
    int64_t t_imu_ns;  // IMU clock
    int camera;
    std::string path;
    std::vector<TagDetection> detections;
  };
  std::string dir_;
  Calibration calib_;
  AprilGridSpec grid_;
  std::map<int, std::array<Vec3, 4>> board_;
  std::map<int, double> sizes_;
  std::vector<ImuSample> imu_;
  std::vector<Frame> frames_;
  size_t i_imu_ = 0, i_frame_ = 0;
};

/// Reads an IMU CSV with 7 columns (t [ns], gyro xyz [rad/s], accel xyz [m/s^2]); strictly increasing times.
std::vector<ImuSample> readImuCsv(const std::string& path, std::vector<long>* lines = nullptr);
/// readImuCsv keeping the samples inside the options' time window; lines[i] is the file line of sample i.
/// One frame of a corner-CSV recording (the CornerCsvSource format): every corner of `dets` at full precision.
/// Without a board (tag_rows = tag_cols = 0) each tag's size comes from `sizeOf(id)` [m]; with `board` every
/// corner also carries its position on the board (p_x, p_y, p_z as in the recordings of a Kalibr AprilGrid) and a
/// tag whose id is not on the board is left out. Returns the number of tags written. Throws RuntimeFailure if the
/// file cannot be written.
int writeCornerCsvFrame(const std::string& path, int64_t t_ns, const std::vector<TagDetection>& dets,
                        const std::function<double(int)>& sizeOf, const AprilGridSpec* board = nullptr);
/// A Kalibr target.yaml of an AprilGrid (`target_type: aprilgrid`, tagRows/tagCols/tagSize/tagSpacing, or the
/// snake_case spelling tag_rows, ...). Throws InputError naming the file for anything else or a missing key.
AprilGridSpec readAprilGridTarget(const std::string& path);
/// Position on the board [m] of corner `corner` (0..3: bottom-left, bottom-right, top-right, top-left) of tag `id`
/// (row id / cols from the bottom, column id % cols), board frame at tag 0's bottom-left corner.
Vec3 aprilGridCorner(const AprilGridSpec& g, int id, int corner);
/// An IMU CSV as the corner-CSV recordings and EuRoC folders have it (`#timestamp [ns],w xyz,a xyz`), full precision.
void writeImuCsv(const std::string& path, const std::vector<ImuSample>& imu);

std::vector<ImuSample> readImuWindow(const std::string& path, const SourceOptions& opts, std::vector<long>& lines);

}  // namespace tagvio
