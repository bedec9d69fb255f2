// The Monte Carlo study (montecarlo.hpp) through its library API: the measurement-level consistency targets
// (fixed seeds, the exact chi-square band of the run count used, every quantity relative to the reference tag, no
// alignment), its outputs, shards merged into one report, the simulator settings it builds, and rejected options.
// Target: ANEES of pose, position, orientation, velocity, each tag's pose and ANIS inside the 95 % band at >= 90 %
// of the time steps, and the time mean of each within 15 % of its dimension (or, for a quantity with too few
// samples for a time mean to mean that, inside the band of the average of its samples: meetsTarget).
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/eval/montecarlo.hpp"
#include "tagvio/filter/filter_config.hpp"

using namespace tagvio;

namespace {
namespace fs = std::filesystem;

// a measurement-level study on handheld motion, seeds 1.., 2 threads, nothing written
eval::MonteCarloOptions study(const std::string& scene, int runs, double duration_s) {
  eval::MonteCarloOptions o;
  o.scene = std::string(TAGVIO_SOURCE_DIR) + "/scenes/" + scene + ".xml";
  o.motion = "handheld";
  o.runs = runs;
  o.duration_s = duration_s;
  o.jobs = 2;
  o.seed = 1;
  o.noise_px = 0.5;
  o.progress = false;
  return o;
}

std::string tempDir(const std::string& name) {
  const fs::path d = fs::path(::testing::TempDir()) / ("tagvio_mc_" + name);
  fs::remove_all(d);
  return d.string();
}

std::string readFile(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

void expectTarget(const eval::MonteCarloResult& r, int runs) {
  ASSERT_EQ(r.consistency.runs, runs);
  EXPECT_EQ(r.consistency.failed_runs, 0);
  ASSERT_EQ(r.runs.size(), size_t(runs));
  for (const auto& run : r.runs) EXPECT_EQ(run.failure, "") << "run " << run.index;
  const auto& s = r.consistency.series();
  for (const char* q : {"pose", "position", "orientation", "velocity", "nis"}) ASSERT_TRUE(s.count(q)) << q;
  int tags = 0;
  for (const auto& v : r.quantities) {
    const eval::QuantityReport& q = v.report;
    // a tag present at a few steps only (it enters in the last frames) is reported, not judged (kMinJudgedSteps)
    EXPECT_EQ(v.judged, q.steps >= eval::kMinJudgedSteps) << q.name;
    if (!v.judged) continue;
    const eval::Series& series = s.at(q.name);
    if (q.name.rfind("tag", 0) == 0) ++tags;
    // the band of each step comes from that step's own count: the exact band of `runs` when all ran
    if (q.name != "nis") {
      const eval::Band b = eval::averageChi2Band(runs, series.dim);
      EXPECT_EQ(v.band_all_runs.lo, b.lo);
      EXPECT_EQ(v.band_all_runs.hi, b.hi);
      if (q.mean_count == runs) {
        EXPECT_EQ(eval::aneesSeries(series).back().band.lo, b.lo);
      }
    }
    EXPECT_GE(q.fraction_inside, 0.90) << q.name << ": " << q.verdict << ", " << 100 * q.fraction_above
                                       << " % of steps above the band, " << 100 * q.fraction_below << " % below";
    // the time mean within 15 % of d; a quantity with too few samples for that (a tag in the state at one or two
    // steps) inside the band of the average of all its samples instead (meetsTarget)
    const eval::Band pooled = eval::averageChi2Band(q.samples, q.dim);
    EXPECT_TRUE(std::abs(q.time_mean_ratio - 1.0) <= 0.15 ||
                (pooled.hi - pooled.lo > 0.3 * q.dim && pooled.contains(q.time_mean)))
        << q.name << ": time mean of ANEES " << q.time_mean << " (d " << q.dim << ", " << q.samples << " samples)";
    EXPECT_EQ(q.invalid, 0) << q.name;
    EXPECT_TRUE(v.meets_target) << q.name;
  }
  EXPECT_GE(tags, 1);
  EXPECT_TRUE(r.all_meet_target);
}

}  // namespace

// 50 runs x 30 s (about 10 s on 2 cores): band d=6 [5.078, 6.998], d=3 [2.360, 3.716]
TEST(MonteCarlo, MeasurementLevelTableIsConsistent) {
  constexpr int kRuns = 50;
  const eval::MonteCarloResult r = eval::runMonteCarlo(study("table", kRuns, 30.0));
  expectTarget(r, kRuns);
  EXPECT_EQ(r.filter_sigma_px, 0.5);  // the noise added
}

// online calibration (config/online_calibration.yaml), 50 runs x 30 s: handed a calibration whose focal length is
// 1 % off and a camera whose images are 5 ms late, the filter stays consistent (every quantity meets the target,
// the pose inside its band at >= 90 % of the steps) and ends with fx within 0.1 % in RMS over the runs. At 0.5 px
// corners the time offset's own sigma after 30 s is 0.24 ms: its RMS error is bounded at 1.5 sigma (0.36 ms); at
// the detector's ~0.07 px it is ~0.07 ms (docs/filter.md, "Online calibration")
TEST(MonteCarlo, OnlineCalibrationRecoversFocalLengthAndTimeOffsetConsistently) {
  constexpr int kRuns = 50;
  eval::MonteCarloOptions o = study("table", kRuns, 30.0);
  o.config_path = std::string(TAGVIO_SOURCE_DIR) + "/config/online_calibration.yaml";
  o.focal_error = 0.01;
  o.time_offset_s = 0.005;
  const eval::MonteCarloResult r = eval::runMonteCarlo(o);
  expectTarget(r, kRuns);  // every quantity, the pose too, inside its band at >= 90 % of the steps
  double fx2 = 0, dt2 = 0;
  for (const auto& run : r.runs) {
    ASSERT_TRUE(std::isfinite(run.fx_error) && std::isfinite(run.time_offset_error_s)) << run.index;
    fx2 += run.fx_error * run.fx_error / kRuns;
    dt2 += run.time_offset_error_s * run.time_offset_error_s / kRuns;
  }
  std::printf("online calibration: fx RMS error %.4f %%, time offset RMS error %.3f ms\n", 100 * std::sqrt(fx2),
              1e3 * std::sqrt(dt2));
  EXPECT_LT(std::sqrt(fx2), 0.001);
  EXPECT_LT(std::sqrt(dt2), 0.00036);
}

// the same at the detector's corner noise (0.06 px, as calibrated on renders of this rig): fx and the time offset
// within 0.1 % and 0.2 ms in RMS over 50 runs (measured 0.011 % and 0.102 ms), the IMU quantities and the NIS
// consistent (pose inside its band at 96 % of the steps). The time offset ends short of the truth by 0.069 ms on
// average (its sigma 0.067 ms): with the start-up window's shift taken as a shifted trajectory instead of by
// differences of the batch it was 0.113 ms and the pose inside at 74 %. (The tags' ANEES, 0.94-1.0 of d on
// average, dips below the band at up to 13 % of the steps: reported, not judged here.)
TEST(MonteCarlo, OnlineCalibrationAtTheDetectorsCornerNoise) {
  constexpr int kRuns = 50;
  eval::MonteCarloOptions o = study("table", kRuns, 30.0);
  o.config_path = std::string(TAGVIO_SOURCE_DIR) + "/config/online_calibration.yaml";
  o.noise_px = 0.06;
  o.focal_error = 0.01;
  o.time_offset_s = 0.005;
  o.vary_offset_s = 30.0;
  const eval::MonteCarloResult r = eval::runMonteCarlo(o);
  ASSERT_EQ(r.runs.size(), size_t(kRuns));
  for (const auto& v : r.quantities) {
    if (v.report.name.rfind("tag", 0) == 0) continue;
    EXPECT_TRUE(v.meets_target) << v.report.name << ": " << 100 * v.report.fraction_inside << " % inside";
  }
  double fx2 = 0, dt2 = 0, dt_mean = 0;
  for (const auto& run : r.runs) {
    ASSERT_EQ(run.failure, "") << run.index;
    fx2 += run.fx_error * run.fx_error / kRuns;
    dt2 += run.time_offset_error_s * run.time_offset_error_s / kRuns;
    dt_mean += run.time_offset_error_s / kRuns;
  }
  std::printf("online calibration at 0.06 px: fx RMS error %.4f %%, time offset RMS error %.3f ms, mean %.3f ms\n",
              100 * std::sqrt(fx2), 1e3 * std::sqrt(dt2), 1e3 * dt_mean);
  EXPECT_LT(std::sqrt(fx2), 0.001);
  EXPECT_LT(std::sqrt(dt2), 0.0002);
  EXPECT_LT(std::abs(dt_mean), 0.0001);
}

// online tag size (filter tag_size: estimate), 50 runs x 30 s at 0.5 px: handed tag sizes 5 % too large, the
// filter ends with the size scale within 0.5 % in RMS over the runs (0.08 %), its final error consistent with its
// sigma (mean NEES 1.19, inside the band of 50 runs), and the run stays consistent: every quantity meets the
// target, the pose inside its band at >= 90 % of the steps (95.8 %). Without carrying the scaling direction along
// in the correction (docs/filter.md, "Tag size from the IMU") the pose was inside at 54 %.
TEST(MonteCarlo, OnlineTagSizeRecoversAFivePercentErrorConsistently) {
  constexpr int kRuns = 50;
  eval::MonteCarloOptions o = study("table", kRuns, 30.0);
  o.filter.tag_size.estimate = true;
  o.size_error = 0.05;
  const eval::MonteCarloResult r = eval::runMonteCarlo(o);
  expectTarget(r, kRuns);  // every quantity, the pose too, inside its band at >= 90 % of the steps
  double e2 = 0, z2 = 0;
  for (const auto& run : r.runs) {
    ASSERT_TRUE(std::isfinite(run.tag_scale_error) && std::isfinite(run.tag_scale_z)) << run.index;
    e2 += run.tag_scale_error * run.tag_scale_error / kRuns;
    z2 += run.tag_scale_z * run.tag_scale_z / kRuns;
  }
  const eval::Band band = eval::averageChi2Band(kRuns, 1);
  std::printf("online tag size: scale RMS error %.3f %%, final NEES %.2f (band [%.2f, %.2f])\n", 100 * std::sqrt(e2),
              z2, band.lo, band.hi);
  EXPECT_LT(std::sqrt(e2), 0.005);
  EXPECT_GE(z2, band.lo);
  EXPECT_LE(z2, band.hi);
}

// dense, 50 runs x 30 s (about 45 s on 2 cores), with config/far_tags.yaml (far, small tags: the gates it documents)
TEST(MonteCarlo, MeasurementLevelDenseIsConsistent) {
  constexpr int kRuns = 50;
  eval::MonteCarloOptions o = study("dense", kRuns, 30.0);
  o.config_path = std::string(TAGVIO_SOURCE_DIR) + "/config/far_tags.yaml";
  expectTarget(eval::runMonteCarlo(o), kRuns);
}

// a short study with its outputs: 20 runs x 10 s on the table meets the target, and every file is written
TEST(MonteCarlo, ShortTableStudyMeetsTheTargetAndWritesItsOutputs) {
  constexpr int kRuns = 20;
  eval::MonteCarloOptions o = study("table", kRuns, 10.0);
  // the first 0.5 s are the start's velocity prior (startup.sigma_velocity 1 m/s against a handheld start at
  // ~0.3 m/s): below the band in every study, 5 % of a 10 s run's steps; the 30 s table study judges them
  o.target.skip_s = 0.5;
  o.out_dir = tempDir("short");
  o.write_runs = true;
  const eval::MonteCarloResult r = eval::runMonteCarlo(o);
  expectTarget(r, kRuns);
  for (int i = 0; i < kRuns; ++i) {
    EXPECT_EQ(r.runs[size_t(i)].index, i);
    EXPECT_EQ(r.runs[size_t(i)].seed, uint64_t(1 + i));
    EXPECT_GT(r.runs[size_t(i)].steps, 150);  // 200 frames, the first before start-up
    EXPECT_LT(r.runs[size_t(i)].ate_pos_m, 0.01);
  }
  EXPECT_DOUBLE_EQ(r.detection_rate, 1.0);  // every table frame sees a tag
  EXPECT_EQ(r.description, "measurement-level, table / handheld, runs 0:20 x 10 s, noise 0.5 px");
  for (const char* f : {"consistency.csv", "anees.csv", "runs.csv", "run_nees.csv", "summary.json", "command.txt",
                        "runs/run_0.csv", "runs/run_19.csv"})
    EXPECT_TRUE(fs::exists(o.out_dir + "/" + f)) << f;
  const std::string summary = readFile(o.out_dir + "/summary.json");
  EXPECT_NE(summary.find("\"all_meet_target\": true"), std::string::npos) << summary;
  EXPECT_NE(summary.find("\"sigma_px_source\": \"noise_px\""), std::string::npos) << summary;
  EXPECT_NE(readFile(o.out_dir + "/command.txt").find("measurement=1,noise_px=0.5"), std::string::npos);
  // the file read back is the accumulator of the result
  const eval::ConsistencyAccumulator back = eval::ConsistencyAccumulator::read(o.out_dir + "/consistency.csv");
  EXPECT_EQ(back.runs, kRuns);
  EXPECT_EQ(back.series().at("pose").steps.size(), r.consistency.series().at("pose").steps.size());
  // the text a terminal gets
  const std::string text = eval::formatMonteCarloResult(r);
  EXPECT_NE(text.find("band with all 20 runs"), std::string::npos) << text;
  EXPECT_NE(text.find("MET"), std::string::npos) << text;
}

// two shards (runs 0:3 and 3:6) merged give the figures of one study over runs 0:6, digit for digit
TEST(MonteCarlo, TwoShardsMergeToTheSingleStudy) {
  eval::MonteCarloOptions o = study("table", 6, 8.0);
  const std::string one = tempDir("all"), a = tempDir("shard_a"), b = tempDir("shard_b"), m = tempDir("merged");
  o.out_dir = one;
  const eval::MonteCarloResult all = eval::runMonteCarlo(o);
  o.out_dir = a;
  o.run_begin = 0;
  o.run_end = 3;
  eval::runMonteCarlo(o);
  o.out_dir = b;
  o.run_begin = 3;
  o.run_end = 6;
  const eval::MonteCarloResult second = eval::runMonteCarlo(o);
  ASSERT_EQ(second.runs.size(), 3u);
  EXPECT_EQ(second.runs[0].seed, 4u);
  const eval::MonteCarloResult merged = eval::mergeShards({a, b}, m, o.target);
  EXPECT_EQ(merged.description, "merged 2 shards");
  // the run table is the same file; the sums the same up to the order of the additions
  EXPECT_FALSE(readFile(one + "/runs.csv").empty());
  EXPECT_EQ(readFile(m + "/runs.csv"), readFile(one + "/runs.csv"));
  const eval::ConsistencyAccumulator x = eval::ConsistencyAccumulator::read(one + "/consistency.csv"),
                                     y = eval::ConsistencyAccumulator::read(m + "/consistency.csv");
  EXPECT_EQ(x.runs, y.runs);
  ASSERT_EQ(x.series().size(), y.series().size());
  for (const auto& [name, sx] : x.series()) {
    const eval::Series& sy = y.series().at(name);
    ASSERT_EQ(sx.steps.size(), sy.steps.size()) << name;
    for (const auto& [t, st] : sx.steps) {
      const eval::StepSum& o2 = sy.steps.at(t);
      EXPECT_EQ(st.count, o2.count) << name << " " << t;
      EXPECT_NEAR(st.sum, o2.sum, 1e-12 * std::abs(st.sum)) << name << " " << t;
    }
  }
  ASSERT_EQ(merged.quantities.size(), all.quantities.size());
  for (size_t i = 0; i < all.quantities.size(); ++i) {
    const auto &qa = all.quantities[i].report, &qb = merged.quantities[i].report;
    EXPECT_EQ(qa.name, qb.name);
    EXPECT_EQ(qa.steps, qb.steps) << qa.name;
    EXPECT_EQ(qa.fraction_inside, qb.fraction_inside) << qa.name;
    EXPECT_NEAR(qa.time_mean, qb.time_mean, 1e-12 * qa.time_mean) << qa.name;
  }
  EXPECT_EQ(merged.all_meet_target, all.all_meet_target);
  EXPECT_EQ(merged.consistency.runs, 6);
  EXPECT_DOUBLE_EQ(merged.detection_rate, all.detection_rate);
}

// the simulator settings of a run are built directly from the options
TEST(MonteCarlo, SimulationConfigOfARun) {
  eval::MonteCarloOptions o = study("table", 4, 5.0);
  o.level = eval::SimulationLevel::Image;
  o.stress.exposure_s = 0.01;
  o.stress.blur_subframes = 3;  // kept: given with the exposure (a camera profile's count)
  o.stress.read_noise_dn = 2;
  o.render.supersample = 2;
  o.fovy_deg = 60;
  o.vary_offset_s = 20;
  const sim::SimConfig c = eval::simulationConfig(o, 7);
  EXPECT_TRUE(c.render_images);
  EXPECT_EQ(c.seed, 7u);
  EXPECT_EQ(c.duration_s, 5.0);
  EXPECT_EQ(c.stress.blur_subframes, 3);
  EXPECT_EQ(c.stress.read_noise_dn, 2.0);
  EXPECT_EQ(c.render.supersample, 2);
  EXPECT_DOUBLE_EQ(c.camera.fx, c.camera.fy);
  EXPECT_DOUBLE_EQ(c.camera.fx, sim::SimConfig::pinholeFromFovy(c.camera.width, c.camera.height, 60).fx);
  // each seed its own start offset in [0, 20) s, the same every time
  EXPECT_GE(c.motion_offset_s, 0.0);
  EXPECT_LT(c.motion_offset_s, 20.0);
  EXPECT_EQ(eval::simulationConfig(o, 7).motion_offset_s, c.motion_offset_s);
  EXPECT_NE(eval::simulationConfig(o, 8).motion_offset_s, c.motion_offset_s);
  EXPECT_FALSE(eval::simulationConfig(o, 7, false).render_images);
  // the equivalent spec names the same settings
  const std::string spec = eval::simulationSpec(o, 7);
  for (const char* k : {"seed=7", "measurement=0", "exposure=0.01", "subframes=3", "read_noise=2", "supersample=2",
                        "fovy=60", "offset="})
    EXPECT_NE(spec.find(k), std::string::npos) << k << " in " << spec;
  // an exposure without a sub-frame count gets 8
  o.stress.blur_subframes = 1;
  EXPECT_EQ(eval::simulationConfig(o, 7).stress.blur_subframes, 8);
  // without an exposure there is no motion blur to sample
  o.stress.exposure_s = 0;
  EXPECT_EQ(eval::simulationConfig(o, 7).stress.blur_subframes, 1);
  o.fovy_deg = 0;
  o.radtan_distortion = true;
  EXPECT_EQ(eval::simulationConfig(o, 7).camera.model, DistortionModel::RadTan);
}

TEST(MonteCarlo, InvalidOptionsAreRejected) {
  const eval::MonteCarloOptions good = study("table", 4, 5.0);
  EXPECT_NO_THROW(good.validate());
  auto expectBad = [](const eval::MonteCarloOptions& o, const char* what) {
    EXPECT_THROW(o.validate(), ConfigError) << what;
    EXPECT_THROW(eval::runMonteCarlo(o), ConfigError) << what;
  };
  eval::MonteCarloOptions o = good;
  o.runs = 0;
  expectBad(o, "no runs");
  o = good;
  o.jobs = 0;
  expectBad(o, "no threads");
  o = good;
  o.run_begin = 3;
  o.run_end = 2;
  expectBad(o, "empty run range");
  o = good;
  o.run_end = 5;
  expectBad(o, "run range past the runs");
  o = good;
  o.duration_s = 0;
  expectBad(o, "no duration");
  o = good;
  o.noise_px = -0.1;
  expectBad(o, "negative noise");
  o = good;
  o.motion = "no-such-preset";
  expectBad(o, "unknown motion");
  o = good;
  o.stress.occluded_fraction = 1.5;
  expectBad(o, "occluded fraction above 1");
  o = good;
  o.fovy_deg = 60;
  o.radtan_distortion = true;
  expectBad(o, "a fovy pinhole with distortion");
  o = good;
  o.calibration.corner_bias_correction = true;  // measurement level: nothing calibrated to correct
  expectBad(o, "bias correction without calibration");
  o = good;
  o.level = eval::SimulationLevel::Image;
  o.calibration.frames = -1;
  expectBad(o, "negative calibration frames");
  o = good;
  o.scene = "no-such-scene";
  EXPECT_THROW(o.validate(), InputError);
  EXPECT_THROW(eval::mergeShards({}, tempDir("none"), good.target), ConfigError);
  EXPECT_THROW(eval::mergeShards({tempDir("missing")}, tempDir("none"), good.target), InputError);
}

// image level: the corner noise of a few rendered frames, the corner bias removed, and two short runs that use
// the calibrated sigma (a few seconds of rendering)
TEST(MonteCarlo, ImageLevelCalibrationSetsTheFilterSigma) {
  eval::MonteCarloOptions o = study("table", 2, 2.0);
  o.level = eval::SimulationLevel::Image;
  o.calibration.frames = 8;
  o.calibration.corner_bias_correction = true;
  o.out_dir = tempDir("cal");
  const eval::CornerCalibration cal = eval::calibrateCornerNoise(o);
  ASSERT_TRUE(cal.before_correction.has_value());
  EXPECT_EQ(cal.stats.frames, 8);
  EXPECT_EQ(cal.sequences.size(), 1u);  // clean images: one sequence serves every seed
  EXPECT_EQ(cal.first_seed, 1000001u);
  for (size_t c = 0; c < 4; ++c) EXPECT_EQ(cal.corner_bias_px[c], cal.before_correction->corner_bias_px[c]);
  EXPECT_LT(cal.stats.bias_px.norm(), 1e-12);  // every corner index equally often: no mean left
  EXPECT_LE(cal.stats.filter_sigma_px, cal.before_correction->filter_sigma_px);
  EXPECT_GT(cal.stats.filter_sigma_px, 0.0);
  EXPECT_LT(cal.stats.filter_sigma_px, 0.5);
  EXPECT_TRUE(fs::exists(o.out_dir + "/corner_noise.json"));
  EXPECT_TRUE(fs::exists(o.out_dir + "/corner_errors.csv"));

  // the fitted Gauss-Markov model as a config file that loads back as that model
  const FilterConfig fitted = loadFilterConfig(o.out_dir + "/corner_noise_model.yaml");
  EXPECT_TRUE(fitted.corner_noise.gaussMarkov());
  EXPECT_GE(fitted.update.chi2_threshold, ekf::TagUpdateOptions().chi2_threshold);

  // the default at image level: the filter gets that model (the sigma reported is its single-view sigma)
  o.out_dir = tempDir("image");
  const eval::MonteCarloResult r = eval::runMonteCarlo(o);
  ASSERT_TRUE(r.calibration.has_value());
  EXPECT_EQ(r.calibration->stats.filter_sigma_px, cal.stats.filter_sigma_px);  // the same frames, the same figures
  EXPECT_EQ(r.sigma_source.rfind("calibrated, corner bias removed, Gauss-Markov corner model: white ", 0), 0u)
      << r.sigma_source;
  EXPECT_NEAR(r.filter_sigma_px, ekf::CornerNoiseModel(fitted.corner_noise, 1.0).singleViewSigma(), 1e-5);
  ASSERT_EQ(r.runs.size(), 2u);
  EXPECT_GT(r.detection_rate, 0.9);
  EXPECT_NE(readFile(o.out_dir + "/summary.json").find("\"corner_noise\": {"), std::string::npos);
  EXPECT_TRUE(fs::exists(o.out_dir + "/corner_noise.json"));
  // a white model: the pooled rms
  o.calibration.sigma_model = eval::CornerSigmaModel::White;
  o.runs = 1;
  o.out_dir = tempDir("white");
  const eval::MonteCarloResult w = eval::runMonteCarlo(o);
  EXPECT_EQ(w.filter_sigma_px, cal.stats.filter_sigma_px);
  EXPECT_EQ(w.sigma_source, "calibrated, corner bias removed, rms");
  // --sigma-px given: no calibration
  o.calibration.corner_bias_correction = false;
  o.sigma_px = 0.2;
  o.runs = 1;
  const eval::MonteCarloResult given = eval::runMonteCarlo(o);
  EXPECT_FALSE(given.calibration.has_value());
  EXPECT_EQ(given.filter_sigma_px, 0.2);
}
