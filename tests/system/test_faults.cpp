// Fault injection: the estimator (recommended defaults) on a measurement-level simulation (table, handheld, 20 s,
// 0.3 px corners) with one sensor fault (sim::FaultConfig). A fault mid-run (at 10 s) must leave the state error
// back within 2x its level of the 5 s before within 3 s; a fault present from the start (a wrong size, a duplicated
// id, a wrong extrinsic) is compared with the run without it, from 3 s on. Inconsistent input is reported
// (RunResult::warnings). The table of docs/reliability.md is what these tests print (lines starting `FAULT |`).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <memory>
#include <string>
#include <vector>

#include <unistd.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/eval/evaluation.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "test_paths.hpp"

using namespace tagvio;
namespace fs = std::filesystem;

namespace {

constexpr double kFaultAt = 10.0;   // [s] from the start of a 20 s run
constexpr double kDuration = 20.0;

struct FaultOutcome {
  RunResult run;
  double pre_p = 0, pre_r = 0;     // RMS position [m] / rotation [rad] error over the 5 s before the fault
  double peak_p = 0, peak_r = 0;   // largest error after the fault
  double post_p = 0, post_r = 0;   // RMS from 3 s after the fault to the end
  double recovery_s = 0;           // when the 0.5 s running RMS was last above 2x its level before the fault
  bool failed = false;
};

double rmsOf(const std::vector<double>& sq) {
  double s = 0;
  for (double x : sq) s += x;
  return sq.empty() ? 0.0 : std::sqrt(s / double(sq.size()));
}

// a fault at `at_s`; `reference` (the run without the fault) gives the level before it for a fault present from
// the start (at_s = 0)
FaultOutcome runFault(const sim::SimConfig& c, RunOptions opts, double at_s, const FaultOutcome* reference = nullptr) {
  auto gt = std::make_shared<std::vector<GtState>>();
  sim::SimSource src(c, sim::groundTruthRecorder(gt));
  const std::vector<TagPose> tags = sim::groundTruthTags(src.simulator());
  for (const auto& t : tags)
    if (!opts.filter.tags.sizes.count(t.id)) opts.filter.tags.sizes[t.id] = t.size;
  opts.progress = false;
  FaultOutcome o;
  try {
    o.run = runEstimator(src, opts);
  } catch (const RuntimeFailure& e) {
    o.failed = true;
    ADD_FAILURE() << "estimator failed: " << e.what();
    return o;
  }
  const TagPose* ref = nullptr;
  for (const auto& t : tags)
    if (t.id == o.run.reference_tag) ref = &t;
  if (!ref) {
    o.failed = true;
    ADD_FAILURE() << "no reference tag";
    return o;
  }
  const eval::Metrics m = eval::evaluate(o.run.states, eval::toReferenceFrame(*gt, ref->T));
  const int64_t t0 = c.start_time_ns, at = t0 + int64_t(at_s * 1e9);
  std::vector<double> pre_p, pre_r, post_p, post_r;
  for (const auto& r : m.rows) {
    const double ep = r.e_p.squaredNorm(), er = r.e_theta.squaredNorm();
    if (r.t_ns < at && r.t_ns >= at - 5'000'000'000) {
      pre_p.push_back(ep);
      pre_r.push_back(er);
    }
    if (r.t_ns >= at + (reference ? 3'000'000'000 : 0)) {
      o.peak_p = std::max(o.peak_p, std::sqrt(ep));
      o.peak_r = std::max(o.peak_r, std::sqrt(er));
    }
    if (r.t_ns >= at + 3'000'000'000) {
      post_p.push_back(ep);
      post_r.push_back(er);
    }
  }
  o.pre_p = reference ? reference->post_p : rmsOf(pre_p);
  o.pre_r = reference ? reference->post_r : rmsOf(pre_r);
  o.post_p = rmsOf(post_p);
  o.post_r = rmsOf(post_r);
  // recovery: the last time after the fault at which the running 0.5 s RMS of either error exceeds 2x its level
  for (size_t i = 0; i < m.rows.size(); ++i) {
    if (m.rows[i].t_ns < at + (reference ? 3'000'000'000 : 0)) continue;
    std::vector<double> wp, wr;
    for (size_t j = i + 1; j-- > 0 && m.rows[j].t_ns > m.rows[i].t_ns - 500'000'000;) {
      wp.push_back(m.rows[j].e_p.squaredNorm());
      wr.push_back(m.rows[j].e_theta.squaredNorm());
    }
    if (rmsOf(wp) > 2.0 * o.pre_p || rmsOf(wr) > 2.0 * o.pre_r)
      o.recovery_s = double(m.rows[i].t_ns - at) * 1e-9;
  }
  return o;
}

sim::SimConfig baseline() { return test::measurementSim("table", "handheld", kDuration, 2, 0.3); }

void print(const char* fault, const FaultOutcome& o) {
  const auto& k = o.run.counters;
  std::string report;
  for (const std::string& w : o.run.warnings()) report += (report.empty() ? "" : "; ") + w.substr(w.find(':') + 2, 40) + "...";
  std::printf("FAULT | %s | %.2f mm, %.3f deg | %.1f mm, %.3f deg | %.2f s | %.2f mm, %.3f deg | %ld | %ld | %s |\n",
              fault, o.pre_p * 1e3, o.pre_r * 180 / M_PI, o.peak_p * 1e3, o.peak_r * 180 / M_PI, o.recovery_s,
              o.post_p * 1e3, o.post_r * 180 / M_PI, k.outliers_gated, k.reinitialisations,
              report.empty() ? "-" : report.c_str());
}

// back within 2x the level before the fault within 3 s, and no divergence
void expectRecovered(const FaultOutcome& o) {
  ASSERT_FALSE(o.failed);
  EXPECT_LE(o.recovery_s, 3.0);
  EXPECT_LE(o.post_p, 2.0 * o.pre_p);
  EXPECT_LE(o.post_r, 2.0 * o.pre_r);
  EXPECT_LT(o.peak_p, 0.5) << "diverged";
}

// a fault present from the start: no divergence, and the error from 3 s on within 2x that of the run without it
void expectBounded(const FaultOutcome& o) {
  ASSERT_FALSE(o.failed);
  EXPECT_LE(o.post_p, 2.0 * o.pre_p);
  EXPECT_LT(o.peak_p, 0.02) << "diverged";
}

bool warned(const RunResult& r, const std::string& what) {
  for (const std::string& w : r.warnings())
    if (w.find(what) != std::string::npos) return true;
  return false;
}

}  // namespace

TEST(Faults, NoFault) {
  const FaultOutcome o = runFault(baseline(), RunOptions{}, kFaultAt);
  print("none", o);
  expectRecovered(o);
  EXPECT_LT(o.pre_p, 5e-3);
}

TEST(Faults, ImuSpikeOf50gFor5ms) {
  sim::SimConfig c = baseline();
  c.faults.imu_spike_at_s = kFaultAt;
  const FaultOutcome o = runFault(c, RunOptions{}, kFaultAt);
  print("IMU spike, 50 g for 5 ms", o);
  expectRecovered(o);
}

TEST(Faults, ImuDropoutOfHalfASecond) {
  sim::SimConfig c = baseline();
  c.faults.imu_dropout_at_s = kFaultAt;
  const FaultOutcome o = runFault(c, RunOptions{}, kFaultAt);
  print("IMU dropout, 0.5 s", o);
  expectRecovered(o);
}

TEST(Faults, FrameStampedLate) {
  sim::SimConfig c = baseline();
  c.faults.bad_stamp_at_s = kFaultAt;
  const FaultOutcome o = runFault(c, RunOptions{}, kFaultAt);
  print("one frame stamped 30 ms late", o);
  expectRecovered(o);
}

TEST(Faults, TagMovedBy5cm) {
  sim::SimConfig c = baseline();
  c.faults.moved_tag_id = 1;
  c.faults.moved_tag_at_s = kFaultAt;
  const FaultOutcome o = runFault(c, RunOptions{}, kFaultAt);
  print("tag 1 moved by 5 cm", o);
  expectRecovered(o);
  EXPECT_GE(o.run.counters.reinitialisations, 1) << "the moved tag is flagged by its re-initialisation";
}

TEST(Faults, DuplicatedTagId) {
  sim::SimConfig c = baseline();
  c.faults.duplicate_of = 1;
  c.faults.duplicate_as = 2;
  const FaultOutcome clean = runFault(baseline(), RunOptions{}, 0.0);
  const FaultOutcome o = runFault(c, RunOptions{}, 0.0, &clean);
  print("tag 1 printed with id 2", o);
  expectBounded(o);
  EXPECT_TRUE(warned(o.run, "id(s) 2 detected twice")) << "the duplicated id is reported";
}

TEST(Faults, TagSizeConfigured10PercentLarge) {
  const FaultOutcome clean = runFault(baseline(), RunOptions{}, 0.0);
  RunOptions opts;
  for (const TagPose& t : sim::groundTruthTags(sim::Simulator(baseline())))
    if (t.id == 1) opts.filter.tags.sizes[1] = 1.1 * t.size;
  ASSERT_EQ(opts.filter.tags.sizes.count(1), 1u);
  const FaultOutcome o = runFault(baseline(), opts, 0.0, &clean);
  print("tag 1 configured 10 % large", o);
  expectBounded(o);
  EXPECT_TRUE(warned(o.run, "tag(s) 1 taken out")) << "the inconsistent tag is reported and no longer used";
  EXPECT_EQ(o.run.counters.reinitialisations, 3) << "no storm: out after update.max_tag_reinitialisations";
}

// The filter cannot tell a wrong extrinsic from motion: the IMU attitude is off by the error. The run's extrinsics
// check (a filter that estimates them beside it, as `tagvio run` has it) measures the error and reports it;
// estimating the extrinsics online instead keeps the filter consistent and halves the error.
TEST(Faults, ExtrinsicRotated2deg) {
  sim::SimConfig c = baseline();
  c.calib_error.extrinsic_rotation = Vec3(0, 2.0 * M_PI / 180, 0);
  RunOptions checked;
  checked.check_extrinsics = true;
  const FaultOutcome clean = runFault(baseline(), checked, 0.0);
  const FaultOutcome o = runFault(c, checked, 0.0, &clean);
  print("extrinsic rotated by 2 deg", o);
  std::printf("[ info ] rotation check: %.3f +- %.3f deg (settled %.2f s); without the error %.3f +- %.3f deg\n",
              o.run.extrinsic_rotation_deg, o.run.extrinsic_rotation_sigma_deg, o.run.extrinsic_check_settled_s,
              clean.run.extrinsic_rotation_deg, clean.run.extrinsic_rotation_sigma_deg);
  EXPECT_LT(o.peak_p, 0.03) << "diverged";
  EXPECT_NEAR(o.run.extrinsic_rotation_deg, 2.0, 0.1) << "the check measures the error";
  // and settles within the 20 s (measured 6.0 s), its result then kept and its filter dropped
  EXPECT_GE(o.run.extrinsic_check_settled_s, 0.0);
  EXPECT_LE(o.run.extrinsic_rotation_sigma_deg, 0.05);
  EXPECT_TRUE(warned(o.run, "camera-IMU rotation")) << "and reports it";
  EXPECT_LT(clean.run.extrinsic_rotation_deg, 0.2);
  EXPECT_FALSE(warned(clean.run, "camera-IMU rotation")) << "a right calibration raises no warning";
  RunOptions online;
  online.filter.extrinsics.estimate = true;
  online.filter.extrinsics.sigma_rot = 0.05;
  online.filter.extrinsics.sigma_pos = 0.01;
  const fs::path out = fs::temp_directory_path() / ("tagvio_faults_ext_" + std::to_string(::getpid()));
  fs::remove_all(out);
  online.out_dir = out.string();
  const FaultOutcome e = runFault(c, online, 0.0, &clean);
  print("extrinsic rotated by 2 deg, extrinsics.estimate", e);
  EXPECT_LT(e.post_r, 0.5 * o.post_r);
  EXPECT_LT(e.peak_p, 0.03) << "diverged";
  // the online estimate and its covariance: near the true rotation (the simulator's, 2 deg from the calibration
  // written), consistent with its own covariance, and in states.csv and summary.json
  ASSERT_TRUE(e.run.final_state.has_value());
  const FilterState& f = *e.run.final_state;
  ASSERT_EQ(f.extrinsics_cov.rows(), 6);
  const Vec3 err = logQuat(c.T_imu_cam.q.conjugate() * f.T_imu_cam.q);
  const Mat3 C = f.extrinsics_cov.bottomRightCorner<3, 3>();
  const double nees = err.dot(C.ldlt().solve(err));
  std::printf("[ info ] online extrinsics: %.3f deg from the truth, sigma %.3f deg per axis, NEES %.2f (d = 3)\n",
              err.norm() * 180 / M_PI, std::sqrt(C.trace() / 3) * 180 / M_PI, nees);
  EXPECT_LT(nees, 16.27) << "chi2_3(0.999)";
  EXPECT_LT(err.norm(), 0.1 * M_PI / 180);  // (measured 0.041 deg)
  std::ifstream states(out / "states.csv");
  std::string header, row, last;
  std::getline(states, header);
  while (std::getline(states, row)) last = row;
  EXPECT_NE(header.find(",ic_p_x,ic_p_y,ic_p_z,ic_q_w,ic_q_x,ic_q_y,ic_q_z,Pext_00,"), std::string::npos) << header;
  EXPECT_NE(header.find(",Pext_55"), std::string::npos);
  EXPECT_EQ(std::count(header.begin(), header.end(), ','), std::count(last.begin(), last.end(), ','));
  std::ifstream summary(out / "summary.json");
  const std::string json((std::istreambuf_iterator<char>(summary)), std::istreambuf_iterator<char>());
  EXPECT_NE(json.find("\"extrinsics\": {\"T_imu_cam\": {\"p\": ["), std::string::npos) << json;
  EXPECT_NE(json.find("\"sigma_theta_rad\": ["), std::string::npos);
  fs::remove_all(out);
}
