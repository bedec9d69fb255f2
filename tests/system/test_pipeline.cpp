// runEstimator: its detection thread (frames reach the filter in the source's order with the detections the
// detector gives on its own, a detector error reaches the caller), its checked outputs, and a run that keeps no
// history.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/eval/online_metrics.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "test_paths.hpp"

using namespace tagvio;

namespace {

const std::string kGridImage =
    std::string(TAGVIO_SHARED_DATA_DIR) + "/euroc_aprilgrid_image/cam0_1403709395937837056.png";

// a scripted source: frame k is images[k % size] at 20 Hz, 10 IMU samples at rest between frames
class ScriptedSource : public SensorSource {
 public:
  ScriptedSource(std::vector<cv::Mat> images, int frames) : images_(std::move(images)), frames_(frames) {
    calib_.camera.width = 752;
    calib_.camera.height = 480;
  }
  const Calibration& calibration() const override { return calib_; }
  std::string describe() const override { return "scripted"; }
  std::optional<SensorEvent> next() override {
    if (k_ >= 11 * frames_) return std::nullopt;
    const int frame = k_ / 11, sub = k_ % 11;
    ++k_;
    const int64_t t = 1'000'000'000 + frame * 50'000'000LL + sub * 5'000'000LL;
    if (sub == 10) {
      CameraFrame f;
      f.t_ns = t;
      f.image = images_[static_cast<size_t>(frame) % images_.size()];
      return SensorEvent(f);
    }
    ImuSample s;
    s.t_ns = t;
    s.accel = Vec3(0, 0, 9.81);
    return SensorEvent(s);
  }

 private:
  Calibration calib_;
  std::vector<cv::Mat> images_;
  int frames_;
  int k_ = 0;
};

}  // namespace

// The real AprilGrid image alternating with an empty one: every frame is in RunResult::frames, in time order,
// with as many detections as the detector finds on that image by itself.
TEST(Pipeline, FramesReachTheFilterInOrderWithTheirOwnDetections) {
  const cv::Mat grid = cv::imread(kGridImage, cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(grid.empty()) << kGridImage;
  const cv::Mat blank(grid.size(), CV_8UC1, cv::Scalar(128));
  RunOptions o;
  o.progress = false;
  o.detector.family = "aprilgrid";
  const size_t on_grid = TagDetector(o.detector).detect(grid).size();
  ASSERT_GE(on_grid, 30u);
  ScriptedSource src({grid, blank, blank}, 12);
  const RunResult r = runEstimator(src, o);
  ASSERT_EQ(r.frames.size(), 12u);
  for (size_t k = 0; k < r.frames.size(); ++k) {
    EXPECT_EQ(r.frames[k].first, 1'000'000'000 + static_cast<int64_t>(k) * 50'000'000LL + 50'000'000LL) << k;
    EXPECT_EQ(static_cast<size_t>(r.frames[k].second), k % 3 == 0 ? on_grid : 0u) << k;
  }
  EXPECT_GT(r.time_detect_s, 0.0);
  EXPECT_LE(r.time_wait_detection_s, r.time_total_s);
}

// A colour image is refused by the detector on its thread; the error names the cause in the caller's thread.
TEST(Pipeline, ADetectorErrorReachesTheCaller) {
  cv::Mat colour(480, 752, CV_8UC3, cv::Scalar(10, 20, 30));
  ScriptedSource src({colour}, 3);
  RunOptions o;
  o.progress = false;
  try {
    runEstimator(src, o);
    FAIL() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("8-bit single-channel"), std::string::npos) << e.what();
  }
}

// A write that cannot complete (here every output goes to /dev/full, as on a full disk) is a RuntimeFailure that
// names the file, never a silent success with empty files.
TEST(Pipeline, AFullDiskIsAFailureNamingTheFile) {
  namespace fs = std::filesystem;
  const fs::path d = fs::temp_directory_path() / ("tagvio_full_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  for (const char* f : {"trajectory.tum", "states.csv", "updates.csv", "frames.csv", "tags_over_time.csv"})
    fs::create_symlink("/dev/full", d / f);
  const cv::Mat blank(480, 752, CV_8UC1, cv::Scalar(128));
  ScriptedSource src({blank}, 3);
  RunOptions o;
  o.progress = false;
  o.out_dir = d.string();
  try {
    runEstimator(src, o);
    FAIL() << "expected a RuntimeFailure";
  } catch (const RuntimeFailure& e) {
    EXPECT_NE(std::string(e.what()).find(d.string()), std::string::npos) << e.what();
  }
  // the summary, which has room here, says that the run is not complete and why
  std::ifstream sj(d / "summary.json");
  const std::string summary((std::istreambuf_iterator<char>(sj)), std::istreambuf_iterator<char>());
  EXPECT_NE(summary.find("\"complete\": false"), std::string::npos) << summary;
  EXPECT_NE(summary.find("No space left on device"), std::string::npos) << summary;
  EXPECT_FALSE(fs::exists(d / "summary.json.tmp"));
  fs::remove_all(d);
}

// Without keep_history a run holds no states, updates or frames, yet its counts, mean NIS and start-up report are
// those of a run that keeps them, and evaluated as it goes (as `tagvio run` does) it gives the batch accuracy
// while the ground truth held stays at a few frames' worth instead of the run's 6,000 samples.
TEST(Pipeline, ARunThatKeepsNoHistoryCountsAndEvaluatesTheSame) {
  const sim::SimConfig c = test::measurementSim("table", "handheld", 30.0, 4, 0.3);
  RunOptions kept;
  kept.progress = false;
  auto gt = std::make_shared<std::vector<GtState>>();
  sim::SimSource src_kept(c, sim::groundTruthRecorder(gt));
  const std::vector<TagPose> gt_tags = sim::groundTruthTags(src_kept.simulator());
  for (const auto& t : gt_tags) kept.filter.tags.sizes[t.id] = t.size;
  const RunResult a = runEstimator(src_kept, kept);

  RunOptions flat = kept;
  flat.keep_history = false;
  auto truth = std::make_shared<eval::GroundTruthStream>();
  sim::SimSource src_flat(c, sim::groundTruthRecorder([truth](const GtState& g) { truth->push(g); }));
  eval::LiveEvaluation live(truth, gt_tags);
  size_t most_held = 0;
  flat.on_state = [&](const EstState& e, int ref) { live.addEstimate(e, ref); };
  flat.on_frame = [&](const TagEkf&, int64_t t) {
    live.advance(t);
    most_held = std::max(most_held, truth->size());
  };
  const RunResult b = runEstimator(src_flat, flat);

  EXPECT_TRUE(b.states.empty() && b.updates.empty() && b.frames.empty());
  ASSERT_GT(a.states.size(), 500u);
  EXPECT_EQ(b.n_states, static_cast<long>(a.states.size()));
  EXPECT_EQ(a.n_states, b.n_states);
  EXPECT_EQ(b.counters.frames, static_cast<long>(a.frames.size()));
  EXPECT_DOUBLE_EQ(b.meanNis(), a.meanNis());
  EXPECT_EQ(b.startupReport(kept.filter), a.startupReport(kept.filter));
  EXPECT_EQ(b.first_frame_t_ns, a.frames.front().first);

  const TagPose* ref = nullptr;
  for (const auto& t : gt_tags)
    if (t.id == a.reference_tag) ref = &t;
  ASSERT_NE(ref, nullptr);
  const eval::Metrics batch = eval::evaluate(a.states, eval::toReferenceFrame(*gt, ref->T));
  const eval::Metrics online = live.finish();
  EXPECT_EQ(online.n, batch.n);
  EXPECT_GT(batch.n, 500);
  EXPECT_NEAR(online.ate_pos_rmse, batch.ate_pos_rmse, 1e-12);
  EXPECT_NEAR(online.mean_nees_pose, batch.mean_nees_pose, 1e-9);
  EXPECT_GT(gt->size(), 5000u);
  EXPECT_LE(most_held, 60u) << "ground truth held while running (200 Hz IMU, 20 Hz frames)";
}
