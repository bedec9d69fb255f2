#include "tagvio/io/calibration_io.hpp"

#include <cmath>
#include <fstream>
#include <iomanip>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/core/yaml_check.hpp"

namespace tagvio {
namespace {

// yaml-cpp marks are 0-based; tagvio messages use 1-based lines (0 = unknown)
long lineOf(const YAML::Node& n) {
  const YAML::Mark m = n.Mark();
  return m.is_null() ? 0 : m.line + 1;
}

YAML::Node loadYaml(const std::string& path) {
  try {
    const YAML::Node root = YAML::LoadFile(path);
    rejectDuplicateKeys(root, path);
    return root;
  } catch (const YAML::BadFile&) {
    throw InputError(path, 0, "cannot open YAML file");
  } catch (const YAML::Exception& e) {
    throw InputError(path, e.mark.is_null() ? 0 : e.mark.line + 1, "malformed YAML: " + e.msg);
  }
}

// a parsed file with its path, so every lookup can name both in its error
struct Doc {
  std::string path;
  YAML::Node root;

  YAML::Node need(const YAML::Node& parent, const std::string& key) const {
    if (!parent.IsMap()) throw InputError(path, lineOf(parent), "expected a mapping holding '" + key + "'");
    const YAML::Node n = parent[key];
    if (!n) throw InputError(path, lineOf(parent), "missing key '" + key + "'");
    return n;
  }
  bool has(const YAML::Node& parent, const std::string& key) const {
    return parent.IsMap() && static_cast<bool>(parent[key]);
  }
  template <typename T>
  T as(const YAML::Node& n, const std::string& key) const {
    try {
      return n.as<T>();
    } catch (const YAML::Exception&) {
      throw InputError(path, lineOf(n), "key '" + key + "' has the wrong type");
    }
  }
  double number(const YAML::Node& parent, const std::string& key) const {
    const double v = as<double>(need(parent, key), key);
    if (!std::isfinite(v)) throw InputError(path, lineOf(parent[key]), "key '" + key + "' is not finite");
    return v;
  }
  double positive(const YAML::Node& parent, const std::string& key) const {
    const double v = number(parent, key);
    if (!(v > 0)) throw InputError(path, lineOf(parent[key]), "key '" + key + "' must be > 0");
    return v;
  }
  // a number in [lo, hi]: outside it the value is not physical for this key (a unit slip, a typo)
  double within(const YAML::Node& parent, const std::string& key, double lo, double hi, const std::string& why) const {
    const double v = number(parent, key);
    if (!(v >= lo && v <= hi))
      throw InputError(path, lineOf(parent[key]), "key '" + key + "' = " + fmt(v) + " is outside [" + fmt(lo) + ", " +
                                                      fmt(hi) + "] (" + why + ")");
    return v;
  }
  static std::string fmt(double v) {
    std::ostringstream s;
    s << v;
    return s.str();
  }
  std::vector<double> numbers(const YAML::Node& parent, const std::string& key, int n_expected = -1) const {
    const YAML::Node n = need(parent, key);
    if (!n.IsSequence()) throw InputError(path, lineOf(n), "key '" + key + "' must be a sequence");
    std::vector<double> v;
    for (const auto& e : n) {
      const double x = as<double>(e, key);
      if (!std::isfinite(x)) throw InputError(path, lineOf(e), "key '" + key + "' holds a non-finite value");
      v.push_back(x);
    }
    if (n_expected >= 0 && static_cast<int>(v.size()) != n_expected)
      throw InputError(path, lineOf(n), "key '" + key + "' must hold " + std::to_string(n_expected) +
                                            " numbers, found " + std::to_string(v.size()));
    return v;
  }
  // a 4x4 rigid transform given as 16 row-major numbers (either a plain list or {rows, cols, data})
  Pose transform(const YAML::Node& parent, const std::string& key) const {
    const YAML::Node n = need(parent, key);
    std::vector<double> d;
    if (n.IsMap()) {
      d = numbers(n, "data", 16);
    } else if (n.IsSequence() && n.size() == 4 && n[0].IsSequence()) {
      for (const auto& row : n) {
        if (!row.IsSequence() || row.size() != 4) throw InputError(path, lineOf(row), key + ": rows must hold 4 numbers");
        for (const auto& e : row) d.push_back(as<double>(e, key));
      }
    } else {
      d = numbers(parent, key, 16);
    }
    Eigen::Matrix4d T;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) T(r, c) = d[4 * r + c];
    const Mat3 R = T.topLeftCorner<3, 3>();
    if (!T.allFinite() || (R.transpose() * R - Mat3::Identity()).norm() > 1e-5 || R.determinant() < 0 ||
        (T.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9)
      throw InputError(path, lineOf(n), key + " is not a rigid transform (rotation must be orthonormal, last row 0 0 0 1)");
    return Pose::fromMatrix(T);
  }

  CameraModel camera(const YAML::Node& node, const std::string& coeff_key) const {
    CameraModel cam;
    const auto res = numbers(node, "resolution", 2);
    if (res[0] < 1 || res[1] < 1 || res[0] != std::floor(res[0]) || res[1] != std::floor(res[1]))
      throw InputError(path, lineOf(node["resolution"]), "resolution must be two positive integers");
    cam.width = static_cast<int>(res[0]);
    cam.height = static_cast<int>(res[1]);
    if (has(node, "camera_model")) {
      const auto m = as<std::string>(node["camera_model"], "camera_model");
      if (m != "pinhole") throw InputError(path, lineOf(node["camera_model"]), "camera_model '" + m + "' is not supported (pinhole only)");
    }
    const auto k = numbers(node, "intrinsics", 4);
    cam.fx = k[0];
    cam.fy = k[1];
    cam.cx = k[2];
    cam.cy = k[3];
    if (!(cam.fx > 0 && cam.fy > 0)) throw InputError(path, lineOf(node["intrinsics"]), "focal lengths must be > 0");
    if (!(cam.cx >= 0 && cam.cx <= cam.width && cam.cy >= 0 && cam.cy <= cam.height))
      throw InputError(path, lineOf(node["intrinsics"]),
                       "principal point (" + fmt(cam.cx) + ", " + fmt(cam.cy) + ") lies outside the " +
                           std::to_string(cam.width) + " x " + std::to_string(cam.height) + " image");
    const std::string model = as<std::string>(need(node, "distortion_model"), "distortion_model");
    try {
      cam.model = parseDistortionModel(model);
    } catch (const ConfigError& e) {
      throw InputError(path, lineOf(node["distortion_model"]), e.what());
    }
    cam.coeffs = has(node, coeff_key) ? numbers(node, coeff_key) : std::vector<double>{};
    const size_t nc = cam.coeffs.size();
    const bool ok = cam.model == DistortionModel::None ? (nc == 0 || nc == 4 || nc == 5)
                    : cam.model == DistortionModel::RadTan ? (nc == 4 || nc == 5)
                                                           : nc == 4;
    if (!ok)
      throw InputError(path, lineOf(node), coeff_key + ": " + std::to_string(nc) + " coefficients do not fit model " +
                                               toString(cam.model));
    // a pinhole with all-zero coefficients is plain pinhole (EuRoC writes radial-tangential with zeros for it)
    bool all_zero = true;
    for (double c : cam.coeffs) all_zero = all_zero && c == 0.0;
    if (cam.model == DistortionModel::RadTan && all_zero) cam.model = DistortionModel::None;
    if (cam.model == DistortionModel::None) cam.coeffs.clear();
    return cam;
  }
};

Doc open(const std::string& path) { return Doc{path, loadYaml(path)}; }

// Kalibr's names for the distortion models
std::string kalibrName(DistortionModel m) {
  switch (m) {
    case DistortionModel::None: return "none";
    case DistortionModel::RadTan: return "radial-tangential";
    case DistortionModel::Equidistant: return "equidistant";
  }
  return "none";
}

std::ofstream create(const std::string& path) {
  std::ofstream out(path);
  if (!out) throw InputError(path, 0, "cannot write file");
  out << std::setprecision(17);
  return out;
}

void finish(std::ofstream& out, const std::string& path) {
  out.close();
  if (!out) throw RuntimeFailure("cannot write " + path + ": the write failed (disk full?)");
}

template <typename V>
std::string list(const V& v) {
  std::ostringstream s;
  s << std::setprecision(17) << "[";
  for (size_t i = 0; i < v.size(); ++i) s << (i ? ", " : "") << v[i];
  s << "]";
  return s.str();
}

std::string matrixRows(const Pose& T, const std::string& indent) {
  const Eigen::Matrix4d M = T.matrix();
  std::ostringstream s;
  s << std::setprecision(17);
  for (int r = 0; r < 4; ++r) {
    s << (r == 0 ? "[" : indent);
    for (int c = 0; c < 4; ++c) s << M(r, c) << (c < 3 || r < 3 ? ", " : "]");
    if (r < 3) s << "\n";
  }
  return s.str();
}

std::vector<double> cameraIntrinsics(const CameraModel& c) { return {c.fx, c.fy, c.cx, c.cy}; }

// the physical ranges the readers hold values to
constexpr const char* kGravityWhy = "the magnitude of gravity on Earth's surface in m/s^2 is 9.78-9.83";
constexpr const char* kTimeShiftWhy = "Kalibr's camera-IMU time shift in seconds; real rigs are off by milliseconds";

ImuNoise readNoise(const Doc& d, const YAML::Node& n, const char* rate_key) {
  ImuNoise imu;
  imu.gyro_noise = d.positive(n, "gyroscope_noise_density");
  imu.gyro_walk = d.positive(n, "gyroscope_random_walk");
  imu.accel_noise = d.positive(n, "accelerometer_noise_density");
  imu.accel_walk = d.positive(n, "accelerometer_random_walk");
  imu.rate_hz = d.within(n, rate_key, 1.0, 1e5, "an IMU rate in Hz");
  return imu;
}

}  // namespace

// ---------------------------------------------------------------- tagvio rig file

Calibration readCalibrationYaml(const std::string& path) {
  const Doc d = open(path);
  Calibration c;
  const YAML::Node cam = d.need(d.root, "camera");
  c.camera = d.camera(cam, "distortion_coefficients");
  c.camera_rate_hz = d.within(cam, "rate_hz", 0.1, 1e4, "a frame rate in Hz");
  c.T_imu_cam = d.transform(d.root, "T_imu_cam");
  c.timeshift_cam_imu = d.within(d.root, "timeshift_cam_imu", -1.0, 1.0, kTimeShiftWhy);
  c.imu = readNoise(d, d.need(d.root, "imu"), "rate_hz");
  c.gravity = d.within(d.root, "gravity", 9.7, 9.9, kGravityWhy);
  if (d.has(d.root, "extra_cameras")) {
    const YAML::Node list = d.root["extra_cameras"];
    if (!list.IsSequence()) throw InputError(path, list.Mark().line + 1, "extra_cameras must be a list");
    for (const YAML::Node& n : list) {
      CameraCalibration e;
      e.camera = d.camera(n, "distortion_coefficients");
      e.T_imu_cam = d.transform(n, "T_imu_cam");
      e.timeshift_cam_imu = d.within(n, "timeshift_cam_imu", -1.0, 1.0, kTimeShiftWhy);
      c.extra_cameras.push_back(e);
    }
  }
  return c;
}

void writeCalibrationYaml(const std::string& path, const Calibration& c) {
  auto out = create(path);
  out << "# tagvio rig calibration. Frames: p_imu = T_imu_cam * p_cam. Pixels: OpenCV convention.\n"
      << "camera:\n"
      << "  camera_model: pinhole\n"
      << "  resolution: " << list(std::vector<int>{c.camera.width, c.camera.height}) << "  # [px]\n"
      << "  intrinsics: " << list(cameraIntrinsics(c.camera)) << "  # fx, fy, cx, cy [px]\n"
      << "  distortion_model: " << kalibrName(c.camera.model) << "\n"
      << "  distortion_coefficients: " << list(c.camera.coeffs) << "\n"
      << "  rate_hz: " << c.camera_rate_hz << "\n"
      << "T_imu_cam: # row-major 4x4, camera pose in the IMU frame [m]\n"
      << "  " << matrixRows(c.T_imu_cam, "   ") << "\n"
      << "timeshift_cam_imu: " << c.timeshift_cam_imu << "  # t_imu = t_cam + shift [s]\n"
      << "imu:\n"
      << "  gyroscope_noise_density: " << c.imu.gyro_noise << "  # [rad/s/sqrt(Hz)]\n"
      << "  gyroscope_random_walk: " << c.imu.gyro_walk << "  # [rad/s^2/sqrt(Hz)]\n"
      << "  accelerometer_noise_density: " << c.imu.accel_noise << "  # [m/s^2/sqrt(Hz)]\n"
      << "  accelerometer_random_walk: " << c.imu.accel_walk << "  # [m/s^3/sqrt(Hz)]\n"
      << "  rate_hz: " << c.imu.rate_hz << "\n"
      << "gravity: " << c.gravity << "  # [m/s^2]\n";
  if (!c.extra_cameras.empty()) out << "extra_cameras:  # cam1, cam2, ...\n";
  for (const CameraCalibration& e : c.extra_cameras)
    out << "  - camera_model: pinhole\n"
        << "    resolution: " << list(std::vector<int>{e.camera.width, e.camera.height}) << "  # [px]\n"
        << "    intrinsics: " << list(cameraIntrinsics(e.camera)) << "  # fx, fy, cx, cy [px]\n"
        << "    distortion_model: " << kalibrName(e.camera.model) << "\n"
        << "    distortion_coefficients: " << list(e.camera.coeffs) << "\n"
        << "    T_imu_cam: # row-major 4x4 [m]\n"
        << "      " << matrixRows(e.T_imu_cam, "       ") << "\n"
        << "    timeshift_cam_imu: " << e.timeshift_cam_imu << "  # [s]\n";
  finish(out, path);
}

// ---------------------------------------------------------------- EuRoC sensor.yaml

namespace {
// one camera's sensor.yaml, its pose taken into the IMU frame of the imu0 file; its rate_hz into *rate_hz
CameraCalibration readEurocCamera(const Doc& dc, const Doc& di, double* rate_hz) {
  CameraCalibration c;
  c.camera = dc.camera(dc.root, "distortion_coefficients");
  *rate_hz = dc.within(dc.root, "rate_hz", 0.1, 1e4, "a frame rate in Hz");
  const Pose T_body_cam = dc.transform(dc.root, "T_BS");
  if (dc.has(dc.root, "timeshift_cam_imu"))
    c.timeshift_cam_imu = dc.within(dc.root, "timeshift_cam_imu", -1.0, 1.0, kTimeShiftWhy);
  const Pose T_body_imu = di.has(di.root, "T_BS") ? di.transform(di.root, "T_BS") : Pose::Identity();
  // T_imu_cam = T_imu_body * T_body_cam
  c.T_imu_cam = T_body_imu.inverse() * T_body_cam;
  return c;
}
}  // namespace

Calibration readEurocCalibration(const std::string& cam_yaml, const std::string& imu_yaml) {
  const Doc dc = open(cam_yaml);
  const Doc di = open(imu_yaml);
  Calibration c;
  const CameraCalibration cam0 = readEurocCamera(dc, di, &c.camera_rate_hz);
  c.camera = cam0.camera;
  c.T_imu_cam = cam0.T_imu_cam;
  c.timeshift_cam_imu = cam0.timeshift_cam_imu;
  c.imu = readNoise(di, di.root, "rate_hz");
  if (di.has(di.root, "gravity")) c.gravity = di.within(di.root, "gravity", 9.7, 9.9, kGravityWhy);
  return c;
}

CameraCalibration readEurocCameraYaml(const std::string& cam_yaml, const std::string& imu_yaml) {
  double rate = 0.0;
  return readEurocCamera(open(cam_yaml), open(imu_yaml), &rate);
}

void writeEurocCameraYaml(const std::string& path, const Calibration& calib, int camera) {
  const CameraCalibration c = calib.cameraCalibration(camera);
  const std::string name = "cam" + std::to_string(camera);
  auto out = create(path);
  out << "# EuRoC/ASL sensor.yaml for " << name << ", written by tagvio (body frame = IMU frame)\n"
      << "sensor_type: camera\n"
      << "comment: " << name << "\n"
      << "T_BS:\n"
      << "  cols: 4\n"
      << "  rows: 4\n"
      << "  data: " << matrixRows(c.T_imu_cam, "         ") << "\n"
      << "rate_hz: " << calib.camera_rate_hz << "\n"
      << "resolution: " << list(std::vector<int>{c.camera.width, c.camera.height}) << "\n"
      << "camera_model: pinhole\n"
      << "intrinsics: " << list(cameraIntrinsics(c.camera)) << " #fu, fv, cu, cv\n"
      // EuRoC readers know radial-tangential and equidistant: a plain pinhole is radial-tangential with zeros
      << "distortion_model: "
      << (c.camera.model == DistortionModel::None ? "radial-tangential" : kalibrName(c.camera.model)) << "\n"
      << "distortion_coefficients: "
      << list(c.camera.model == DistortionModel::None ? std::vector<double>(4, 0.0) : c.camera.coeffs) << "\n"
      << "# tagvio extension: t_imu = t_cam + timeshift_cam_imu [s]\n"
      << "timeshift_cam_imu: " << c.timeshift_cam_imu << "\n";
  finish(out, path);
}

void writeEurocImuYaml(const std::string& path, const Calibration& c) {
  auto out = create(path);
  out << "# EuRoC/ASL sensor.yaml for imu0, written by tagvio\n"
      << "sensor_type: imu\n"
      << "comment: imu0\n"
      << "T_BS:\n"
      << "  cols: 4\n"
      << "  rows: 4\n"
      << "  data: " << matrixRows(Pose::Identity(), "         ") << "\n"
      << "rate_hz: " << c.imu.rate_hz << "\n"
      << "gyroscope_noise_density: " << c.imu.gyro_noise << "     # [ rad / s / sqrt(Hz) ]\n"
      << "gyroscope_random_walk: " << c.imu.gyro_walk << "       # [ rad / s^2 / sqrt(Hz) ]\n"
      << "accelerometer_noise_density: " << c.imu.accel_noise << "  # [ m / s^2 / sqrt(Hz) ]\n"
      << "accelerometer_random_walk: " << c.imu.accel_walk << "    # [ m / s^3 / sqrt(Hz) ]\n"
      << "# tagvio extension: magnitude of gravity [m/s^2]\n"
      << "gravity: " << c.gravity << "\n";
  finish(out, path);
}

// ---------------------------------------------------------------- Kalibr

Calibration readKalibrCamchain(const std::string& camchain_yaml, const ImuNoise& imu_defaults) {
  const Doc d = open(camchain_yaml);
  const YAML::Node cam = d.need(d.root, "cam0");
  Calibration c;
  c.camera = d.camera(cam, "distortion_coeffs");
  // Kalibr stores T_cam_imu (p_cam = T_cam_imu p_imu); tagvio keeps its inverse
  c.T_imu_cam = d.transform(cam, "T_cam_imu").inverse();
  if (d.has(cam, "timeshift_cam_imu")) c.timeshift_cam_imu = d.number(cam, "timeshift_cam_imu");
  if (d.has(cam, "rate_hz")) c.camera_rate_hz = d.positive(cam, "rate_hz");
  // cam1, cam2, ...: each with its own T_cam_imu (a camchain-imucam file has it for every camera)
  for (int k = 1; d.has(d.root, "cam" + std::to_string(k)); ++k) {
    const YAML::Node n = d.need(d.root, "cam" + std::to_string(k));
    CameraCalibration e;
    e.camera = d.camera(n, "distortion_coeffs");
    e.T_imu_cam = d.transform(n, "T_cam_imu").inverse();
    if (d.has(n, "timeshift_cam_imu")) e.timeshift_cam_imu = d.number(n, "timeshift_cam_imu");
    c.extra_cameras.push_back(e);
  }
  c.imu = imu_defaults;
  return c;
}

ImuNoise readKalibrImuYaml(const std::string& imu_yaml) {
  const Doc d = open(imu_yaml);
  const YAML::Node n = d.has(d.root, "imu0") ? d.root["imu0"] : d.root;
  return readNoise(d, n, "update_rate");
}

void writeKalibrCamchain(const std::string& path, const Calibration& calib) {
  auto out = create(path);
  out << "# Kalibr camchain-imucam.yaml written by tagvio\n";
  for (int k = 0; k < calib.numCameras(); ++k) {
    const CameraCalibration c = calib.cameraCalibration(k);
    const std::string name = "cam" + std::to_string(k);
    out << name << ":\n"
        << "  T_cam_imu:\n";
    const Eigen::Matrix4d M = c.T_imu_cam.inverse().matrix();
    for (int r = 0; r < 4; ++r) out << "  - " << list(std::vector<double>{M(r, 0), M(r, 1), M(r, 2), M(r, 3)}) << "\n";
    out << "  camera_model: pinhole\n"
        << "  distortion_coeffs: " << list(c.camera.coeffs) << "\n"
        << "  distortion_model: "
        << (c.camera.model == DistortionModel::RadTan ? "radtan" : kalibrName(c.camera.model)) << "\n"
        << "  intrinsics: " << list(cameraIntrinsics(c.camera)) << "\n"
        << "  resolution: " << list(std::vector<int>{c.camera.width, c.camera.height}) << "\n"
        << "  rostopic: /" << name << "/image_raw\n"
        << "  timeshift_cam_imu: " << c.timeshift_cam_imu << "\n";
  }
  finish(out, path);
}

}  // namespace tagvio
