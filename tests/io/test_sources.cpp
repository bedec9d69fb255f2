// File sources, the strict CSV reader and calibration I/O: real EuRoC imu_april data and small broken files.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "tagvio/io/calibration_io.hpp"
#include "tagvio/core/csv.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/io/sources.hpp"

namespace fs = std::filesystem;
using namespace tagvio;

namespace {

const std::string kApril = std::string(TAGVIO_SHARED_DATA_DIR) + "/euroc_imu_april";

// a fresh temporary folder per test, removed at the end
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = fs::temp_directory_path() / ("tagvio_front_" + std::string(info->test_suite_name()) + "_" + info->name() +
                                         "_" + std::to_string(::getpid()));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  std::string file(const std::string& name, const std::string& content) const {
    const fs::path p = path_ / name;
    fs::create_directories(p.parent_path());
    std::ofstream(p) << content;
    return p.string();
  }
  std::string str() const { return path_.string(); }
  fs::path path() const { return path_; }

 private:
  fs::path path_;
};

// the InputError thrown by f() must name `file` and `:line`
template <typename F>
void expectInputError(F f, const std::string& file, long line) {
  try {
    f();
    FAIL() << "no InputError for " << file;
  } catch (const InputError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(fs::path(file).filename().string()), std::string::npos) << msg;
    if (line > 0) {
      EXPECT_NE(msg.find(":" + std::to_string(line) + ":"), std::string::npos) << msg;
    }
  }
}

const char* kImuHeader = "#ts,wx,wy,wz,ax,ay,az\n";

}  // namespace

// ---------------------------------------------------------------- real data

TEST(CornerCsvSource, LoadsEurocImuApril) {
  CornerCsvSource src(kApril);
  // 14375 lines minus the header; 1439 frame files
  EXPECT_EQ(src.numImu(), 14374u);
  EXPECT_EQ(src.numFrames(), 1439u);
  EXPECT_EQ(src.grid().rows, 6);
  EXPECT_EQ(src.grid().cols, 6);
  EXPECT_DOUBLE_EQ(src.grid().tag_size, 0.088);
  EXPECT_DOUBLE_EQ(src.grid().spacing, 0.3);
  EXPECT_NEAR(src.calibration().camera.fx, 458.654, 1e-9);
  EXPECT_EQ(src.calibration().camera.model, DistortionModel::RadTan);
  EXPECT_NEAR(src.calibration().imu.gyro_noise, 1.6968e-4, 1e-12);
  EXPECT_NEAR(src.calibration().T_imu_cam.p.x(), -0.0216401454975, 1e-12);

  long n_imu = 0, n_frames = 0, n_dets = 0;
  int64_t prev = INT64_MIN;
  while (auto e = src.next()) {
    const int64_t t = eventTimeNs(*e, src.calibration());
    EXPECT_GE(t, prev);
    prev = t;
    if (std::holds_alternative<ImuSample>(*e)) {
      ++n_imu;
    } else {
      const auto& f = std::get<CameraFrame>(*e);
      ASSERT_TRUE(f.detections.has_value());
      EXPECT_TRUE(f.image.empty());
      ++n_frames;
      for (const auto& d : *f.detections) {
        ++n_dets;
        ASSERT_GE(d.id, 0);
        ASSERT_LE(d.id, 35);
      }
    }
  }
  EXPECT_EQ(n_imu, 14374);
  EXPECT_EQ(n_frames, 1439);
  // 179524 corner rows / 4 (counted with awk over the files)
  EXPECT_EQ(n_dets, 44881);
}

// the board points are the known grid: tag (r, c) has its bottom-left corner at pitch * (c, r), pitch = 1.3 * size
TEST(CornerCsvSource, BoardPointsAreTheKnownGrid) {
  CornerCsvSource src(kApril);
  const double s = 0.088, pitch = 0.088 * 1.3;
  ASSERT_EQ(src.boardCorners().size(), 36u);
  for (const auto& [id, c] : src.boardCorners()) {
    const Vec3 bl(pitch * (id % 6), pitch * (id / 6), 0.0);
    EXPECT_LT((c[0] - bl).norm(), 1e-6) << id;
    EXPECT_LT((c[1] - (bl + Vec3(s, 0, 0))).norm(), 1e-6) << id;
    EXPECT_LT((c[2] - (bl + Vec3(s, s, 0))).norm(), 1e-6) << id;
    EXPECT_LT((c[3] - (bl + Vec3(0, s, 0))).norm(), 1e-6) << id;
  }
  const auto poses = src.boardTagPoses();
  EXPECT_LT((poses.at(7).p - Vec3(pitch + s / 2, pitch + s / 2, 0)).norm(), 1e-6);
}

// does kp carry AprilTag's +0.5 px? fit the whole board per frame (OpenCV PnP, EuRoC intrinsics + radtan) with the
// corners as given and shifted by -0.5 / +0.5 px; the right convention gives the smallest residual.
TEST(CornerCsvSource, CornerCsvPixelConvention) {
  CornerCsvSource src(kApril);
  const CameraModel& cam = src.calibration().camera;
  const cv::Matx33d K(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  const std::vector<double> dist(cam.coeffs.begin(), cam.coeffs.end());
  const double shifts[3] = {0.0, -0.5, +0.5};
  double sum_rms[3] = {0, 0, 0};
  int better_than_minus[1] = {0};
  int used = 0, frame_no = 0;
  while (auto e = src.next()) {
    const auto* f = std::get_if<CameraFrame>(&*e);
    if (!f || f->detections->size() < 12 || (frame_no++ % 5) != 0) continue;
    std::vector<cv::Point3d> obj;
    std::vector<cv::Point2d> px;
    for (const auto& d : *f->detections)
      for (int k = 0; k < 4; ++k) {
        const Vec3& b = src.boardCorners().at(d.id)[k];
        obj.emplace_back(b.x(), b.y(), b.z());
        px.emplace_back(d.corners_px[k].x(), d.corners_px[k].y());
      }
    double rms[3];
    for (int s = 0; s < 3; ++s) {
      std::vector<cv::Point2d> shifted = px;
      for (auto& p : shifted) p += cv::Point2d(shifts[s], shifts[s]);
      cv::Vec3d rvec, tvec;
      ASSERT_TRUE(cv::solvePnP(obj, shifted, K, dist, rvec, tvec, false, cv::SOLVEPNP_SQPNP));
      cv::solvePnPRefineLM(obj, shifted, K, dist, rvec, tvec);
      std::vector<cv::Point2d> proj;
      cv::projectPoints(obj, rvec, tvec, K, dist, proj);
      double ss = 0;
      for (size_t i = 0; i < proj.size(); ++i) {
        const cv::Point2d r = proj[i] - shifted[i];
        ss += r.dot(r);
      }
      rms[s] = std::sqrt(ss / proj.size());
      sum_rms[s] += rms[s];
    }
    better_than_minus[0] += rms[0] < rms[1];
    ++used;
  }
  ASSERT_GT(used, 50);
  const double m0 = sum_rms[0] / used, mm = sum_rms[1] / used, mp = sum_rms[2] / used;
  std::printf("[ corners ] %d frames: mean board-PnP rms %.4f px as given, %.4f px shifted -0.5, %.4f px shifted +0.5; "
              "as-given better than -0.5 in %d frames\n",
              used, m0, mm, mp, better_than_minus[0]);
  // the finding documented in sources.hpp: the data is already in the OpenCV convention
  EXPECT_EQ(CornerCsvSource::pixel_shift_px, 0.0);
  // removing an AprilTag +0.5 px (shift -0.5) makes the fit worse, in most frames and on average. the residual is
  // nearly flat in a common shift (the pose absorbs most of it), so this is a weak test: see sources.hpp.
  EXPECT_LT(m0, mm);
  EXPECT_GT(better_than_minus[0], used / 2);
}

TEST(CornerCsvSource, TimeWindowAndCalibrationOverride) {
  SourceOptions o;
  o.t_begin_ns = 1404733430000000000;
  o.t_end_ns = 1404733431000000000;
  Calibration c;
  c.timeshift_cam_imu = 0.0;
  c.camera.fx = 400;
  o.calibration = c;
  CornerCsvSource src(kApril, o);
  EXPECT_EQ(src.calibration().camera.fx, 400);
  // 1 s of 200 Hz IMU and 20 Hz frames
  EXPECT_NEAR(double(src.numImu()), 200.0, 2.0);
  EXPECT_NEAR(double(src.numFrames()), 20.0, 1.0);
  while (auto e = src.next()) {
    const int64_t t = eventTimeNs(*e, src.calibration());
    EXPECT_GE(t, o.t_begin_ns);
    EXPECT_LE(t, o.t_end_ns);
  }
}

// ---------------------------------------------------------------- strict CSV

TEST(Csv, MissingFileNamesIt) {
  TempDir d;
  const std::string f = d.str() + "/nope.csv";
  expectInputError([&] { readImuCsv(f); }, f, 0);
}

TEST(Csv, WrongColumnCountNamesFileAndLine) {
  TempDir d;
  const std::string f = d.file("imu.csv", std::string(kImuHeader) + "1000,0,0,0,0,0,9.8\n2000,0,0,0,0,9.8\n");
  expectInputError([&] { readImuCsv(f); }, f, 3);
}

TEST(Csv, NonNumberNamesFileAndLine) {
  TempDir d;
  const std::string f =
      d.file("imu.csv", std::string(kImuHeader) + "1000,0,0,0,0,0,9.8\n\n2000,0,0,0,0,abc,9.8\n");
  expectInputError([&] { readImuCsv(f); }, f, 4);
  const std::string g = d.file("imu2.csv", std::string(kImuHeader) + "1000,0,0,0,0,0,9.8x\n");
  expectInputError([&] { readImuCsv(g); }, g, 2);
  const std::string h = d.file("imu3.csv", std::string(kImuHeader) + "1000.5,0,0,0,0,0,9.8\n");
  expectInputError([&] { readImuCsv(h); }, h, 2);
}

TEST(Csv, NanAndInfAreRejected) {
  TempDir d;
  const std::string f = d.file("imu.csv", std::string(kImuHeader) + "1000,0,0,0,0,0,9.8\n2000,nan,0,0,0,0,9.8\n");
  expectInputError([&] { readImuCsv(f); }, f, 3);
  const std::string g = d.file("imu2.csv", std::string(kImuHeader) + "1000,0,0,inf,0,0,9.8\n");
  expectInputError([&] { readImuCsv(g); }, g, 2);
  const std::string h = d.file("imu3.csv", std::string(kImuHeader) + "1000,0,0,0,0,0,1e999\n");
  expectInputError([&] { readImuCsv(h); }, h, 2);
}

TEST(Csv, OutOfOrderTimestampsAreRejected) {
  TempDir d;
  const std::string f = d.file(
      "imu.csv", std::string(kImuHeader) + "1000,0,0,0,0,0,9.8\n3000,0,0,0,0,0,9.8\n2000,0,0,0,0,0,9.8\n");
  expectInputError([&] { readImuCsv(f); }, f, 4);
  const std::string g = d.file("imu2.csv", std::string(kImuHeader) + "1000,0,0,0,0,0,9.8\n1000,0,0,0,0,0,9.8\n");
  expectInputError([&] { readImuCsv(g); }, g, 3);
}

TEST(Csv, AcceptsWindowsLineEndsAndSpaces) {
  TempDir d;
  const std::string f = d.file("imu.csv", "#ts,wx,wy,wz,ax,ay,az\r\n1000, 0.5 ,0,0,0,0,9.8\r\n2000,0,0,0,0,0,-1e-3\r\n");
  const auto v = readImuCsv(f);
  ASSERT_EQ(v.size(), 2u);
  EXPECT_EQ(v[0].gyro.x(), 0.5);
  EXPECT_EQ(v[1].accel.z(), -1e-3);
  EXPECT_EQ(v[1].t_ns, 2000);
}

// ---------------------------------------------------------------- broken folders

namespace {

// a minimal valid corner folder: 2 IMU samples and one frame with one tag
std::string writeCornerFolder(const TempDir& d, const std::string& frame_rows) {
  fs::copy_file(kApril + "/cam0_sensor.yaml", d.path() / "cam0_sensor.yaml");
  fs::copy_file(kApril + "/imu0_sensor.yaml", d.path() / "imu0_sensor.yaml");
  d.file("imu0.csv", std::string(kImuHeader) + "1000,0,0,0,0,0,9.8\n5001000,0,0,0,0,0,9.8\n");  // 200 Hz
  return d.file("cam0/5000.csv",
                "#ts,tag_rows,tag_cols,tag_size,tag_spacing,kp_x,kp_y,p_x,p_y,p_z,tag_id,corner_idx\n" + frame_rows);
}

const std::string kGoodTag =
    "5000,6,6,0.088,0.3,10,20,0,0,0,0,0\n5000,6,6,0.088,0.3,30,20,0.088,0,0,0,1\n"
    "5000,6,6,0.088,0.3,30,0,0.088,0.088,0,0,2\n5000,6,6,0.088,0.3,10,0,0,0.088,0,0,3\n";

}  // namespace

TEST(CornerCsvSource, SmallFolderMergesInTimeOrder) {
  TempDir d;
  writeCornerFolder(d, kGoodTag);
  CornerCsvSource src(d.str());
  auto e1 = src.next(), e2 = src.next(), e3 = src.next();
  ASSERT_TRUE(e1 && e2 && e3);
  EXPECT_FALSE(src.next());
  EXPECT_EQ(std::get<ImuSample>(*e1).t_ns, 1000);
  const auto& f = std::get<CameraFrame>(*e2);
  EXPECT_EQ(f.t_ns, 5000);
  ASSERT_EQ(f.detections->size(), 1u);
  EXPECT_EQ((*f.detections)[0].corners_px[1], Vec2(30, 20));  // passed through unchanged
  EXPECT_EQ(std::get<ImuSample>(*e3).t_ns, 5001000);
}

TEST(CornerCsvSource, BrokenFrameFileNamesFileAndLine) {
  TempDir d;
  const std::string f = writeCornerFolder(d, kGoodTag + "5000,6,6,0.088,0.3,10,nan,0,0,0,1,0\n");
  expectInputError([&] { CornerCsvSource s(d.str()); }, f, 6);
}

TEST(CornerCsvSource, BadCornerIndexNamesFileAndLine) {
  TempDir d;
  const std::string f = writeCornerFolder(d, "5000,6,6,0.088,0.3,10,20,0,0,0,0,4\n");
  expectInputError([&] { CornerCsvSource s(d.str()); }, f, 2);
}

TEST(CornerCsvSource, MissingImuFileNamesIt) {
  TempDir d;
  writeCornerFolder(d, kGoodTag);
  fs::remove(d.path() / "imu0.csv");
  expectInputError([&] { CornerCsvSource s(d.str()); }, d.str() + "/imu0.csv", 0);
}

TEST(EurocSource, ReadsSmallFolderLazily) {
  TempDir d;
  const fs::path m = d.path() / "mav0";
  fs::create_directories(m / "cam0" / "data");
  fs::create_directories(m / "imu0");
  // cam0 yaml with the tagvio timeshift extension: frames at 1500 ns + 1000 ns -> 2500 ns on the imu clock
  std::ifstream in(kApril + "/cam0_sensor.yaml");
  std::string cam_yaml((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  d.file("mav0/cam0/sensor.yaml", cam_yaml + "timeshift_cam_imu: 1.0e-6\n");
  fs::copy_file(kApril + "/imu0_sensor.yaml", m / "imu0" / "sensor.yaml");
  d.file("mav0/imu0/data.csv",
         "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],"
         "a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n1000,0,0,0,0,0,9.8\n5001000,0,0,0,0,0,9.8\n10001000,0,0,0,0,0,9.8\n");
  d.file("mav0/cam0/data.csv", "#timestamp [ns],filename\n1500,1500.png\n");
  cv::Mat img(480, 752, CV_8UC1, cv::Scalar(77));
  ASSERT_TRUE(cv::imwrite((m / "cam0" / "data" / "1500.png").string(), img));

  EurocSource src(d.str());
  EXPECT_NEAR(src.calibration().timeshift_cam_imu, 1e-6, 1e-15);
  EXPECT_EQ(src.sizeHint(), 4);
  std::vector<int64_t> t;
  while (auto e = src.next()) {
    t.push_back(eventTimeNs(*e, src.calibration()));
    if (const auto* f = std::get_if<CameraFrame>(&*e)) {
      EXPECT_EQ(f->image.type(), CV_8UC1);
      EXPECT_EQ(f->image.at<uint8_t>(10, 10), 77);
      EXPECT_EQ(f->t_ns, 1500);
    }
  }
  EXPECT_EQ(t, (std::vector<int64_t>{1000, 2500, 5001000, 10001000}));

  // a missing image is reported when reached, naming the file
  d.file("mav0/cam0/data.csv", "#timestamp [ns],filename\n1500,1500.png\n1600,1600.png\n");
  EurocSource src2(d.str());
  int frames_before_error = 0;
  auto drain = [&] {
    while (auto e = src2.next())
      if (std::holds_alternative<CameraFrame>(*e)) ++frames_before_error;
  };
  expectInputError(drain, (m / "cam0" / "data" / "1600.png").string(), 0);
  EXPECT_EQ(frames_before_error, 1);  // decoded ahead, but reported only when reached

  // out-of-order camera rows
  const std::string bad = d.file("mav0/cam0/data.csv", "#timestamp [ns],filename\n1600,1600.png\n1500,1500.png\n");
  expectInputError([&] { EurocSource s(d.str()); }, bad, 3);
}

// The streams are checked against each other before the first event: each wrong recording is refused naming the
// file, with the line of the sample where there is one, and the likely cause.
TEST(Sources, StreamsThatDoNotFitTogetherAreRefused) {
  auto imuRows = [](int64_t t0, int64_t step, int n) {
    std::string rows;
    for (int i = 0; i < n; ++i) rows += std::to_string(t0 + i * step) + ",0,0,0,0,0,9.8\n";
    return rows;
  };
  auto expectMessage = [](const auto& make, const std::string& file, long line, const std::string& words) {
    try {
      make();
      FAIL() << "no InputError (" << words << ")";
    } catch (const InputError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(fs::path(file).filename().string()), std::string::npos) << msg;
      if (line > 0) {
        EXPECT_NE(msg.find(":" + std::to_string(line) + ":"), std::string::npos) << msg;
      }
      EXPECT_NE(msg.find(words), std::string::npos) << msg;
    }
  };
  TempDir d;
  writeCornerFolder(d, kGoodTag);  // one frame at 5000 ns; imu0_sensor.yaml states 200 Hz
  const std::string imu = (d.path() / "imu0.csv").string();
  auto open = [&] { CornerCsvSource s(d.str()); };
  // timestamps in microseconds (5000 per 5 ms sample) and in milliseconds (5 per sample)
  d.file("imu0.csv", std::string(kImuHeader) + imuRows(0, 5000, 20));
  expectMessage(open, imu, 3, "microseconds");
  d.file("imu0.csv", std::string(kImuHeader) + imuRows(0, 5, 20));
  expectMessage(open, imu, 3, "milliseconds");
  // a 100 Hz IMU stated as 200 Hz
  d.file("imu0.csv", std::string(kImuHeader) + imuRows(0, 10'000'000, 20));
  expectMessage(open, imu, 3, "rate_hz");
  // a 0.2 s gap after the 5th sample (line 7 is the sample after it)
  d.file("imu0.csv", std::string(kImuHeader) + imuRows(0, 5'000'000, 5) + imuRows(220'000'000, 5'000'000, 10));
  expectMessage(open, imu, 7, "gap");
  // header only
  d.file("imu0.csv", std::string(kImuHeader));
  expectMessage(open, imu, 0, "IMU samples");
  // an IMU that ends 2 s before the frame
  fs::remove(d.path() / "cam0" / "5000.csv");
  d.file("cam0/3000000000.csv", "#ts,tag_rows,tag_cols,tag_size,tag_spacing,kp_x,kp_y,p_x,p_y,p_z,tag_id,corner_idx\n"
                                "3000000000,6,6,0.088,0.3,10,20,0,0,0,0,0\n");
  d.file("imu0.csv", std::string(kImuHeader) + imuRows(0, 5'000'000, 100));
  expectMessage(open, (d.path() / "cam0").string(), 0, "overlap");
}

// Values no real rig has are refused with the file and line of the key: gravity not ~9.81, a principal point
// outside the image, a time shift of more than a second.
TEST(CalibrationIo, ImpossibleValuesAreRefused) {
  TempDir d;
  std::ifstream ci(kApril + "/cam0_sensor.yaml"), ii(kApril + "/imu0_sensor.yaml");
  const std::string cam((std::istreambuf_iterator<char>(ci)), std::istreambuf_iterator<char>());
  const std::string imu((std::istreambuf_iterator<char>(ii)), std::istreambuf_iterator<char>());
  const std::string cam_path = d.file("cam.yaml", cam), imu_path = d.file("imu.yaml", imu);
  ASSERT_NO_THROW(readEurocCalibration(cam_path, imu_path));
  d.file("imu.yaml", imu + "gravity: 1.0\n");
  expectInputError([&] { readEurocCalibration(cam_path, imu_path); }, imu_path, 0);
  d.file("imu.yaml", imu);
  d.file("cam.yaml", cam + "timeshift_cam_imu: 1.0e10\n");
  expectInputError([&] { readEurocCalibration(cam_path, imu_path); }, cam_path, 0);
  std::string moved = cam;
  const size_t k = moved.find("intrinsics:");
  ASSERT_NE(k, std::string::npos);
  moved.replace(k, moved.find('\n', k) - k, "intrinsics: [458.654, 457.296, 1.0e9, 248.375]");
  d.file("cam.yaml", moved);
  try {
    readEurocCalibration(cam_path, imu_path);
    FAIL() << "no InputError for cx = 1e9";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("principal point"), std::string::npos) << e.what();
  }
}

// ---------------------------------------------------------------- calibration YAML

TEST(CalibrationIo, MalformedYamlNamesFileAndLine) {
  TempDir d;
  const std::string f = d.file("cam.yaml", "sensor_type: camera\nrate_hz: 20\nintrinsics: [1, 2, 3\nresolution: [1, 2]\n");
  expectInputError([&] { readEurocCalibration(f, kApril + "/imu0_sensor.yaml"); }, f, 0);
  try {
    readEurocCalibration(f, kApril + "/imu0_sensor.yaml");
  } catch (const InputError& e) {
    // yaml-cpp reports the unterminated flow sequence on line 4 or 5 depending on where it gives up
    const std::string m = e.what();
    EXPECT_TRUE(m.find("cam.yaml:4:") != std::string::npos || m.find("cam.yaml:5:") != std::string::npos) << m;
  }
  const std::string g = d.file("imu.yaml", "gyroscope_noise_density: 1e-4\ngyroscope_random_walk: [1]\n");
  expectInputError([&] { readEurocCalibration(kApril + "/cam0_sensor.yaml", g); }, g, 2);
  const std::string h = d.file("imu2.yaml", "gyroscope_noise_density: 1e-4\n");
  expectInputError([&] { readEurocCalibration(kApril + "/cam0_sensor.yaml", h); }, h, 0);
  expectInputError([&] { readCalibrationYaml(d.str() + "/missing.yaml"); }, "missing.yaml", 0);
}

TEST(CalibrationIo, EurocFilesMatchTheDocumentedValues) {
  const Calibration c = readEurocCalibration(kApril + "/cam0_sensor.yaml", kApril + "/imu0_sensor.yaml");
  EXPECT_EQ(c.camera.width, 752);
  EXPECT_EQ(c.camera.height, 480);
  EXPECT_DOUBLE_EQ(c.camera.cy, 248.375);
  ASSERT_EQ(c.camera.coeffs.size(), 4u);
  EXPECT_DOUBLE_EQ(c.camera.coeffs[0], -0.28340811);
  EXPECT_DOUBLE_EQ(c.camera_rate_hz, 20);
  EXPECT_NEAR(c.T_imu_cam.R()(1, 0), 0.999557249008, 1e-9);
  EXPECT_NEAR(c.T_imu_cam.p.y(), -0.064676986768, 1e-12);
  EXPECT_DOUBLE_EQ(c.imu.accel_walk, 3.0e-3);
  EXPECT_DOUBLE_EQ(c.imu.rate_hz, 200);
  EXPECT_DOUBLE_EQ(c.timeshift_cam_imu, 0.0);
}

namespace {

Calibration randomCalibration(unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  Calibration c;
  c.camera.width = 640;
  c.camera.height = 400;
  c.camera.fx = 400 + 10 * u(rng);
  c.camera.fy = 401 + 10 * u(rng);
  c.camera.cx = 320 + u(rng);
  c.camera.cy = 200 + u(rng);
  c.camera.model = DistortionModel::Equidistant;
  c.camera.coeffs = {0.1 * u(rng), 0.01 * u(rng), 0.001 * u(rng), 1e-4 * u(rng)};
  c.T_imu_cam = Pose(Quat(Eigen::AngleAxisd(2.0 + u(rng), Vec3(u(rng), u(rng), 1).normalized())),
                     Vec3(0.1 * u(rng), 0.1 * u(rng), 0.1 * u(rng)));
  c.timeshift_cam_imu = 0.003 * u(rng);
  c.camera_rate_hz = 30;
  c.imu.gyro_noise = 1e-3;
  c.imu.gyro_walk = 2e-5;
  c.imu.accel_noise = 3e-2;
  c.imu.accel_walk = 4e-4;
  c.imu.rate_hz = 400;
  c.gravity = 9.80665;
  return c;
}

void expectSame(const Calibration& a, const Calibration& b, bool with_imu = true) {
  EXPECT_EQ(a.camera.width, b.camera.width);
  EXPECT_EQ(a.camera.height, b.camera.height);
  EXPECT_DOUBLE_EQ(a.camera.fx, b.camera.fx);
  EXPECT_DOUBLE_EQ(a.camera.fy, b.camera.fy);
  EXPECT_DOUBLE_EQ(a.camera.cx, b.camera.cx);
  EXPECT_DOUBLE_EQ(a.camera.cy, b.camera.cy);
  EXPECT_EQ(a.camera.model, b.camera.model);
  ASSERT_EQ(a.camera.coeffs.size(), b.camera.coeffs.size());
  for (size_t i = 0; i < a.camera.coeffs.size(); ++i) EXPECT_DOUBLE_EQ(a.camera.coeffs[i], b.camera.coeffs[i]);
  EXPECT_LT((a.T_imu_cam.matrix() - b.T_imu_cam.matrix()).norm(), 1e-12);
  EXPECT_DOUBLE_EQ(a.timeshift_cam_imu, b.timeshift_cam_imu);
  if (!with_imu) return;
  EXPECT_DOUBLE_EQ(a.camera_rate_hz, b.camera_rate_hz);
  EXPECT_DOUBLE_EQ(a.imu.gyro_noise, b.imu.gyro_noise);
  EXPECT_DOUBLE_EQ(a.imu.gyro_walk, b.imu.gyro_walk);
  EXPECT_DOUBLE_EQ(a.imu.accel_noise, b.imu.accel_noise);
  EXPECT_DOUBLE_EQ(a.imu.accel_walk, b.imu.accel_walk);
  EXPECT_DOUBLE_EQ(a.imu.rate_hz, b.imu.rate_hz);
  EXPECT_DOUBLE_EQ(a.gravity, b.gravity);
}

}  // namespace

TEST(CalibrationIo, RigFileRoundTrip) {
  TempDir d;
  const Calibration c = randomCalibration(7);
  writeCalibrationYaml(d.str() + "/rig.yaml", c);
  expectSame(readCalibrationYaml(d.str() + "/rig.yaml"), c);
}

TEST(CalibrationIo, EurocPairRoundTrip) {
  TempDir d;
  const Calibration c = randomCalibration(11);
  writeEurocCameraYaml(d.str() + "/cam0.yaml", c);
  writeEurocImuYaml(d.str() + "/imu0.yaml", c);
  expectSame(readEurocCalibration(d.str() + "/cam0.yaml", d.str() + "/imu0.yaml"), c);
}

// a stereo rig (cam1 from another random draw, its own time shift) through each format that holds several cameras:
// the rig file, a Kalibr camchain-imucam.yaml, and EuRoC camN/sensor.yaml files
TEST(CalibrationIo, SeveralCamerasRoundTrip) {
  TempDir d;
  Calibration c = randomCalibration(13);
  const Calibration other = randomCalibration(17);
  c.extra_cameras.push_back({other.camera, other.T_imu_cam, 0.0031});
  auto expectSameCameras = [](const Calibration& a, const Calibration& b) {
    ASSERT_EQ(a.numCameras(), b.numCameras());
    for (int k = 1; k < a.numCameras(); ++k) {
      Calibration x = a, y = b;  // camera k in the cam0 slot, to compare it with expectSame
      const CameraCalibration ca = a.cameraCalibration(k), cb = b.cameraCalibration(k);
      x.camera = ca.camera, x.T_imu_cam = ca.T_imu_cam, x.timeshift_cam_imu = ca.timeshift_cam_imu;
      y.camera = cb.camera, y.T_imu_cam = cb.T_imu_cam, y.timeshift_cam_imu = cb.timeshift_cam_imu;
      expectSame(x, y, false);
    }
  };
  writeCalibrationYaml(d.str() + "/rig.yaml", c);
  const Calibration rig = readCalibrationYaml(d.str() + "/rig.yaml");
  expectSame(rig, c);
  expectSameCameras(rig, c);
  writeKalibrCamchain(d.str() + "/camchain.yaml", c);
  const Calibration kalibr = readKalibrCamchain(d.str() + "/camchain.yaml");
  expectSame(kalibr, c, false);
  expectSameCameras(kalibr, c);
  writeEurocCameraYaml(d.str() + "/cam1.yaml", c, 1);
  writeEurocImuYaml(d.str() + "/imu0.yaml", c);
  const CameraCalibration e = readEurocCameraYaml(d.str() + "/cam1.yaml", d.str() + "/imu0.yaml");
  EXPECT_LT((e.T_imu_cam.matrix() - other.T_imu_cam.matrix()).norm(), 1e-12);
  EXPECT_DOUBLE_EQ(e.camera.fx, other.camera.fx);
  EXPECT_DOUBLE_EQ(e.timeshift_cam_imu, 0.0031);
  EXPECT_THROW(c.cameraCalibration(2), ConfigError);
}

// Kalibr stores T_cam_imu: a hand-written file with a known pure translation checks the inversion by value
TEST(CalibrationIo, KalibrCamchainIsInverted) {
  TempDir d;
  const std::string f = d.file("camchain-imucam.yaml",
                               "cam0:\n"
                               "  T_cam_imu:\n"
                               "  - [0.0, -1.0, 0.0, 0.1]\n"
                               "  - [1.0, 0.0, 0.0, 0.2]\n"
                               "  - [0.0, 0.0, 1.0, 0.3]\n"
                               "  - [0.0, 0.0, 0.0, 1.0]\n"
                               "  camera_model: pinhole\n"
                               "  distortion_coeffs: [-0.28, 0.07, 0.0002, 0.00002]\n"
                               "  distortion_model: radtan\n"
                               "  intrinsics: [458.0, 457.0, 367.0, 248.0]\n"
                               "  resolution: [752, 480]\n"
                               "  timeshift_cam_imu: 0.0042\n");
  const Calibration c = readKalibrCamchain(f);
  // p_cam = R p_imu + t  =>  T_imu_cam = (R^T, -R^T t); R maps x->y, y->-x, so R^T t = (0.2, -0.1, 0.3)
  EXPECT_LT((c.T_imu_cam.p - Vec3(-0.2, 0.1, -0.3)).norm(), 1e-12);
  EXPECT_LT((c.T_imu_cam.R() * Vec3(0, 1, 0) - Vec3(1, 0, 0)).norm(), 1e-12);
  EXPECT_DOUBLE_EQ(c.timeshift_cam_imu, 0.0042);
  EXPECT_EQ(c.camera.model, DistortionModel::RadTan);

  // and the writer round-trips through the same inversion
  writeKalibrCamchain(d.str() + "/out.yaml", c);
  expectSame(readKalibrCamchain(d.str() + "/out.yaml"), c, false);

  const std::string imu = d.file("imu.yaml",
                                 "imu0:\n  accelerometer_noise_density: 0.01\n  accelerometer_random_walk: 0.0002\n"
                                 "  gyroscope_noise_density: 0.0005\n  gyroscope_random_walk: 4.0e-06\n"
                                 "  rostopic: /imu0\n  update_rate: 200.0\n");
  const ImuNoise n = readKalibrImuYaml(imu);
  EXPECT_DOUBLE_EQ(n.accel_noise, 0.01);
  EXPECT_DOUBLE_EQ(n.gyro_walk, 4.0e-6);
  EXPECT_DOUBLE_EQ(n.rate_hz, 200.0);
}

TEST(CalibrationIo, NonRigidTransformIsRejected) {
  TempDir d;
  std::ifstream in(kApril + "/cam0_sensor.yaml");
  std::string y((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto pos = y.find("0.0148655429818");
  ASSERT_NE(pos, std::string::npos);
  y.replace(pos, 15, "0.5148655429818");
  const std::string f = d.file("cam0.yaml", y);
  expectInputError([&] { readEurocCalibration(f, kApril + "/imu0_sensor.yaml"); }, f, 0);
}

// a board written by writeCornerCsvFrame (tagvio detect --board) reads back as the recording's own board: the grid
// of the real recording, every corner where aprilGridCorner and the real files put it, off-board ids left out
TEST(CornerCsvSource, WrittenBoardFramesReadBackAsTheRecordedGrid) {
  const std::string target = std::string(TAGVIO_SHARED_DATA_DIR) + "/euroc_aprilgrid_image/target.yaml";
  const AprilGridSpec g = readAprilGridTarget(target);
  EXPECT_EQ(g.rows, 6);
  EXPECT_EQ(g.cols, 6);
  EXPECT_DOUBLE_EQ(g.tag_size, 0.088);
  EXPECT_DOUBLE_EQ(g.spacing, 0.3);
  TempDir d;
  writeCornerFolder(d, "");
  std::vector<TagDetection> dets(3);
  dets[0].id = 7;
  dets[1].id = 35;
  dets[2].id = 36;  // not on a 6x6 board
  for (auto& t : dets)
    for (int k = 0; k < 4; ++k) t.corners_px[size_t(k)] = Vec2(100 + 10 * k + t.id, 200 - 10 * k);
  EXPECT_EQ(writeCornerCsvFrame(d.str() + "/cam0/5000.csv", 5000, dets, [](int) { return 0.0; }, &g), 2);
  CornerCsvSource src(d.str());
  EXPECT_TRUE(src.hasBoard());
  EXPECT_EQ(src.grid().rows, 6);
  EXPECT_DOUBLE_EQ(src.grid().spacing, 0.3);
  CornerCsvSource real(kApril);
  for (const auto& [id, c] : src.boardCorners())
    for (int k = 0; k < 4; ++k) EXPECT_LT((c[size_t(k)] - real.boardCorners().at(id)[size_t(k)]).norm(), 1e-9) << id;
  EXPECT_EQ(src.boardCorners().size(), 2u);
}

TEST(CornerCsvSource, BadTargetFilesNameTheFile) {
  TempDir d;
  expectInputError([&] { readAprilGridTarget(d.str() + "/none.yaml"); }, "none.yaml", 0);
  const std::string cb = d.file("checker.yaml", "target_type: 'checkerboard'\ntargetRows: 6\n");
  expectInputError([&] { readAprilGridTarget(cb); }, "checker.yaml", 0);
  const std::string miss = d.file("miss.yaml", "target_type: 'aprilgrid'\ntagRows: 6\ntagCols: 6\ntagSize: 0.1\n");
  expectInputError([&] { readAprilGridTarget(miss); }, "miss.yaml", 0);
  const std::string bad = d.file("bad.yaml", "target_type: 'aprilgrid'\ntagRows: 6\ntagCols: x\ntagSize: 0.1\n"
                                             "tagSpacing: 0.3\n");
  expectInputError([&] { readAprilGridTarget(bad); }, "bad.yaml", 3);
}
