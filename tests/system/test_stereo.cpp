// Several cameras: `tagvio simulate --stereo` adds EuRoC's cam1 and writes mav0/cam1 (cam0's files stay those of
// the monocular rig), the EuRoC and corner-CSV sources read every camN, and the filter takes the views of both
// cameras into one state. Two cameras with independent corner noise halve the measurement variance: at the
// measurement level the position and the tag map come out below 0.8x of cam0 alone.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "cli_helpers.hpp"
#include "test_paths.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/eval/evaluation.hpp"
#include "tagvio/filter/tag_ekf.hpp"
#include "tagvio/io/calibration_io.hpp"
#include "tagvio/io/sources.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "tagvio/sim/sim_spec.hpp"

#include <unistd.h>

using namespace tagvio;

namespace {
namespace fs = std::filesystem;
using tagvio::test::runCli;
using tagvio::test::slurp;

// a 3 s rendered table dataset of the stereo rig and of cam0 alone, same seed (once per test program)
const fs::path& datasets() {
  static const fs::path d = [] {
    const fs::path dir = fs::temp_directory_path() / ("tagvio_stereo_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string common = "simulate --scene " + tagvio::test::scenePath("table") + " --duration 3 --seed 4 --quiet";
    auto r = runCli(common + " --stereo --bag --out " + (dir / "S").string());
    EXPECT_EQ(r.code, 0) << r.output;
    r = runCli(common + " --out " + (dir / "M").string());
    EXPECT_EQ(r.code, 0) << r.output;
    return dir;
  }();
  return d;
}

// RMS of the estimated tags' position errors in the reference tag's frame [m]
double tagMapError(const eval::Metrics& m) {
  double s = 0;
  for (const auto& t : m.tags) s += t.e.head<3>().squaredNorm();
  return m.tags.empty() ? NAN : std::sqrt(s / static_cast<double>(m.tags.size()));
}

struct Outcome {
  RunResult run;
  eval::Metrics m;
};

// a measurement-level run with the filter's white corner model at the simulated noise (0.5 px)
Outcome runSpec(const std::string& spec) {
  sim::SimConfig c = sim::parseSimSpec(spec);
  auto gt = std::make_shared<std::vector<GtState>>();
  sim::SimSource src(c, sim::groundTruthRecorder(gt));
  const std::vector<TagPose> gt_tags = sim::groundTruthTags(src.simulator());
  RunOptions opts;
  opts.filter.corner_noise = ekf::CornerNoiseOptions::white();
  opts.filter.update.sigma_px = c.detection_noise_px;
  opts.filter.update.chi2_threshold = 26.12;  // chi2_8(0.999): white Gaussian corners
  for (const auto& t : gt_tags) opts.filter.tags.sizes[t.id] = t.size;
  opts.progress = false;
  Outcome o;
  o.run = runEstimator(src, opts);
  for (const auto& t : gt_tags)
    if (t.id == o.run.reference_tag) {
      o.m = eval::evaluate(o.run.states, eval::toReferenceFrame(*gt, t.T));
      eval::evaluateTags(eval::tagPoses(o.run.map), gt_tags, o.run.reference_tag, o.m);
    }
  return o;
}

}  // namespace

// cam0 of the stereo rig is the monocular rig's cam0, file for file; cam1 has EuRoC cam1's calibration and its own
// images, of the same instants
TEST(Stereo, SimulatedRigAddsCam1) {
  const fs::path& d = datasets();
  const fs::path s = d / "S" / "mav0", m = d / "M" / "mav0";
  EXPECT_EQ(slurp(s / "cam0" / "data.csv"), slurp(m / "cam0" / "data.csv"));
  EXPECT_EQ(slurp(s / "cam0" / "sensor.yaml"), slurp(m / "cam0" / "sensor.yaml"));
  EXPECT_FALSE(fs::exists(m / "cam1"));
  ASSERT_TRUE(fs::exists(s / "cam1" / "sensor.yaml"));
  EXPECT_EQ(slurp(s / "cam1" / "data.csv"), slurp(s / "cam0" / "data.csv")) << "one trigger: the same stamps";
  const std::string first = "1175000000.png";  // the 24th frame: tags in view
  ASSERT_TRUE(fs::exists(s / "cam0" / "data" / first));
  EXPECT_EQ(slurp(s / "cam0" / "data" / first), slurp(m / "cam0" / "data" / first));
  EXPECT_NE(slurp(s / "cam1" / "data" / first), slurp(s / "cam0" / "data" / first));
  const CameraCalibration cam1 =
      readEurocCameraYaml((s / "cam1" / "sensor.yaml").string(), (s / "imu0" / "sensor.yaml").string());
  const CameraCalibration euroc = sim::SimConfig::eurocCam1(false);
  EXPECT_LT((cam1.T_imu_cam.matrix() - euroc.T_imu_cam.matrix()).norm(), 1e-12);
  EXPECT_DOUBLE_EQ(cam1.camera.cx, 379.999);
  // baseline of the VI-Sensor's stereo pair
  const double baseline = (cam1.T_imu_cam.p - sim::SimConfig::eurocCam0Extrinsics().p).norm();
  EXPECT_NEAR(baseline, 0.110, 0.001);

  EurocSource src((d / "S").string());
  EXPECT_EQ(src.calibration().numCameras(), 2);
  EXPECT_EQ(src.numFrames(), 120u);
  // the two frames of an instant come one after the other, cam0 first, after the IMU sample of that instant
  int64_t last_t = -1;
  int last_cam = -1;
  while (auto e = src.next()) {
    if (const auto* f = std::get_if<CameraFrame>(&*e)) {
      if (f->camera == 1) {
        EXPECT_EQ(last_cam, 0);
        EXPECT_EQ(f->t_ns, last_t);
      }
      last_t = f->t_ns;
      last_cam = f->camera;
    } else {
      last_cam = -1;
    }
  }
  SourceOptions mono;
  mono.max_cameras = 1;
  EXPECT_EQ(EurocSource((d / "S").string(), mono).calibration().numCameras(), 1);
}

// `tagvio run` on the stereo folder uses both cameras (twice the detections), `--mono` gives the monocular rig's
// estimates byte for byte, the stereo bag gives the folder's; `tagvio detect` writes cam1/ and cam1_sensor.yaml, and
// its corner files replay like the images
TEST(Stereo, RunDetectAndReplay) {
  const fs::path& d = datasets();
  const auto stereo = runCli("run " + (d / "S").string() + " --out " + (d / "ES").string());
  ASSERT_EQ(stereo.code, 0) << stereo.output;
  EXPECT_NE(stereo.output.find("120 frames of 2 cameras"), std::string::npos) << stereo.output;
  const auto mono = runCli("run " + (d / "S").string() + " --mono --out " + (d / "E1").string());
  ASSERT_EQ(mono.code, 0) << mono.output;
  const auto mono_rig = runCli("run " + (d / "M").string() + " --out " + (d / "EM").string());
  ASSERT_EQ(mono_rig.code, 0) << mono_rig.output;
  EXPECT_EQ(slurp(d / "E1" / "states.csv"), slurp(d / "EM" / "states.csv"));
  const auto a = tagvio::test::csvRows(d / "ES" / "frames.csv"), b = tagvio::test::csvRows(d / "EM" / "frames.csv");
  ASSERT_EQ(a.size(), b.size()) << "one filter frame per instant";
  double da = 0, db = 0;
  for (size_t i = 0; i < a.size(); ++i) da += a[i][1], db += b[i][1];
  EXPECT_GT(da, 1.8 * db) << "cam1 sees the table's tags too";

  const auto det = runCli("detect " + (d / "S").string() + " --quiet --out " + (d / "C").string());
  ASSERT_EQ(det.code, 0) << det.output;
  EXPECT_TRUE(fs::exists(d / "C" / "cam1_sensor.yaml"));
  EXPECT_TRUE(fs::is_directory(d / "C" / "cam1"));
  const auto replay = runCli("run " + (d / "C").string() + " --out " + (d / "CR").string());
  ASSERT_EQ(replay.code, 0) << replay.output;
  EXPECT_NE(replay.output.find("of 2 cameras"), std::string::npos) << replay.output;
  EXPECT_EQ(slurp(d / "ES" / "frames.csv"), slurp(d / "CR" / "frames.csv"));
  const auto x = tagvio::test::csvRows(d / "ES" / "states.csv"), y = tagvio::test::csvRows(d / "CR" / "states.csv");
  ASSERT_EQ(x.size(), y.size());
  ASSERT_GT(x.size(), 50u);
  double worst = 0;
  for (size_t i = 0; i < x.size(); ++i)
    for (size_t j = 1; j < 4; ++j) worst = std::max(worst, std::abs(x[i][j] - y[i][j]));
  EXPECT_LT(worst, 1e-9) << "position differs by " << worst << " m";

  // the stereo bag (cam1 on /cam1/image_raw, the calibration from the folder beside it): the folder's estimates
  const auto bag = runCli("run " + (d / "S" / "data.bag").string() + " --out " + (d / "EB").string());
  ASSERT_EQ(bag.code, 0) << bag.output;
  EXPECT_NE(bag.output.find("120 frames on /cam0/image_raw, /cam1/image_raw"), std::string::npos) << bag.output;
  EXPECT_EQ(slurp(d / "ES" / "states.csv"), slurp(d / "EB" / "states.csv"));

  // a corner folder with cam1/ but no cam1_sensor.yaml: the missing file is named
  fs::remove(d / "C" / "cam1_sensor.yaml");
  const auto broken = runCli("run " + (d / "C").string());
  EXPECT_EQ(broken.code, 2) << broken.output;
  EXPECT_NE(broken.output.find("cam1_sensor.yaml"), std::string::npos) << broken.output;
}

// a detection of a camera the calibration does not have is refused, not used as cam0's
TEST(Stereo, UnknownCameraIsRefused) {
  Calibration calib;
  TagEkf ekf(calib, FilterConfig{});
  TagDetection d;
  d.id = 0;
  d.camera = 1;
  EXPECT_THROW(ekf.addFrame(0, {d}), ConfigError);
}

// room / fast at the measurement level (white corner noise of 0.5 px, independent per camera, and the filter's
// white model of it), 30 s, six seeds: the second camera halves the corner variance; position and tag map errors
// (RMS over the seeds) drop well below 0.8x of cam0 alone where the tags are in view, less across the gaps the IMU
// bridges alone
TEST(Stereo, TwoCamerasBeatOneMeasurementLevel) {
  double pos1 = 0, pos2 = 0, map1 = 0, map2 = 0, nees2 = 0;
  const int seeds = 6;
  for (int seed = 1; seed <= seeds; ++seed) {
    const std::string spec = "sim:scene=" + tagvio::test::scenePath("room") +
                             ",motion=fast,duration=30,measurement=1,seed=" + std::to_string(seed);
    const Outcome one = runSpec(spec), two = runSpec(spec + ",stereo=1");
    ASSERT_GT(one.m.n, 500);
    ASSERT_EQ(two.m.n, one.m.n);
    std::printf("seed %d: position %.2f / %.2f mm, tag map %.2f / %.2f mm, pose NEES %.2f / %.2f\n", seed,
                two.m.ate_pos_rmse * 1e3, one.m.ate_pos_rmse * 1e3, tagMapError(two.m) * 1e3, tagMapError(one.m) * 1e3,
                two.m.mean_nees_pose, one.m.mean_nees_pose);
    pos1 += one.m.ate_pos_rmse * one.m.ate_pos_rmse, pos2 += two.m.ate_pos_rmse * two.m.ate_pos_rmse;
    map1 += std::pow(tagMapError(one.m), 2), map2 += std::pow(tagMapError(two.m), 2);
    nees2 += two.m.mean_nees_pose / seeds;
  }
  const double pos = std::sqrt(pos2 / pos1), map = std::sqrt(map2 / map1);
  std::printf("over the seeds: position ratio %.2f, tag map ratio %.2f, mean pose NEES %.2f (two cameras)\n", pos, map,
              nees2);
  EXPECT_LT(pos, 0.8);
  EXPECT_LT(map, 0.8);
  // and it stays consistent: the second camera's information is not counted twice
  EXPECT_LT(nees2, 9.0);
}
