// Recordings in the forms users have them: `tagvio simulate --bag` writes the dataset as a ROS 1 bag, and
// `tagvio run` on it gives the estimates of the folder (byte for byte); `--calib` with a Kalibr camchain written by
// hand from the EuRoC calibration gives the folder's estimates too; a bag without the topics lists the ones it has;
// `tagvio detect` turns images into corner files that replay like the images.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "cli_helpers.hpp"
#include "tagvio/io/calibration_io.hpp"

#include <sys/wait.h>
#include <unistd.h>

namespace {
namespace fs = std::filesystem;

using Result = tagvio::test::CliResult;
using tagvio::test::runCli;
using tagvio::test::slurp;
std::vector<std::vector<double>> rows(const fs::path& p) { return tagvio::test::csvRows(p); }

// a 3 s rendered table dataset, written as a folder and as a bag (once per test program)
const fs::path& dataset() {
  static const fs::path d = [] {
    const fs::path dir = fs::temp_directory_path() / ("tagvio_bag_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const Result r = runCli("simulate --scene " + std::string(TAGVIO_SOURCE_DIR) +
                            "/scenes/table.xml --duration 3 --seed 5 --quiet --bag --out " + (dir / "D").string());
    EXPECT_EQ(r.code, 0) << r.output;
    return dir;
  }();
  return d;
}

}  // namespace

TEST(Rosbag, SimulatedBagRunsLikeItsFolder) {
  const fs::path& d = dataset();
  ASSERT_TRUE(fs::exists(d / "D" / "data.bag"));
  EXPECT_FALSE(fs::exists(d / "D" / "data.bag.partial"));
  Result folder = runCli("run " + (d / "D").string() + " --out " + (d / "EF").string());
  ASSERT_EQ(folder.code, 0) << folder.output;
  Result bag = runCli("run " + (d / "D" / "data.bag").string() + " --out " + (d / "EB").string());
  ASSERT_EQ(bag.code, 0) << bag.output;
  EXPECT_NE(bag.output.find("ROS bag"), std::string::npos) << bag.output;
  EXPECT_NE(bag.output.find("60 frames on /cam0/image_raw"), std::string::npos) << bag.output;
  EXPECT_NE(bag.output.find("position RMSE"), std::string::npos) << "ground truth from the folder beside the bag";
  const std::string a = slurp(d / "EF" / "states.csv"), b = slurp(d / "EB" / "states.csv");
  EXPECT_GT(rows(d / "EF" / "states.csv").size(), 50u);
  EXPECT_EQ(a, b) << "the bag and the folder give the same estimates";
  EXPECT_EQ(slurp(d / "EF" / "frames.csv"), slurp(d / "EB" / "frames.csv"));
}

TEST(Rosbag, MissingTopicsAreListed) {
  const fs::path& d = dataset();
  const Result r = runCli("run " + (d / "D" / "data.bag").string() + " --image-topic /camera/image");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("no sensor_msgs/Image or CompressedImage on topic /camera/image"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("/cam0/image_raw (sensor_msgs/Image), /imu0 (sensor_msgs/Imu)"), std::string::npos) << r.output;
  // a bag on its own carries no calibration
  fs::create_directories(d / "alone");
  fs::copy_file(d / "D" / "data.bag", d / "alone" / "x.bag", fs::copy_options::overwrite_existing);
  const Result c = runCli("run " + (d / "alone" / "x.bag").string());
  EXPECT_EQ(c.code, 2) << c.output;
  EXPECT_NE(c.output.find("carries no calibration"), std::string::npos) << c.output;
}

// EuRoC's cam0 calibration as Kalibr writes it (T_cam_imu, the inverse of the folder's T_BS), typed in by hand with
// the simulator's undistorted camera, and the ADIS16448 imu.yaml
TEST(Rosbag, KalibrCalibrationGivesTheFolderEstimates) {
  const fs::path& d = dataset();
  std::ofstream(d / "camchain-imucam.yaml") << R"(cam0:
  T_cam_imu:
  - [0.0148655429818, 0.999557249008, -0.0257744366974, 0.0652229868414]
  - [-0.999880929698, 0.0149672133247, 0.00375618835797, -0.0207063833142]
  - [0.00414029679422, 0.025715529948, 0.999660727178, -0.00805460815252]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: []
  camera_model: pinhole
  distortion_coeffs: []
  distortion_model: none
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
  timeshift_cam_imu: 0.0
)";
  std::ofstream(d / "imu.yaml") << R"(imu0:
  accelerometer_noise_density: 2.0e-3
  accelerometer_random_walk: 3.0e-3
  gyroscope_noise_density: 1.6968e-04
  gyroscope_random_walk: 1.9393e-05
  rostopic: /imu0
  update_rate: 200.0
)";
  Result folder = runCli("run " + (d / "D").string() + " --out " + (d / "KF").string());
  ASSERT_EQ(folder.code, 0) << folder.output;
  for (const std::string& src : {(d / "D").string(), (d / "D" / "data.bag").string()}) {
    const fs::path out = d / ("K" + std::to_string(src.size()));
    const Result k = runCli("run " + src + " --calib " + (d / "camchain-imucam.yaml").string() + " --imu " +
                            (d / "imu.yaml").string() + " --out " + out.string());
    ASSERT_EQ(k.code, 0) << k.output;
    const auto a = rows(d / "KF" / "states.csv"), b = rows(out / "states.csv");
    ASSERT_EQ(a.size(), b.size()) << src;
    ASSERT_GT(a.size(), 50u);
    double worst = 0;
    for (size_t i = 0; i < a.size(); ++i)
      for (size_t j = 1; j < 4; ++j) worst = std::max(worst, std::abs(a[i][j] - b[i][j]));
    EXPECT_LT(worst, 1e-6) << src << ": position differs by " << worst << " m (the typed T_cam_imu has 12 digits)";
  }
  const Result no_calib = runCli("run " + (d / "D").string() + " --imu " + (d / "imu.yaml").string());
  EXPECT_EQ(no_calib.code, 2) << no_calib.output;
  EXPECT_NE(no_calib.output.find("--imu needs --calib"), std::string::npos) << no_calib.output;
}

// the detector alone, then the filter on its corner files: the folder's estimates (to round-off: the calibration
// goes through sensor.yaml files)
TEST(Detect, CornerFilesReplayLikeTheImages) {
  const fs::path& d = dataset();
  const Result det = runCli("detect " + (d / "D").string() + " --quiet --out " + (d / "C").string());
  ASSERT_EQ(det.code, 0) << det.output;
  EXPECT_NE(det.output.find("detect: 60 images, 60 with tags, 180 detections (family tag36h11)"), std::string::npos)
      << det.output;
  for (const char* f : {"imu0.csv", "cam0_sensor.yaml", "imu0_sensor.yaml", "detections.csv"}) EXPECT_TRUE(fs::exists(d / "C" / f)) << f;
  const Result folder = runCli("run " + (d / "D").string() + " --out " + (d / "CF").string());
  ASSERT_EQ(folder.code, 0) << folder.output;
  const Result replay = runCli("run " + (d / "C").string() + " --out " + (d / "CR").string());
  ASSERT_EQ(replay.code, 0) << replay.output;
  EXPECT_NE(replay.output.find("tag sizes of 3 tags taken from the corner files"), std::string::npos) << replay.output;
  EXPECT_EQ(slurp(d / "CF" / "frames.csv"), slurp(d / "CR" / "frames.csv")) << "the same detections, frame by frame";
  const auto a = rows(d / "CF" / "states.csv"), b = rows(d / "CR" / "states.csv");
  ASSERT_EQ(a.size(), b.size());
  ASSERT_GT(a.size(), 50u);
  double worst = 0;
  for (size_t i = 0; i < a.size(); ++i)
    for (size_t j = 1; j < 4; ++j) worst = std::max(worst, std::abs(a[i][j] - b[i][j]));
  EXPECT_LT(worst, 1e-9) << "position differs by " << worst << " m";
  // the same calibration as a Kalibr camchain (--calib): the same estimates, with the IMU noise of the corner
  // recording's own imu0_sensor.yaml (not the defaults)
  const tagvio::Calibration own =
      tagvio::readEurocCalibration((d / "C" / "cam0_sensor.yaml").string(), (d / "C" / "imu0_sensor.yaml").string());
  tagvio::writeKalibrCamchain((d / "camchain.yaml").string(), own);
  const Result kalibr =
      runCli("run " + (d / "C").string() + " --calib " + (d / "camchain.yaml").string() + " --out " + (d / "CK").string());
  ASSERT_EQ(kalibr.code, 0) << kalibr.output;
  EXPECT_EQ(kalibr.output.find("IMU noise and rate: the defaults"), std::string::npos) << kalibr.output;
  const auto k = rows(d / "CK" / "states.csv");
  ASSERT_EQ(k.size(), b.size());
  worst = 0;
  for (size_t i = 0; i < k.size(); ++i)
    for (size_t j = 1; j < 4; ++j) worst = std::max(worst, std::abs(k[i][j] - b[i][j]));
  EXPECT_LT(worst, 1e-6) << "position differs by " << worst << " m";
}

// the real AprilGrid photo: all 36 tags, each image counted, an overlay of the photo's size. With no
// configuration: the target.yaml beside the image is the board, so the family is aprilgrid and every corner carries
// its board position (as Kalibr keeps a board's images)
TEST(Detect, RealAprilGridImageWithOverlay) {
  const fs::path& d = dataset();
  const Result r = runCli("detect " + std::string(TAGVIO_SHARED_DATA_DIR) + "/euroc_aprilgrid_image --overlay --out " +
                          (d / "G").string());
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_NE(r.output.find("family aprilgrid, for the board of"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("cam0_1403709395937837056.png: 36 tags"), std::string::npos) << r.output;
  const cv::Mat overlay = cv::imread((d / "G" / "overlay" / "1403709395937837056.png").string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(overlay.empty());
  EXPECT_EQ(overlay.cols, 752);
  EXPECT_EQ(overlay.rows, 480);
  std::ifstream csv(d / "G" / "cam0" / "1403709395937837056.csv");
  long corners = 0, on_board = 0;
  for (std::string line; std::getline(csv, line);) {
    if (line.empty() || line[0] == '#') continue;
    ++corners;
    on_board += line.find(",6,6,0.08") != std::string::npos;  // ts,tag_rows,tag_cols,tag_size,...
  }
  EXPECT_EQ(corners, 36 * 4);
  EXPECT_EQ(on_board, corners);
  const Result empty = runCli("detect " + (d / "G" / "cam0").string() + " --out " + (d / "H").string());
  EXPECT_EQ(empty.code, 2) << empty.output;
  EXPECT_NE(empty.output.find("no images"), std::string::npos) << empty.output;
}

namespace {
// a field of metrics.json (a number)
double jsonField(const fs::path& p, const std::string& key) {
  const std::string s = slurp(p);
  const auto at = s.find("\"" + key + "\": ");
  return at == std::string::npos ? std::nan("") : std::stod(s.substr(at + key.size() + 4));
}
}  // namespace

// `tagvio eval` against a truth that knows no tags (a TUM trajectory, a pose-only motion-capture CSV): aligned with
// SE(3), its position RMSE is the one an independent script (tools/ape.py, numpy) computes; without an alignment it
// refuses; a known time shift of the estimate is found by --time-offset auto
TEST(Eval, AnyTrajectoryAsGroundTruth) {
  const fs::path& d = dataset();
  const Result run = runCli("run " + (d / "D").string() + " --out " + (d / "T").string());
  ASSERT_EQ(run.code, 0) << run.output;
  const std::string gt_csv = (d / "D" / "mav0" / "state_groundtruth_estimate0" / "data.csv").string();
  // a pose-only motion-capture file: the first 8 columns
  {
    std::ifstream in(gt_csv);
    std::ofstream out(d / "mocap.csv");
    for (std::string line; std::getline(in, line);) {
      std::stringstream ss(line);
      std::string f, row;
      for (int k = 0; k < 8 && std::getline(ss, f, ','); ++k) row += (k ? "," : "") + f;
      out << row << "\n";
    }
  }
  const std::string est = (d / "T" / "trajectory.tum").string();
  const Result ev = runCli("eval --gt " + (d / "mocap.csv").string() + " --est " + est + " --align se3 --no-plot --out " +
                           (d / "V").string());
  ASSERT_EQ(ev.code, 0) << ev.output;
  EXPECT_NE(ev.output.find("velocity RMSE          n/a"), std::string::npos) << ev.output;
  EXPECT_NE(ev.output.find("mean NEES pose/pos/rot/vel  n/a"), std::string::npos) << "no NEES after an alignment";
  const double ours = jsonField(d / "V" / "metrics.json", "ate_position_rmse_m");
  Result py;
  {
    FILE* p = popen(("/usr/bin/python3 " + std::string(TAGVIO_SOURCE_DIR) + "/tools/ape.py " + (d / "mocap.csv").string() +
                     " " + est + " 2>&1").c_str(), "r");
    ASSERT_NE(p, nullptr);
    std::array<char, 512> buf{};
    while (fgets(buf.data(), buf.size(), p)) py.output += buf.data();
    py.code = pclose(p);
  }
  std::stringstream ps(py.output);
  long n = 0;
  double rmse = 0, mx = 0;
  ps >> n >> rmse >> mx;
  ASSERT_GT(n, 50) << py.output;
  EXPECT_NEAR(ours, rmse, 1e-9) << py.output;
  EXPECT_GT(ours, 1e-5);

  const Result unaligned = runCli("eval --gt " + (d / "mocap.csv").string() + " --est " + est + " --no-plot");
  EXPECT_EQ(unaligned.code, 2) << unaligned.output;
  EXPECT_NE(unaligned.output.find("use --align se3"), std::string::npos) << unaligned.output;

  // the estimate's stamps 23 ms late: auto finds -23 ms
  {
    std::ifstream in(est);
    std::ofstream out(d / "late.tum");
    out.precision(17);
    for (std::string line; std::getline(in, line);) {
      if (line.empty() || line[0] == '#') continue;
      std::stringstream ss(line);
      double v[8];
      for (double& x : v) ss >> x;
      out << v[0] + 0.023;
      for (int k = 1; k < 8; ++k) out << " " << v[k];
      out << "\n";
    }
  }
  const Result late = runCli("eval --gt " + gt_csv + " --est " + (d / "late.tum").string() +
                             " --align se3 --time-offset auto --no-plot --out " + (d / "L").string());
  ASSERT_EQ(late.code, 0) << late.output;
  // within 1 ms: at ~0.3 m/s a millisecond moves the positions 0.3 mm, below this 3 s run's 0.6 mm error
  EXPECT_NEAR(jsonField(d / "L" / "metrics.json", "time_offset_s"), -0.023, 1e-3) << late.output;
  EXPECT_NEAR(jsonField(d / "L" / "metrics.json", "ate_position_rmse_m"), ours, 0.2 * ours) << late.output;
}
