// Corner-noise calibration (corner_noise.hpp): statistics against the parameters of a simulated process, corner
// matching by id, and a short rendered sequence.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <Eigen/QR>
#include <gtest/gtest.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/eval/corner_noise.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/filter/filter_config.hpp"
#include "tagvio/sim/simulator.hpp"

using namespace tagvio;
using namespace tagvio::eval;
using tagvio::sim::SimConfig;
using tagvio::sim::Simulator;

namespace {

// corner errors of 10 tags x 4 corners over `frames` frames: bias + AR(1) noise with stationary sigma
std::vector<CornerErrorSample> ar1Errors(const Vec2& bias, const Vec2& sigma, const Vec2& rho, int frames,
                                            uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<CornerErrorSample> out;
  for (int tag = 0; tag < 10; ++tag)
    for (int c = 0; c < 4; ++c) {
      Vec2 x(sigma.x() * n01(rng), sigma.y() * n01(rng));
      for (int k = 0; k < frames; ++k) {
        if (k > 0)
          for (int ax = 0; ax < 2; ++ax)
            x[ax] = rho[ax] * x[ax] + sigma[ax] * std::sqrt(1 - rho[ax] * rho[ax]) * n01(rng);
        CornerErrorSample s;
        s.sequence = 0;
        s.frame = k;
        s.tag_id = tag;
        s.corner = c;
        s.error_px = bias + x;
        out.push_back(s);
      }
    }
  return out;
}

}  // namespace

TEST(CornerNoise, StatisticsRecoverSyntheticBiasSigmaAndCorrelation) {
  const Vec2 bias(0.2, -0.1), sigma(0.7, 0.4), rho(0.6, 0.0);
  const auto samples = ar1Errors(bias, sigma, rho, 1000, 42);  // 40000 corners
  const CornerNoiseStats s = summariseCornerErrors(samples);
  EXPECT_EQ(s.corners, 40000);
  EXPECT_EQ(s.lag1_pairs, 40 * 999);
  for (int ax = 0; ax < 2; ++ax) {
    // the standard error of the mean grows with (1 + rho) / (1 - rho) for AR(1): bound at ~5 of them
    EXPECT_NEAR(s.bias_px[ax], bias[ax], 0.03) << ax;
    EXPECT_NEAR(s.median_px[ax], bias[ax], 0.04) << ax;
    EXPECT_NEAR(s.sigma_px[ax], sigma[ax], 0.03 * sigma[ax]) << ax;
    EXPECT_NEAR(s.robust_sigma_px[ax], sigma[ax], 0.05 * sigma[ax]) << ax;
    EXPECT_NEAR(s.rms_px[ax], std::hypot(sigma[ax], bias[ax]), 0.03 * sigma[ax]) << ax;
    EXPECT_NEAR(s.lag1_corr[ax], rho[ax], 0.03) << ax;
  }
  const double expected_filter =
      std::sqrt(0.5 * (sigma.squaredNorm() + bias.squaredNorm()));  // pooled RMS of the process
  EXPECT_NEAR(s.filter_sigma_px, expected_filter, 0.03 * expected_filter);
}

// AR(1) with correlation rho has the integrated autocorrelation time (1 + rho) / (1 - rho): 4 for 0.6, 1 for white
TEST(CornerNoise, AutocorrelationTimeAndWhiteEquivalentSigmaOfAr1) {
  const Vec2 bias(0.05, 0.0), sigma(0.3, 0.2), rho(0.6, 0.0);
  const CornerNoiseStats s = summariseCornerErrors(ar1Errors(bias, sigma, rho, 1000, 7));
  EXPECT_NEAR(s.autocorr_time.x(), 4.0, 0.4);
  EXPECT_NEAR(s.autocorr_time.y(), 1.0, 0.1);
  const double expected = std::sqrt(0.5 * (bias.squaredNorm() + sigma.x() * sigma.x() * 4.0 + sigma.y() * sigma.y()));
  EXPECT_NEAR(s.correlated_sigma_px, expected, 0.05 * expected);
  EXPECT_GT(s.correlated_sigma_px, 1.3 * s.filter_sigma_px);
}

// the image-mode fit against a process drawn from the filter's own Gauss-Markov corner model: 6 tags over 3000
// frames, each tag's shift/scale and rotation offsets AR(1), a shift/scale offset shared by the tags of a frame,
// white noise per mode group; the fit and the model made from it recover the parameters
TEST(CornerNoise, ModeFitRecoversAGaussMarkovCornerProcess) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01(0.0, 1.0);
  // an orthonormal basis of R^8: 6 "modes" and 2 non-rigid directions
  Eigen::Matrix<double, 8, 8> M;
  for (int i = 0; i < 64; ++i) M(i) = n01(rng);
  const Eigen::Matrix<double, 8, 8> B = Eigen::HouseholderQR<Eigen::Matrix<double, 8, 8>>(M).householderQ();
  const Eigen::Matrix<double, 8, 6> Q = B.leftCols<6>();
  const Eigen::Matrix<double, 8, 2> N = B.rightCols<2>();
  const double phi = 0.8, phi_rot = 0.6, phi_g = 0.8;  // frame-to-frame
  const Vec3 own(0.03, 0.02, 0.025), shared(0.01, 0.02, 0.015);
  const double rot = 0.015, w_ss = 0.04, w_rot = 0.05, w_nr = 0.06;
  const int tags = 6, frames = 3000;
  auto ar = [&](double x, double p, double sigma) { return p * x + sigma * std::sqrt(1 - p * p) * n01(rng); };
  std::vector<Eigen::Matrix<double, 6, 1>> c(tags, Eigen::Matrix<double, 6, 1>::Zero());
  Vec3 g = Vec3::Zero();
  std::vector<CornerErrorSample> samples;
  for (int k = -50; k < frames; ++k) {
    for (int d = 0; d < 3; ++d) g(d) = ar(g(d), phi_g, shared(d));
    for (int t = 0; t < tags; ++t) {
      for (int d = 0; d < 3; ++d) c[size_t(t)](d) = ar(c[size_t(t)](d), phi, own(d));
      for (int d = 3; d < 6; ++d) c[size_t(t)](d) = ar(c[size_t(t)](d), phi_rot, rot);
      if (k < 0) continue;  // burn-in
      Eigen::Matrix<double, 6, 1> a = c[size_t(t)];
      a.head<3>() += g;
      for (int d = 0; d < 6; ++d) a(d) += (d < 3 ? w_ss : w_rot) * n01(rng);
      const Eigen::Matrix<double, 8, 1> e = Q * a + N * Vec2(w_nr * n01(rng), w_nr * n01(rng));
      for (int i = 0; i < 4; ++i) {
        CornerErrorSample smp;
        smp.frame = k;
        smp.tag_id = t;
        smp.corner = i;
        smp.error_px = e.segment<2>(2 * i);
        smp.mode_rows = Q.middleRows<2>(2 * i);
        samples.push_back(smp);
      }
    }
  }
  const CornerNoiseStats s = summariseCornerErrors(samples);
  const CornerModeFit& f = s.modes;
  EXPECT_EQ(f.views, tags * frames);
  EXPECT_EQ(f.shared_pairs, frames * tags * (tags - 1) / 2);
  const double frames_ss = -1 / std::log(phi), frames_rot = -1 / std::log(phi_rot);  // 4.5, 2.0
  for (int d = 0; d < 3; ++d) {
    EXPECT_NEAR(f.axis_offset_px(d), std::hypot(own(d), shared(d)), 0.1 * std::hypot(own(d), shared(d))) << d;
    EXPECT_NEAR(f.axis_offset_frames(d), frames_ss, 0.3 * frames_ss) << d;
    EXPECT_NEAR(f.shared_px(d), shared(d), 0.15 * shared(d)) << d;
    EXPECT_NEAR(f.shared_frames(d), frames_ss, 0.35 * frames_ss) << d;
  }
  EXPECT_NEAR(f.offset_px(1), rot, 0.15 * rot);
  EXPECT_NEAR(f.offset_frames(1), frames_rot, 0.35 * frames_rot);
  EXPECT_NEAR(f.white_px(0), w_ss, 0.1 * w_ss);
  EXPECT_NEAR(f.white_px(1), w_rot, 0.1 * w_rot);
  EXPECT_NEAR(f.white_px(2), w_nr, 0.05 * w_nr);  // no non-rigid offsets: all white
  EXPECT_LT(f.offset_px(2), 0.3 * w_nr);
  // the view chi-square is close to chi2_8 (99.9 %: 26.1): the process is Gaussian
  EXPECT_NEAR(f.chi2_999, 26.1, 4.0);

  // the filter's model at 20 Hz: each tag's own part less the shared one, per axis
  const ekf::CornerNoiseOptions m = fitCornerNoiseModel(s, 20.0);
  EXPECT_TRUE(m.gaussMarkov());
  for (int d = 0; d < 3; ++d) {
    EXPECT_NEAR(m.tag_sigma_px[size_t(d)], own(d), 0.2 * own(d)) << d;
    EXPECT_NEAR(m.tag_time_s[size_t(d)], frames_ss / 20.0, 0.3 * frames_ss / 20.0) << d;
    EXPECT_NEAR(m.shared_sigma_px[size_t(d)], shared(d), 0.15 * shared(d)) << d;
  }
  EXPECT_NEAR(m.tag_sigma_px[3], rot, 0.15 * rot);
  EXPECT_NEAR(m.white_px[2], std::hypot(f.white_px(2), f.offset_px(2)), 1e-12);
  // and the config it writes reads back as the same model
  const FilterConfig back = parseFilterConfig(cornerNoiseModelYaml(m, 30.0), "model.yaml");
  EXPECT_TRUE(back.corner_noise.gaussMarkov());
  EXPECT_DOUBLE_EQ(back.update.chi2_threshold, 30.0);
  for (size_t d = 0; d < 4; ++d) EXPECT_NEAR(back.corner_noise.tag_sigma_px[d], m.tag_sigma_px[d], 1e-5 * m.tag_sigma_px[d]);
  // without mode bases there is no model to fit
  EXPECT_THROW(fitCornerNoiseModel(summariseCornerErrors(ar1Errors(Vec2::Zero(), Vec2(0.1, 0.1), Vec2::Zero(), 10, 1)), 20.0),
               ConfigError);
}

TEST(CornerNoise, RobustSigmaIgnoresGrossOutliersPlainDoesNot) {
  auto samples = ar1Errors(Vec2::Zero(), Vec2(0.5, 0.5), Vec2::Zero(), 250, 7);  // 10000 corners
  // 2 % of the corners 40 px off (a mis-ordered or half-occluded detection)
  for (size_t i = 0; i < samples.size(); i += 50) samples[i].error_px += Vec2(40.0, -40.0);
  const CornerNoiseStats s = summariseCornerErrors(samples);
  for (int ax = 0; ax < 2; ++ax) {
    EXPECT_NEAR(s.robust_sigma_px[ax], 0.5, 0.05) << ax;
    EXPECT_GT(s.sigma_px[ax], 5.0) << ax;  // sqrt(0.02 * 40^2) = 5.66 px
  }
  EXPECT_GT(s.max_abs_px, 38.0);
}

TEST(CornerNoise, NoSamplesIsAConfigError) {
  EXPECT_THROW(summariseCornerErrors({}), ConfigError);
}

TEST(CornerNoise, MatchByIdCountsUnmatchedAndSignIsDetectedMinusProjected) {
  TagDetection p1, p2, d1, d3;
  p1.id = 1;
  p2.id = 2;
  d1.id = 1;
  d3.id = 3;
  for (int c = 0; c < 4; ++c) {
    p1.corners_px[size_t(c)] = Vec2(100 + 10 * c, 200);
    p2.corners_px[size_t(c)] = Vec2(300, 50 + c);
    d1.corners_px[size_t(c)] = p1.corners_px[size_t(c)] + Vec2(0.25 * c, -0.5);
    d3.corners_px[size_t(c)] = Vec2(5, 5);
  }
  std::vector<CornerErrorSample> out;
  long unmatched = 0;
  EXPECT_EQ(matchCorners(2, 17, {d1, d3}, {p1, p2}, out, &unmatched), 1);
  EXPECT_EQ(unmatched, 1);
  ASSERT_EQ(out.size(), 4u);
  for (int c = 0; c < 4; ++c) {
    EXPECT_EQ(out[size_t(c)].sequence, 2);
    EXPECT_EQ(out[size_t(c)].frame, 17);
    EXPECT_EQ(out[size_t(c)].tag_id, 1);
    EXPECT_EQ(out[size_t(c)].corner, c);
    EXPECT_DOUBLE_EQ(out[size_t(c)].error_px.x(), 0.25 * c);
    EXPECT_DOUBLE_EQ(out[size_t(c)].error_px.y(), -0.5);
  }
}

namespace {
SimConfig tableConfig(double read_noise_dn) {
  SimConfig c;
  c.scene_path = std::string(TAGVIO_SOURCE_DIR) + "/scenes/table.xml";
  c.motion = "handheld";
  c.duration_s = 2.0;
  c.seed = 5;
  c.stress.read_noise_dn = read_noise_dn;
  return c;
}
}  // namespace

TEST(CornerNoise, RenderedTableCornersAreSubPixelAndNoiseRaisesSigma) {
  CornerNoiseOptions opts;
  opts.max_frames = 16;
  Simulator clean_sim(tableConfig(0.0));
  const CornerNoiseRun clean = collectCornerErrors(clean_sim, 0, opts);
  EXPECT_EQ(clean.counts.frames, 16);
  EXPECT_EQ(clean.counts.frames_with_detection, 16);
  // every tag fully in view on a clean, sharp image is detected
  EXPECT_GT(clean.counts.projected_tags, 0);
  EXPECT_EQ(clean.counts.matched_tags, clean.counts.projected_tags);
  const CornerNoiseStats cs = combineCornerRuns({clean});
  EXPECT_EQ(cs.corners, 4 * clean.counts.matched_tags);
  EXPECT_LT(cs.filter_sigma_px, 1.0);
  EXPECT_LT(cs.max_abs_px, 3.0);
  EXPECT_LT(cs.bias_px.norm(), 0.5);

  Simulator noisy_sim(tableConfig(12.0));
  const CornerNoiseStats ns = combineCornerRuns({collectCornerErrors(noisy_sim, 0, opts)});
  EXPECT_GT(ns.robust_sigma_px.norm(), cs.robust_sigma_px.norm());
}

// The far row of the `aprilgrid` board seen in an orbit (4.5-6.5 s of the 20 s scene-matrix cell, optics blur
// 0.4 px): where blur merges a grid square with a small tag's corner, AprilTag's quad takes in part of the square.
// Without the corner checks dozens of corners land over 1 px from the truth; with them (the two-cell border,
// and each corner against its edges' lines) a handful at most, and most detections are kept.
TEST(CornerNoise, AprilGridCornerChecksKeepMergedGridSquaresOut) {
  SimConfig c;
  c.scene_path = std::string(TAGVIO_SOURCE_DIR) + "/scenes/aprilgrid.xml";
  c.motion = "orbit";
  c.motion_offset_s = 4.5;
  c.duration_s = 2.0;
  c.seed = 1;
  c.render.optics_blur_px = 0.4;
  auto farOff = [&](double max_edge_offset_px, long& corners) {
    CornerNoiseOptions opts;
    opts.max_frames = 0;
    opts.detector.family = "aprilgrid";
    opts.detector.max_edge_offset_px = max_edge_offset_px;
    Simulator sim(c);
    const CornerNoiseRun run = collectCornerErrors(sim, 0, opts);
    corners = static_cast<long>(run.samples.size());
    return std::count_if(run.samples.begin(), run.samples.end(),
                         [](const CornerErrorSample& s) { return s.error_px.norm() > 1.0; });
  };
  long n_checked = 0, n_plain = 0;
  const long off_checked = farOff(DetectorConfig{}.max_edge_offset_px, n_checked);
  const long off_plain = farOff(0.0, n_plain);
  std::printf("[ corner noise ] aprilgrid orbit 4.5-6.5 s: corners over 1 px from the truth %ld of %ld with the "
              "checks, %ld of %ld without\n", off_checked, n_checked, off_plain, n_plain);
  EXPECT_GT(off_plain, 40);  // measured 54 of 2468
  EXPECT_LE(off_checked, 5);  // measured 0 of 2340
  EXPECT_GT(n_checked, 0.9 * n_plain);
}

TEST(CornerNoise, MeasurementLevelSimulatorIsRejected) {
  SimConfig c = tableConfig(0.0);
  c.render_images = false;
  Simulator sim(c);
  EXPECT_THROW(collectCornerErrors(sim, 0, {}), ConfigError);
}

TEST(CornerNoise, SeedDependentAndSharedPartsSeparate) {
  // two sequences: a shared per-(frame, corner) error of sigma 0.3 plus independent noise of sigma 0.4 each
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<CornerErrorSample> samples;
  for (int k = 0; k < 2000; ++k)
    for (int c = 0; c < 4; ++c) {
      const Vec2 shared(0.3 * n01(rng), 0.3 * n01(rng));
      for (int seq = 0; seq < 2; ++seq) {
        CornerErrorSample s;
        s.sequence = seq;
        s.frame = k;
        s.tag_id = 3;
        s.corner = c;
        s.error_px = shared + Vec2(0.4 * n01(rng), 0.4 * n01(rng));
        samples.push_back(s);
      }
    }
  const CornerNoiseStats s = summariseCornerErrors(samples);
  EXPECT_EQ(s.seed_pairs, 8000);
  for (int ax = 0; ax < 2; ++ax) {
    EXPECT_NEAR(s.random_sigma_px[ax], 0.4, 0.02) << ax;
    EXPECT_NEAR(s.shared_rms_px[ax], 0.3, 0.03) << ax;
    EXPECT_NEAR(s.rms_px[ax], 0.5, 0.02) << ax;
  }
  // a single sequence has no seed pairs
  samples.erase(std::remove_if(samples.begin(), samples.end(), [](const CornerErrorSample& c) { return c.sequence == 1; }),
                samples.end());
  const CornerNoiseStats one = summariseCornerErrors(samples);
  EXPECT_EQ(one.seed_pairs, 0);
  EXPECT_TRUE(std::isnan(one.random_sigma_px.x()));
}

// a constant error per corner index (the renderer's corner bias) is measured per index and removed exactly
TEST(CornerNoise, PerCornerBiasIsMeasuredAndRemoved) {
  const std::array<Vec2, 4> offset{{Vec2(0.05, 0.03), Vec2(-0.02, 0.03), Vec2(0.04, -0.01), Vec2(0.0, -0.06)}};
  auto samples = ar1Errors(Vec2::Zero(), Vec2(0.1, 0.1), Vec2::Zero(), 500, 3);  // 20000 corners
  for (auto& c : samples) c.error_px += offset[size_t(c.corner)];
  CornerNoiseRun run;
  run.samples = samples;
  std::vector<CornerNoiseRun> runs{run};
  const CornerNoiseStats s = combineCornerRuns(runs);
  for (size_t c = 0; c < 4; ++c) EXPECT_LT((s.corner_bias_px[c] - offset[c]).norm(), 0.01) << c;
  removeCornerBias(runs, s.corner_bias_px);
  const CornerNoiseStats r = combineCornerRuns(runs);
  for (size_t c = 0; c < 4; ++c) EXPECT_LT(r.corner_bias_px[c].norm(), 1e-12) << c;
  EXPECT_LT(r.bias_px.norm(), 1e-12);
  EXPECT_LT(r.filter_sigma_px, s.filter_sigma_px);
  EXPECT_NEAR(r.filter_sigma_px, 0.1, 0.005);
  // the JSON carries the per-corner bias and writes NaN as null
  const std::string js = cornerNoiseJson(r);
  EXPECT_NE(js.find("\"corner_bias_px\": [["), std::string::npos) << js;
  EXPECT_NE(js.find("\"random_sigma_px\": [null, null]"), std::string::npos) << js;
}
