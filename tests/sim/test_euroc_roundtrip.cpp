// EuRoC writer: written folders read back with EurocSource give the simulator's IMU, frame stamps, images and
// calibration; the CLI (`tagvio simulate`) writes byte-identical folders for one seed with the documented counts;
// and the files are self-describing: from sensor.yaml + ground truth + tags ground truth alone, the projected tag
// corners land on the corners the detector finds in the written PNGs (and tools/project_gt.py, numpy only,
// agrees).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <sys/wait.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include "test_paths.hpp"
#include "tagvio/io/calibration_io.hpp"
#include "tagvio/core/csv.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/sim/euroc_writer.hpp"
#include "tagvio/sim/simulator.hpp"
#include "tagvio/io/sources.hpp"

namespace fs = std::filesystem;
using namespace tagvio;
using namespace tagvio::sim;

namespace {

using tagvio::test::scenePath;
using tagvio::test::scratch;

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream o;
  o << in.rdbuf();
  return o.str();
}

// every regular file under dir, relative path -> bytes
std::map<std::string, std::string> allFiles(const std::string& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out[fs::relative(e.path(), dir).string()] = slurp(e.path());
  return out;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

SimConfig smallConfig(double duration, uint64_t seed) {
  SimConfig c;
  c.scene_path = scenePath("table");
  c.motion = "handheld";
  c.duration_s = duration;
  c.seed = seed;
  return c;
}

}  // namespace

// write with the writer, read back with EurocSource: same IMU (to the bit, %.17g), stamps, images, calibration
TEST(EurocRoundTrip, ReaderGivesBackWhatTheSimulatorMade) {
  SimConfig c = smallConfig(1.0, 9);
  c.camera = SimConfig::eurocCam0Camera(true);
  c.timeshift_cam_imu_s = 0.0025;
  c.stress.read_noise_dn = 1.5;
  c.stress.dropped_fraction = 0.2;
  const std::string dir = scratch("roundtrip");

  // reference events from a second simulator with the same config
  std::vector<SimImu> imu;
  std::vector<SimFrame> frames;
  {
    Simulator ref(c);
    while (auto e = ref.next()) {
      if (auto* i = std::get_if<SimImu>(&*e))
        imu.push_back(*i);
      else if (!std::get<SimFrame>(*e).dropped)
        frames.push_back(std::get<SimFrame>(*e));
    }
  }
  Simulator sim(c);
  const EurocWriteSummary sum = writeEurocDataset(sim, dir);
  EXPECT_EQ(sum.imu_rows, 200);
  EXPECT_EQ(sum.frames_written, long(frames.size()));
  EXPECT_EQ(sum.frames_written + sum.frames_dropped, 20);

  EurocSource src(dir);
  ASSERT_EQ(src.numImu(), imu.size());
  ASSERT_EQ(src.numFrames(), frames.size());
  // calibration
  const Calibration& k = src.calibration();
  EXPECT_EQ(k.camera.width, 752);
  EXPECT_EQ(k.camera.height, 480);
  EXPECT_EQ(k.camera.fx, c.camera.fx);
  EXPECT_EQ(k.camera.cy, c.camera.cy);
  EXPECT_EQ(k.camera.model, DistortionModel::RadTan);
  ASSERT_EQ(k.camera.coeffs.size(), 4u);
  for (size_t i = 0; i < 4; ++i) EXPECT_EQ(k.camera.coeffs[i], c.camera.coeffs[i]);
  EXPECT_LT((k.T_imu_cam.matrix() - c.T_imu_cam.matrix()).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_EQ(k.timeshift_cam_imu, 0.0025);
  EXPECT_EQ(k.imu.gyro_noise, c.imu.gyro_noise);
  EXPECT_EQ(k.imu.accel_walk, c.imu.accel_walk);
  EXPECT_EQ(k.imu.rate_hz, 200.0);
  EXPECT_EQ(k.camera_rate_hz, 20.0);
  // events
  size_t i_imu = 0, i_cam = 0;
  while (auto e = src.next()) {
    if (auto* s = std::get_if<ImuSample>(&*e)) {
      const ImuSample& r = imu[i_imu++].measured;
      EXPECT_EQ(s->t_ns, r.t_ns);
      for (int a = 0; a < 3; ++a) {
        EXPECT_EQ(s->gyro[a], r.gyro[a]);
        EXPECT_EQ(s->accel[a], r.accel[a]);
      }
    } else {
      const auto& f = std::get<CameraFrame>(*e);
      const SimFrame& r = frames[i_cam++];
      EXPECT_EQ(f.t_ns, r.t_cam_ns);
      ASSERT_EQ(f.image.type(), CV_8UC1);
      EXPECT_EQ(cv::countNonZero(f.image != r.image), 0) << f.source_name;
    }
  }
  EXPECT_EQ(i_imu, imu.size());
  EXPECT_EQ(i_cam, frames.size());
  fs::remove_all(dir);
}

// the acceptance command, shortened (with pixel noise, occluders, exposure changes and blur on): counts, the
// layout, and byte-identical output for one seed
TEST(EurocRoundTrip, CliRunsTwiceByteIdentical) {
  ASSERT_TRUE(fs::exists(TAGVIO_BINARY)) << "build the tagvio target first: " << TAGVIO_BINARY;
  const std::string a = scratch("cli_a"), b = scratch("cli_b");
  const std::string base = std::string(TAGVIO_BINARY) + " simulate --scene " + scenePath("table") +
                           " --motion handheld --duration 1 --seed 3 --quiet --read-noise 1 --shot-gain 0.05 "
                           "--occluded-fraction 0.5 --exposure-jitter 0.2 --exposure 0.01 --blur-subframes 2 --out ";
  ASSERT_EQ(std::system((base + a).c_str()), 0);
  ASSERT_EQ(std::system((base + b).c_str()), 0);
  const auto fa = allFiles(a), fb = allFiles(b);
  // 20 PNGs + 13 other files
  long pngs = std::count_if(fa.begin(), fa.end(), [](const auto& kv) { return kv.first.find(".png") != std::string::npos; });
  EXPECT_EQ(pngs, 20);
  for (const char* f : {"mav0/cam0/data.csv", "mav0/cam0/sensor.yaml", "mav0/imu0/data.csv", "mav0/imu0/sensor.yaml",
                        "mav0/state_groundtruth_estimate0/data.csv", "mav0/tags_groundtruth/data.csv",
                        "mav0/sim_metadata.yaml"})
    EXPECT_TRUE(fa.count(f)) << f;
  ASSERT_EQ(fa.size(), fb.size());
  for (const auto& [name, bytes] : fa) {
    ASSERT_TRUE(fb.count(name)) << name;
    EXPECT_TRUE(bytes == fb.at(name)) << name << " differs between two runs with one seed";
  }
  // 200 IMU rows (+ header), 20 frame rows (+ header)
  const std::string imu = fa.at("mav0/imu0/data.csv"), cam = fa.at("mav0/cam0/data.csv");
  EXPECT_EQ(std::count(imu.begin(), imu.end(), '\n'), 201);
  EXPECT_EQ(std::count(cam.begin(), cam.end(), '\n'), 21);
  // a different seed changes the IMU file
  const std::string c = scratch("cli_c");
  const std::string other = std::string(TAGVIO_BINARY) + " simulate --scene " + scenePath("table") +
                            " --motion handheld --duration 1 --seed 4 --quiet --read-noise 1 --out " + c;
  ASSERT_EQ(std::system(other.c_str()), 0);
  EXPECT_NE(slurp(fs::path(c) / "mav0/imu0/data.csv"), imu);
  // writing over an existing folder without --force is refused with exit code 2 (configuration error)
  const int rc = std::system((base + a + " 2>/dev/null").c_str());
  EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 2);
  // a bad flag value is a parse error, not a crash
  const int rc2 = std::system((std::string(TAGVIO_BINARY) + " simulate --out " + c + " --dropped-fraction 2 2>/dev/null").c_str());
  EXPECT_TRUE(WIFEXITED(rc2) && WEXITSTATUS(rc2) != 0);
  for (const auto& d : {a, b, c}) fs::remove_all(d);
}

namespace {

// what someone with only the files does: read the rig, the IMU ground truth and the tags, compose, project
struct FilesOnly {
  Calibration calib;
  std::map<int64_t, Pose> T_world_imu;  // by IMU-clock stamp
  struct Tag {
    int id;
    double size;
    Pose T_world_tag;
  };
  std::vector<Tag> tags;
  std::vector<std::pair<int64_t, std::string>> frames;  // camera stamp, png path

  explicit FilesOnly(const std::string& dir) {
    const fs::path m = fs::path(dir) / "mav0";
    calib = readEurocCalibration((m / "cam0/sensor.yaml").string(), (m / "imu0/sensor.yaml").string());
    CsvReader gt((m / "state_groundtruth_estimate0/data.csv").string(), 17);
    CsvRow row;
    while (gt.next(row)) {
      const Quat q(gt.number(row, 4), gt.number(row, 5), gt.number(row, 6), gt.number(row, 7));  // w x y z
      T_world_imu[gt.integer(row, 0)] = Pose(q, Vec3(gt.number(row, 1), gt.number(row, 2), gt.number(row, 3)));
    }
    CsvReader tg((m / "tags_groundtruth/data.csv").string(), 10);
    while (tg.next(row)) {
      const Quat q(tg.number(row, 6), tg.number(row, 7), tg.number(row, 8), tg.number(row, 9));
      tags.push_back({int(tg.integer(row, 0)), tg.number(row, 2),
                      Pose(q, Vec3(tg.number(row, 3), tg.number(row, 4), tg.number(row, 5)))});
    }
    CsvReader cam((m / "cam0/data.csv").string(), 2);
    while (cam.next(row)) frames.emplace_back(cam.integer(row, 0), (m / "cam0/data" / row.fields[1]).string());
  }
};

// corner errors [px] of detector vs files-only projection, over every frame of a written folder
std::vector<double> cornerErrors(const std::string& dir, int* n_detections) {
  const FilesOnly f(dir);
  DetectorConfig dc;
  dc.quad_decimate = 1.0;
  const TagDetector det(dc);
  std::vector<double> err;
  *n_detections = 0;
  for (const auto& [t_cam, png] : f.frames) {
    const int64_t t_imu = t_cam + std::llround(f.calib.timeshift_cam_imu * 1e9);
    const auto it = f.T_world_imu.find(t_imu);
    EXPECT_NE(it, f.T_world_imu.end()) << "no ground truth at the frame's IMU-clock stamp " << t_imu;
    if (it == f.T_world_imu.end()) continue;
    const Pose T_cam_world = (it->second * f.calib.T_imu_cam).inverse();
    const cv::Mat img = cv::imread(png, cv::IMREAD_UNCHANGED);
    for (const TagDetection& d : det.detect(img)) {
      const auto tag = std::find_if(f.tags.begin(), f.tags.end(), [&](const auto& t) { return t.id == d.id; });
      EXPECT_NE(tag, f.tags.end()) << "detected an id that is not in the tags ground truth";
      if (tag == f.tags.end()) continue;
      ++*n_detections;
      // corner i at (-s,-s), (+s,-s), (+s,+s), (-s,+s) in the tag frame
      const double s = tag->size / 2;
      const Vec3 corners[4] = {{-s, -s, 0}, {s, -s, 0}, {s, s, 0}, {-s, s, 0}};
      for (int i = 0; i < 4; ++i) {
        const Vec2 px = f.calib.camera.project(T_cam_world * (tag->T_world_tag * corners[i]));
        err.push_back((px - d.corners_px[size_t(i)]).norm());
      }
    }
  }
  return err;
}

}  // namespace

// the files are self-describing: projections from the files land on the detected corners
TEST(EurocRoundTrip, FilesAloneProjectTagCornersOntoDetections) {
  const std::string dir = scratch("files_only");
  SimConfig c = smallConfig(2.0, 5);
  c.timeshift_cam_imu_s = 0.005;  // exercised: the frame's IMU-clock stamp needs it
  {
    Simulator sim(c);
    writeEurocDataset(sim, dir);
  }
  int n = 0;
  const auto err = cornerErrors(dir, &n);
  ASSERT_GT(n, 60);  // 40 frames, 3 tags, most in view
  const double med = median(err), mx = *std::max_element(err.begin(), err.end());
  std::printf("[files only, pinhole] %d detections: corner error median %.3f px, max %.3f px\n", n, med, mx);
  EXPECT_LE(med, 0.1);
  EXPECT_LE(mx, 0.5);

  // the numpy-only script does the same from the files (skipped only if Debian's numpy is absent)
  const std::string py = "/usr/bin/python3";
  if (fs::exists(py) && std::system((py + " -c 'import numpy, PIL' 2>/dev/null").c_str()) == 0) {
    const std::string out = dir + "/project_gt.txt";
    const std::string cmd = py + " " + std::string(TAGVIO_SOURCE_DIR) + "/tools/project_gt.py " + dir + " --every 4 > " + out;
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    const std::string txt = slurp(out);
    // last line: "median <m> px max <x> px over <n> corners"
    double pmed = NAN, pmax = NAN;
    int pn = 0;
    const auto pos = txt.rfind("median ");
    ASSERT_NE(pos, std::string::npos) << txt;
    ASSERT_EQ(std::sscanf(txt.c_str() + pos, "median %lf px max %lf px over %d corners", &pmed, &pmax, &pn), 3) << txt;
    std::printf("[tools/project_gt.py] %d corners: median %.3f px, max %.3f px\n", pn, pmed, pmax);
    EXPECT_GT(pn, 40);
    EXPECT_LE(pmed, 0.1);
    EXPECT_LE(pmax, 0.5);
  }
  fs::remove_all(dir);
}

// with EuRoC's radial-tangential distortion the files still describe the images (the distortion is in sensor.yaml)
TEST(EurocRoundTrip, FilesAloneProjectThroughDistortion) {
  const std::string dir = scratch("files_only_radtan");
  SimConfig c = smallConfig(1.0, 6);
  c.camera = SimConfig::eurocCam0Camera(true);
  {
    Simulator sim(c);
    writeEurocDataset(sim, dir);
  }
  int n = 0;
  const auto err = cornerErrors(dir, &n);
  ASSERT_GT(n, 30);
  const double med = median(err), mx = *std::max_element(err.begin(), err.end());
  std::printf("[files only, radtan] %d detections: corner error median %.3f px, max %.3f px\n", n, med, mx);
  // the renderer's own bound for distorted images (tests/sim/test_render.cpp)
  EXPECT_LE(med, 0.25);
  EXPECT_LE(mx, 1.0);
  fs::remove_all(dir);
}
