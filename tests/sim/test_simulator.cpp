// Simulator: seed derivation, sample counts and timing, event order, determinism (same seed -> identical bits,
// different seed -> different data), measurement-level detections and their noise, the in-process SimSource,
// and configuration errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "test_paths.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/progress.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "tagvio/sim/simulator.hpp"

using namespace tagvio;
using namespace tagvio::sim;

namespace {

using tagvio::test::scenePath;

SimConfig baseConfig(double duration_s, uint64_t seed, bool render) {
  SimConfig c;
  c.scene_path = scenePath("table");
  c.motion = "handheld";
  c.duration_s = duration_s;
  c.seed = seed;
  c.render_images = render;
  return c;
}

struct SimRun {
  std::vector<SimImu> imu;
  std::vector<SimFrame> frames;
};

SimRun runAll(const SimConfig& c) {
  Simulator s(c);
  SimRun r;
  while (auto e = s.next()) {
    if (auto* i = std::get_if<SimImu>(&*e))
      r.imu.push_back(*i);
    else
      r.frames.push_back(std::get<SimFrame>(*e));
  }
  return r;
}

bool sameBits(const Vec3& a, const Vec3& b) { return std::memcmp(a.data(), b.data(), sizeof(double) * 3) == 0; }
bool sameImage(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::countNonZero(a != b) == 0;
}

}  // namespace

// splitmix64 reference outputs for state 0 (Vigna's splitmix64.c / java.util.SplittableRandom): the stream ids
// 1 and 2 are the first two outputs of the generator seeded with the master seed
TEST(Seeds, StreamSeedsAreSplitmix64Outputs) {
  EXPECT_EQ(streamSeed(0, SeedStream::ImuGyro), 0xE220A8397B1DCDAFULL);
  EXPECT_EQ(streamSeed(0, SeedStream::ImuAccel), 0x6E789E6AA1B965F4ULL);
  // every stream of one master seed differs, and the master seed changes all of them
  const SeedStream all[] = {SeedStream::ImuGyro,     SeedStream::ImuAccel,  SeedStream::Pixel,
                            SeedStream::Occluder,    SeedStream::Drop,      SeedStream::InitialBias,
                            SeedStream::Detection,   SeedStream::Exposure};
  for (const SeedStream a : all) {
    for (const SeedStream b : all) {
      if (a != b) {
        EXPECT_NE(streamSeed(7, a), streamSeed(7, b));
      }
    }
    EXPECT_NE(streamSeed(7, a), streamSeed(8, a));
  }
  EXPECT_NE(frameSeed(streamSeed(1, SeedStream::Pixel), 0), frameSeed(streamSeed(1, SeedStream::Pixel), 1));
}

// 10 s: 2000 IMU samples at 200 Hz and 200 frames at 20 Hz, on their clocks, merged in time order
TEST(Simulator, CountsTimingAndOrder) {
  SimConfig c = baseConfig(10.0, 3, false);
  c.timeshift_cam_imu_s = 0.004;  // camera stamps 4 ms earlier than the IMU-clock instant
  Simulator s(c);
  EXPECT_EQ(s.numImuSamples(), 2000);
  EXPECT_EQ(s.numFrames(), 200);
  int64_t n_imu = 0, n_cam = 0, last_t = INT64_MIN;
  bool last_was_imu = false;
  while (auto e = s.next()) {
    if (auto* i = std::get_if<SimImu>(&*e)) {
      ASSERT_EQ(i->measured.t_ns, n_imu * 5'000'000);
      ASSERT_EQ(i->truth.t_ns, i->measured.t_ns);
      ASSERT_GE(i->measured.t_ns, last_t);
      last_t = i->measured.t_ns;
      last_was_imu = true;
      ++n_imu;
    } else {
      const auto& f = std::get<SimFrame>(*e);
      ASSERT_EQ(f.index, n_cam);
      ASSERT_EQ(f.t_imu_ns, 25'000'000 + n_cam * 50'000'000);  // mid-exposure, half a period in
      ASSERT_EQ(f.t_cam_ns, f.t_imu_ns - 4'000'000);
      ASSERT_GE(f.t_imu_ns, last_t);
      // the IMU sample at the frame's instant came just before it
      ASSERT_TRUE(last_was_imu && last_t == f.t_imu_ns);
      last_t = f.t_imu_ns;
      last_was_imu = false;
      ++n_cam;
    }
  }
  EXPECT_EQ(n_imu, 2000);
  EXPECT_EQ(n_cam, 200);
  EXPECT_EQ(s.eventsDone(), 2200);
}

// the frame's truth is the trajectory at mid-exposure, composed with the configured extrinsics
TEST(Simulator, FrameTruthIsTrajectoryAtMidExposure) {
  SimConfig c = baseConfig(1.0, 1, false);
  Simulator s(c);
  int checked = 0;
  while (auto e = s.next()) {
    const auto* f = std::get_if<SimFrame>(&*e);
    if (!f) continue;
    const TrajectorySample ts = s.trajectory().sample(double(f->t_imu_ns) * 1e-9);
    EXPECT_LT((f->T_world_imu.p - ts.T_world_imu.p).norm(), 1e-12);
    EXPECT_LT(f->T_world_imu.q.angularDistance(ts.T_world_imu.q), 1e-12);
    const Pose T_world_cam = ts.T_world_imu * SimConfig::eurocCam0Extrinsics();
    EXPECT_LT((f->T_world_cam.p - T_world_cam.p).norm(), 1e-12);
    ++checked;
  }
  EXPECT_EQ(checked, 20);
}

// same seed -> bit-identical IMU and images; a different seed -> different noise and pixels
TEST(Simulator, DeterministicPerSeed) {
  SimConfig c = baseConfig(0.3, 11, true);
  c.stress.read_noise_dn = 2.0;
  c.stress.shot_noise_gain = 0.05;
  c.initial_gyro_bias_sigma = 1e-3;
  c.initial_accel_bias_sigma = 1e-2;
  const SimRun a = runAll(c), b = runAll(c);
  c.seed = 12;
  const SimRun d = runAll(c);
  ASSERT_EQ(a.imu.size(), 60u);
  ASSERT_EQ(a.frames.size(), 6u);
  ASSERT_EQ(b.imu.size(), a.imu.size());
  ASSERT_EQ(d.imu.size(), a.imu.size());
  int imu_differs = 0;
  for (size_t i = 0; i < a.imu.size(); ++i) {
    EXPECT_TRUE(sameBits(a.imu[i].measured.gyro, b.imu[i].measured.gyro)) << i;
    EXPECT_TRUE(sameBits(a.imu[i].measured.accel, b.imu[i].measured.accel)) << i;
    EXPECT_TRUE(sameBits(a.imu[i].truth.gyro_bias, b.imu[i].truth.gyro_bias)) << i;
    // the exact part does not depend on the seed, the noise does
    EXPECT_TRUE(sameBits(a.imu[i].exact.accel, d.imu[i].exact.accel)) << i;
    imu_differs += !sameBits(a.imu[i].measured.gyro, d.imu[i].measured.gyro);
  }
  EXPECT_EQ(imu_differs, int(a.imu.size()));
  for (size_t k = 0; k < a.frames.size(); ++k) {
    ASSERT_FALSE(a.frames[k].image.empty());
    EXPECT_TRUE(sameImage(a.frames[k].image, b.frames[k].image)) << "frame " << k;
    EXPECT_FALSE(sameImage(a.frames[k].image, d.frames[k].image)) << "frame " << k;
    // with the noise only (the scene is the same), the seeds differ by a few DN per pixel, not more
    cv::Mat diff;
    cv::absdiff(a.frames[k].image, d.frames[k].image, diff);
    EXPECT_LT(cv::mean(diff)[0], 6.0);
  }
}

// the measured IMU is exact + bias + white noise of the configured discrete sigma
TEST(Simulator, ImuNoiseHasConfiguredDiscreteSigma) {
  SimConfig c = baseConfig(60.0, 5, false);
  const SimRun r = runAll(c);
  ASSERT_EQ(r.imu.size(), 12000u);
  double sg = 0, sa = 0;
  for (const SimImu& s : r.imu) {
    sg += (s.measured.gyro - s.exact.gyro - s.truth.gyro_bias).squaredNorm();
    sa += (s.measured.accel - s.exact.accel - s.truth.accel_bias).squaredNorm();
  }
  const double n = 3.0 * double(r.imu.size());
  // ANCHORS 3: 2.400e-3 rad/s and 2.828e-2 m/s^2 per sample at 200 Hz; 36000 draws -> 1.2 % 3-sigma band
  EXPECT_NEAR(std::sqrt(sg / n), 1.6968e-4 * std::sqrt(200.0), 0.02 * 2.400e-3);
  EXPECT_NEAR(std::sqrt(sa / n), 2.0e-3 * std::sqrt(200.0), 0.02 * 2.828e-2);
}

// measurement level: noise-free projections of in-view tags plus N(0, sigma^2) per coordinate
TEST(Simulator, MeasurementLevelDetectionsAreNoisyProjections) {
  SimConfig c = baseConfig(20.0, 2, false);
  c.detection_noise_px = 0.7;
  Simulator s(c);
  double sum = 0, sum2 = 0;
  long n = 0;
  int frames_with_tags = 0;
  while (auto e = s.next()) {
    const auto* f = std::get_if<SimFrame>(&*e);
    if (!f) continue;
    ASSERT_TRUE(f->image.empty());
    ASSERT_TRUE(f->detections.has_value());
    const auto clean = s.projectTags(f->T_world_imu);
    ASSERT_EQ(clean.size(), f->detections->size());
    frames_with_tags += !clean.empty();
    for (size_t j = 0; j < clean.size(); ++j) {
      ASSERT_EQ(clean[j].id, (*f->detections)[j].id);
      for (int i = 0; i < 4; ++i) {
        const Vec2 d = (*f->detections)[j].corners_px[size_t(i)] - clean[j].corners_px[size_t(i)];
        sum += d.x() + d.y();
        sum2 += d.squaredNorm();
        n += 2;
        // every reported corner is inside the image (noise-free check)
        EXPECT_TRUE(c.camera.inImage(clean[j].corners_px[size_t(i)]));
      }
    }
  }
  ASSERT_GT(frames_with_tags, 300);  // the handheld sweep keeps tags in view most of the time
  ASSERT_GT(n, 5000);
  const double mean = sum / double(n), sd = std::sqrt(sum2 / double(n));
  EXPECT_LT(std::abs(mean), 4.0 * 0.7 / std::sqrt(double(n)));
  EXPECT_NEAR(sd, 0.7, 0.7 * 4.0 / std::sqrt(2.0 * double(n)));
}

// a tag seen from behind, or with a corner outside the image, is not reported
TEST(Simulator, ProjectTagsRejectsBackFacingAndPartialTags) {
  Simulator s(baseConfig(1.0, 1, false));
  const TagInfo& t = s.tags().front();
  const Pose T_imu_cam = SimConfig::eurocCam0Extrinsics();
  // camera 0.5 m above the tag, looking straight down at it (tagvio camera z along -tag z)
  const Pose T_tag_cam_front(Mat3(Eigen::Vector3d(1, -1, -1).asDiagonal()), Vec3(0, 0, 0.5));
  auto ids = [&](const Pose& T_tag_cam) {
    std::vector<int> v;
    for (const auto& d : s.projectTags(t.T_world_tag * T_tag_cam * T_imu_cam.inverse())) v.push_back(d.id);
    return v;
  };
  const auto front = ids(T_tag_cam_front);
  EXPECT_NE(std::find(front.begin(), front.end(), t.id), front.end());
  // same ray from below the tag plane, looking up at its back
  const Pose T_tag_cam_back(Mat3(Eigen::Vector3d(1, 1, 1).asDiagonal()), Vec3(0, 0, -0.5));
  const auto back = ids(T_tag_cam_back);
  EXPECT_EQ(std::find(back.begin(), back.end(), t.id), back.end());
  // so close that the tag overflows the image
  const Pose T_tag_cam_close(Mat3(Eigen::Vector3d(1, -1, -1).asDiagonal()), Vec3(0, 0, 0.03));
  const auto close = ids(T_tag_cam_close);
  EXPECT_EQ(std::find(close.begin(), close.end(), t.id), close.end());
}

// drops: a binomial fraction, decided per frame; SimSource skips them and strips the truth
TEST(SimSource, SameEventsAsSimulatorWithoutDroppedFramesOrTruth) {
  SimConfig c = baseConfig(10.0, 4, false);
  c.stress.dropped_fraction = 0.3;
  const SimRun ref = runAll(c);
  const long dropped = std::count_if(ref.frames.begin(), ref.frames.end(), [](const SimFrame& f) { return f.dropped; });
  // 200 frames, p = 0.3: mean 60, sd 6.5; 4 sd band
  EXPECT_GT(dropped, 60 - 26);
  EXPECT_LT(dropped, 60 + 26);

  long truth_events = 0;
  SimSource src(c, [&truth_events](const SimEvent&) { ++truth_events; });
  EXPECT_EQ(src.sizeHint(), 2000 + 200 - dropped);
  size_t i_imu = 0, i_cam = 0;
  long events = 0;
  int64_t last = INT64_MIN;
  while (auto e = src.next()) {
    ++events;
    const int64_t t = eventTimeNs(*e, src.calibration());
    ASSERT_GE(t, last);
    last = t;
    if (auto* imu = std::get_if<ImuSample>(&*e)) {
      ASSERT_LT(i_imu, ref.imu.size());
      EXPECT_TRUE(sameBits(imu->gyro, ref.imu[i_imu].measured.gyro));
      EXPECT_EQ(imu->t_ns, ref.imu[i_imu].measured.t_ns);
      ++i_imu;
    } else {
      const auto& f = std::get<CameraFrame>(*e);
      while (i_cam < ref.frames.size() && ref.frames[i_cam].dropped) ++i_cam;
      ASSERT_LT(i_cam, ref.frames.size());
      EXPECT_EQ(f.t_ns, ref.frames[i_cam].t_cam_ns);
      ASSERT_TRUE(f.detections.has_value());
      EXPECT_EQ(f.detections->size(), ref.frames[i_cam].detections->size());
      ++i_cam;
    }
  }
  EXPECT_EQ(events, src.sizeHint());
  EXPECT_EQ(truth_events, 2200);  // the sink sees dropped frames too
}

TEST(SimConfig, RejectsBadParameters) {
  auto expectBad = [](SimConfig c) { EXPECT_THROW(Simulator{std::move(c)}, ConfigError); };
  SimConfig c = baseConfig(1.0, 1, false);
  c.stress.exposure_s = 0.06;  // longer than the 50 ms frame period
  expectBad(c);
  c = baseConfig(1.0, 1, false);
  c.stress.dropped_fraction = 1.5;
  expectBad(c);
  c = baseConfig(1.0, 1, false);
  c.imu.rate_hz = 0;
  expectBad(c);
  c = baseConfig(-1.0, 1, false);
  expectBad(c);
  c = baseConfig(1.0, 1, false);
  c.motion = "no-such-preset";
  expectBad(c);
  c = baseConfig(1.0, 1, false);
  c.camera.model = DistortionModel::RadTan;  // without coefficients
  expectBad(c);
  c = baseConfig(1.0, 1, false);
  c.scene_path = scenePath("does-not-exist");
  EXPECT_THROW(Simulator{c}, InputError);
}

// pinhole from fovy: fx = fy = (H/2)/tan(fovy/2), centred principal point
TEST(SimConfig, PinholeFromFovy) {
  const CameraModel m = SimConfig::pinholeFromFovy(752, 480, 90.0);
  EXPECT_NEAR(m.fx, 240.0, 1e-12);
  EXPECT_NEAR(m.fy, 240.0, 1e-12);
  EXPECT_DOUBLE_EQ(m.cx, 375.5);
  EXPECT_DOUBLE_EQ(m.cy, 239.5);
}

// a TUM waypoint file drives the rig; duration <= 0 takes the whole file (here 2.5 s)
TEST(Simulator, TumWaypointFile) {
  const std::string path = ::testing::TempDir() + "/tagvio_sim_waypoints.txt";
  {
    std::FILE* f = std::fopen(path.c_str(), "w");
    ASSERT_NE(f, nullptr);
    std::fprintf(f, "# t x y z qx qy qz qw\n");
    for (int i = 0; i <= 10; ++i)
      std::fprintf(f, "%.3f %.4f 0.0 0.8 0 0 %.6f %.6f\n", 100.0 + 0.25 * i, 0.02 * i, std::sin(0.01 * i),
                   std::cos(0.01 * i));
    std::fclose(f);
  }
  SimConfig c = baseConfig(0.0, 1, false);
  c.tum_path = path;
  Simulator s(c);
  EXPECT_EQ(s.numImuSamples(), 500);
  EXPECT_EQ(s.numFrames(), 50);
  // the waypoints are hit: at t = 1 s (the 5th waypoint) the IMU is at x = 0.08 m
  const TrajectorySample ts = s.trajectory().sample(1.0);
  EXPECT_NEAR(ts.T_world_imu.p.x(), 0.08, 1e-9);
  EXPECT_NEAR(ts.T_world_imu.p.z(), 0.8, 1e-9);
  c.duration_s = 3.0;  // longer than the file
  EXPECT_THROW(Simulator{c}, ConfigError);
}

// the progress line (the bar itself draws only on a terminal)
TEST(ProgressBar, FormatShowsFractionCountsRateAndEta) {
  EXPECT_EQ(ProgressBar::format("sim", 50, 200, 10.0, 10), "sim [##        ]  25.0% 50/200 5.0/s ETA 0:30");
  EXPECT_EQ(ProgressBar::format("sim", 200, 200, 40.0, 4), "sim [####] 100.0% 200/200 5.0/s ETA 0:00");
  EXPECT_EQ(ProgressBar::format("sim", 7, -1, 3700.0), "sim 7 0.0/s 1:01:40");
  // not a terminal (forced off): nothing is written
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    ProgressBar bar(10, "x", 0, 0.0, f);
    for (int i = 0; i <= 10; ++i) bar.update(i);
  }
  EXPECT_EQ(std::ftell(f), 0L);
  std::fclose(f);
}

// measurement level with occluders: an occluded frame lost exactly one of the tags in view
TEST(Simulator, MeasurementLevelOccluderRemovesOneTag) {
  SimConfig c = baseConfig(20.0, 8, false);
  c.stress.occluded_fraction = 0.4;
  Simulator s(c);
  int occluded = 0, with_tags = 0;
  while (auto e = s.next()) {
    const auto* f = std::get_if<SimFrame>(&*e);
    if (!f) continue;
    const auto clean = s.projectTags(f->T_world_imu);
    if (clean.empty()) {
      EXPECT_FALSE(f->occluded);
      continue;
    }
    ++with_tags;
    occluded += f->occluded;
    EXPECT_EQ(f->detections->size() + (f->occluded ? 1 : 0), clean.size());
  }
  ASSERT_GT(with_tags, 300);
  // binomial(with_tags, 0.4): 4 sd band
  const double mean = 0.4 * with_tags, sd = std::sqrt(with_tags * 0.4 * 0.6);
  EXPECT_NEAR(double(occluded), mean, 4 * sd);
}
