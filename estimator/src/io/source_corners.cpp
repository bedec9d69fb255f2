#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include <yaml-cpp/yaml.h>

#include "tagvio/io/calibration_io.hpp"
#include "tagvio/core/csv.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/out_file.hpp"
#include "tagvio/io/sources.hpp"

namespace fs = std::filesystem;

namespace tagvio {
namespace {

constexpr int kColumns = 12;  // ts,tag_rows,tag_cols,tag_size,tag_spacing,kp_x,kp_y,p_x,p_y,p_z,tag_id,corner_idx

}  // namespace

CornerCsvSource::CornerCsvSource(const std::string& dir, const SourceOptions& opts) : dir_(dir) {
  const fs::path root(dir);
  if (!fs::is_directory(root / "cam0")) throw InputError(dir, 0, "not a corner CSV folder (no cam0/)");
  const std::string imu_yaml = (root / "imu0_sensor.yaml").string();
  calib_ = opts.calibration ? *opts.calibration : readEurocCalibration((root / "cam0_sensor.yaml").string(), imu_yaml);
  // the cameras: cam0/, cam1/, ... while their folders exist, each with camN_sensor.yaml
  const int cameras = recordingCameras(
      dir, [&](int k) { return (root / ("cam" + std::to_string(k) + "_sensor.yaml")).string(); }, imu_yaml, opts,
      calib_);

  const std::string imu_csv = (root / "imu0.csv").string();
  std::vector<long> lines;
  imu_ = readImuWindow(imu_csv, opts, lines);

  // frame files named <ts>.csv, per camera
  struct FrameFile {
    int64_t t_file, t_imu;
    int camera;
    std::string path;
  };
  std::vector<FrameFile> files;
  for (int k = 0; k < cameras; ++k) {
    const int64_t shift = static_cast<int64_t>(std::llround(calib_.cameraCalibration(k).timeshift_cam_imu * 1e9));
    for (const auto& e : fs::directory_iterator(root / ("cam" + std::to_string(k)))) {
      if (!e.is_regular_file() || e.path().extension() != ".csv") continue;
      int64_t t = 0;
      if (!parseInt64(e.path().stem().string(), t))
        throw InputError(e.path().string(), 0, "frame file name is not a nanosecond timestamp");
      files.push_back({t, t + shift, k, e.path().string()});
    }
  }
  // one stream in IMU-clock order, the cameras of one instant together in camera order
  std::sort(files.begin(), files.end(), [](const FrameFile& a, const FrameFile& b) {
    return a.t_imu != b.t_imu ? a.t_imu < b.t_imu : a.camera < b.camera;
  });

  bool have_grid = false;
  for (const auto& [t_file, t_imu, camera, path] : files) {
    if (t_imu < opts.t_begin_ns || t_imu > opts.t_end_ns) continue;
    Frame frame{t_file, t_imu, camera, path, {}};
    // corners per tag, filled by corner_idx
    std::map<int, std::array<std::optional<Vec2>, 4>> seen;
    CsvReader r(path, kColumns);
    CsvRow row;
    while (r.next(row)) {
      if (r.integer(row, 0, "ts") != t_file) r.fail(row, "ts differs from the file name's timestamp");
      AprilGridSpec g;
      g.rows = static_cast<int>(r.integer(row, 1, "tag_rows"));
      g.cols = static_cast<int>(r.integer(row, 2, "tag_cols"));
      g.tag_size = r.number(row, 3, "tag_size");
      g.spacing = r.number(row, 4, "tag_spacing");
      // tag_rows = tag_cols = 0: no board (tagvio detect), the size column is that tag's printed size
      const bool board = !(g.rows == 0 && g.cols == 0);
      if ((board && (g.rows < 1 || g.cols < 1 || !(g.spacing >= 0))) || !(g.tag_size > 0) || !std::isfinite(g.tag_size))
        r.fail(row, "invalid grid parameters");
      if (!have_grid) {
        grid_ = g;
        have_grid = true;
      } else if (g.rows != grid_.rows || g.cols != grid_.cols ||
                 (board && (std::abs(g.tag_size - grid_.tag_size) > 1e-9 || std::abs(g.spacing - grid_.spacing) > 1e-9))) {
        r.fail(row, "grid parameters differ from earlier frames");
      }
      // pixels pass through: they are already in the OpenCV convention (see sources.hpp)
      const Vec2 kp(r.number(row, 5, "kp_x") + pixel_shift_px, r.number(row, 6, "kp_y") + pixel_shift_px);
      const Vec3 p(r.number(row, 7, "p_x"), r.number(row, 8, "p_y"), r.number(row, 9, "p_z"));
      const int64_t id = r.integer(row, 10, "tag_id");
      const int64_t ci = r.integer(row, 11, "corner_idx");
      if (id < 0 || (board && id >= int64_t(grid_.rows) * grid_.cols) || id > 1'000'000)
        r.fail(row, board ? "tag_id outside the grid" : "tag_id must be in [0, 1e6]");
      if (ci < 0 || ci > 3) r.fail(row, "corner_idx must be 0..3");
      auto& slot = seen[int(id)][size_t(ci)];
      if (slot) r.fail(row, "duplicate corner for tag " + std::to_string(id));
      slot = kp;
      if (!board) {
        auto [it, fresh] = sizes_.emplace(int(id), g.tag_size);
        if (!fresh && std::abs(it->second - g.tag_size) > 1e-9) r.fail(row, "tag size differs from earlier rows");
        continue;
      }
      // the board is rigid: one position per corner over the whole recording
      auto it = board_.find(int(id));
      if (it == board_.end()) {
        std::array<Vec3, 4> init;
        init.fill(Vec3::Constant(std::numeric_limits<double>::quiet_NaN()));
        it = board_.emplace(int(id), init).first;
      }
      Vec3& bp = it->second[size_t(ci)];
      if (std::isnan(bp.x())) bp = p;
      else if ((bp - p).norm() > 1e-6) r.fail(row, "board point differs from earlier frames");
    }
    for (const auto& [id, corners] : seen) {
      if (!(corners[0] && corners[1] && corners[2] && corners[3])) continue;  // incomplete tags are skipped
      TagDetection d;
      d.id = id;
      d.camera = camera;
      for (int k = 0; k < 4; ++k) d.corners_px[k] = *corners[k];
      frame.detections.push_back(d);
    }
    frames_.push_back(std::move(frame));
  }
  std::vector<int64_t> frame_times;
  for (const auto& f : frames_)
    if (f.camera == 0) frame_times.push_back(f.t_imu_ns);
  checkStreams(imu_, lines, imu_csv, frame_times, (root / "cam0").string(), calib_, opts);
  // drop board entries with unseen corners (never complete)
  for (auto it = board_.begin(); it != board_.end();) {
    bool ok = true;
    for (const auto& c : it->second) ok = ok && !std::isnan(c.x());
    it = ok ? std::next(it) : board_.erase(it);
  }
}

int writeCornerCsvFrame(const std::string& path, int64_t t_ns, const std::vector<TagDetection>& dets,
                        const std::function<double(int)>& sizeOf, const AprilGridSpec* board) {
  OutFile f(path);
  std::fprintf(f.f, "#ts,tag_rows,tag_cols,tag_size,tag_spacing,kp_x,kp_y,p_x,p_y,p_z,tag_id,corner_idx\n");
  int written = 0;
  for (const TagDetection& d : dets) {
    if (board && (d.id < 0 || d.id >= board->rows * board->cols)) continue;
    ++written;
    for (int k = 0; k < 4; ++k) {
      const double x = d.corners_px[size_t(k)].x() - CornerCsvSource::pixel_shift_px;
      const double y = d.corners_px[size_t(k)].y() - CornerCsvSource::pixel_shift_px;
      if (board) {
        const Vec3 p = aprilGridCorner(*board, d.id, k);
        std::fprintf(f.f, "%lld,%d,%d,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d\n", static_cast<long long>(t_ns),
                     board->rows, board->cols, board->tag_size, board->spacing, x, y, p.x(), p.y(), p.z(), d.id, k);
      } else {
        std::fprintf(f.f, "%lld,0,0,%.17g,0,%.17g,%.17g,0,0,0,%d,%d\n", static_cast<long long>(t_ns), sizeOf(d.id), x,
                     y, d.id, k);
      }
    }
  }
  f.close();
  return written;
}

Vec3 aprilGridCorner(const AprilGridSpec& g, int id, int corner) {
  const double pitch = g.tag_size * (1.0 + g.spacing);
  const double x0 = (id % g.cols) * pitch, y0 = (id / g.cols) * pitch, s = g.tag_size;
  static constexpr double kx[4] = {0, 1, 1, 0}, ky[4] = {0, 0, 1, 1};
  return Vec3(x0 + kx[corner] * s, y0 + ky[corner] * s, 0.0);
}

AprilGridSpec readAprilGridTarget(const std::string& path) {
  YAML::Node y;
  try {
    y = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw InputError(path, 0, "cannot read the target file");
  } catch (const YAML::Exception& e) {
    throw InputError(path, e.mark.line + 1, std::string("malformed YAML: ") + e.msg);
  }
  if (!y.IsMap()) throw InputError(path, 0, "not a Kalibr target.yaml (expected a map)");
  const std::string type = y["target_type"] ? y["target_type"].as<std::string>("") : "";
  if (type != "aprilgrid") throw InputError(path, 0, "target_type must be 'aprilgrid', got '" + type + "'");
  auto get = [&](const char* camel, const char* snake) {
    const YAML::Node n = y[camel] ? y[camel] : y[snake];
    if (!n) throw InputError(path, 0, std::string("missing ") + camel);
    try {
      return n.as<double>();
    } catch (const YAML::Exception&) {
      throw InputError(path, n.Mark().line + 1, std::string(camel) + " is not a number");
    }
  };
  AprilGridSpec g;
  const double rows = get("tagRows", "tag_rows"), cols = get("tagCols", "tag_cols");
  g.tag_size = get("tagSize", "tag_size");
  g.spacing = get("tagSpacing", "tag_spacing");
  if (!(rows >= 1 && cols >= 1 && rows <= 100 && cols <= 100 && rows == std::floor(rows) && cols == std::floor(cols)))
    throw InputError(path, 0, "tagRows and tagCols must be whole numbers in [1, 100]");
  if (!(g.tag_size > 0 && g.tag_size < 10)) throw InputError(path, 0, "tagSize must be in (0, 10) m");
  if (!(g.spacing > 0 && g.spacing < 10)) throw InputError(path, 0, "tagSpacing must be in (0, 10)");
  g.rows = int(rows);
  g.cols = int(cols);
  return g;
}

void writeImuCsv(const std::string& path, const std::vector<ImuSample>& imu) {
  OutFile f(path);
  std::fprintf(f.f, "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],"
                    "a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n");
  for (const ImuSample& s : imu)
    std::fprintf(f.f, "%lld,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", static_cast<long long>(s.t_ns), s.gyro.x(),
                 s.gyro.y(), s.gyro.z(), s.accel.x(), s.accel.y(), s.accel.z());
  f.close();
}

std::map<int, Pose> CornerCsvSource::boardTagPoses() const {
  std::map<int, Pose> out;
  for (const auto& [id, c] : board_) out[id] = Pose(Quat::Identity(), (c[0] + c[1] + c[2] + c[3]) / 4.0);
  return out;
}

std::optional<SensorEvent> CornerCsvSource::next() {
  const bool have_imu = i_imu_ < imu_.size();
  const bool have_frame = i_frame_ < frames_.size();
  if (!have_imu && !have_frame) return std::nullopt;
  // imu first at equal times
  if (have_imu && (!have_frame || imu_[i_imu_].t_ns <= frames_[i_frame_].t_imu_ns)) return imu_[i_imu_++];
  const Frame& f = frames_[i_frame_++];
  CameraFrame frame;
  frame.t_ns = f.t_ns;
  frame.camera = f.camera;
  frame.source_name = f.path;
  frame.detections = f.detections;
  return frame;
}

std::string CornerCsvSource::describe() const {
  return "corner CSV folder " + dir_ + " (" + std::to_string(imu_.size()) + " IMU samples, " +
         std::to_string(frames_.size()) + " frames" +
         (calib_.numCameras() > 1 ? " of " + std::to_string(calib_.numCameras()) + " cameras" : "") + ")";
}

}  // namespace tagvio
