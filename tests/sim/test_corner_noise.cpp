// Corner-noise calibration (corner_noise.hpp): statistics against the parameters of a synthetic process, corner
// matching by id, and a short rendered sequence.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tagvio/errors.hpp"
#include "tagvio/filter.hpp"
#include "tagvio/sim/corner_noise.hpp"
#include "tagvio/sim/simulator.hpp"

using namespace tagvio;
using namespace tagvio::sim;

namespace {

// corner errors of 10 tags x 4 corners over `frames` frames: bias + AR(1) noise with stationary sigma
std::vector<CornerErrorSample> syntheticAr1(const Vec2& bias, const Vec2& sigma, const Vec2& rho, int frames,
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
  const auto samples = syntheticAr1(bias, sigma, rho, 1000, 42);  // 40000 corners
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
  const CornerNoiseStats s = summariseCornerErrors(syntheticAr1(bias, sigma, rho, 1000, 7));
  EXPECT_NEAR(s.autocorr_time.x(), 4.0, 0.4);
  EXPECT_NEAR(s.autocorr_time.y(), 1.0, 0.1);
  const double expected = std::sqrt(0.5 * (bias.squaredNorm() + sigma.x() * sigma.x() * 4.0 + sigma.y() * sigma.y()));
  EXPECT_NEAR(s.correlated_sigma_px, expected, 0.05 * expected);
  EXPECT_GT(s.correlated_sigma_px, 1.3 * s.filter_sigma_px);
}

TEST(CornerNoise, RobustSigmaIgnoresGrossOutliersPlainDoesNot) {
  auto samples = syntheticAr1(Vec2::Zero(), Vec2(0.5, 0.5), Vec2::Zero(), 250, 7);  // 10000 corners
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

// the four corner samples of one tag in one frame: projection z, mode basis Q, error e (8 rows)
static void appendQuad(std::vector<CornerErrorSample>& samples, int frame, int tag, const ekf::Vec8& z,
                       const Eigen::Matrix<double, 8, 6>& Q, const ekf::Vec8& e) {
  Vec2 c = Vec2::Zero();
  for (int i = 0; i < 4; ++i) c += 0.25 * z.segment<2>(2 * i);
  for (int i = 0; i < 4; ++i) {
    CornerErrorSample s;
    s.frame = frame;
    s.tag_id = tag;
    s.corner = i;
    s.error_px = e.segment<2>(2 * i);
    s.projected_px = z.segment<2>(2 * i);
    s.radial = (s.projected_px - c).normalized();
    s.mode_rows = Q.middleRows<2>(2 * i);
    samples.push_back(s);
  }
}

// tag `tag` (0..2) of a row of three 0.16 m tags 0.8 m in front of the camera, turned 0.2 rad more each: its
// projected corners and mode basis
static bool tagRowView(const CameraModel& cam, int tag, ekf::Vec8* z, Eigen::Matrix<double, 8, 6>* Q) {
  const Pose T_cam_tag(Quat(Eigen::AngleAxisd(M_PI, Vec3::UnitX())) * Quat(Eigen::AngleAxisd(0.2 * tag, Vec3::UnitY())),
                       Vec3(-0.25 + 0.25 * tag, -0.02, 0.8));
  ekf::Mat8x6 Ht;
  if (!ekf::predictCorners(cam, Pose(), Pose(), T_cam_tag, 0.16, z, nullptr, &Ht)) return false;
  *Q = ekf::cornerModeBasis(*z, Ht);
  return true;
}

// The per-mode fit (corner_offset_model modes): a Gauss-Markov common shift and white noise in all 8 coordinates
// of a square tag, in the basis the filter uses. The fit returns the shift's correlated sigma and time, white
// parts equal to the white noise, no correlated part in the rotation modes, and a chi-square 99.9 % point near
// the Gaussian one.
TEST(CornerNoise, ModeFitRecoversACorrelatedShiftAndWhiteRest) {
  const CameraModel cam = SimConfig::eurocCam0Camera(false);
  const Pose T_cam_tag(Quat(Eigen::AngleAxisd(M_PI, Vec3::UnitX())) * Quat(Eigen::AngleAxisd(0.3, Vec3::UnitY())),
                       Vec3(0.05, -0.02, 0.8));
  ekf::Vec8 z;
  ekf::Mat8x6 Ht;
  ASSERT_TRUE(ekf::predictCorners(cam, Pose(), Pose(), T_cam_tag, 0.16, &z, nullptr, &Ht));
  const Eigen::Matrix<double, 8, 6> Q = ekf::cornerModeBasis(z, Ht);
  const double white = 0.05, gm = 0.03, frames_T = 6.0, phi = std::exp(-1.0 / frames_T);
  std::mt19937_64 rng(21);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<CornerErrorSample> samples;
  for (int tag = 0; tag < 4; ++tag) {
    Vec2 a(gm * n01(rng), gm * n01(rng));  // orthonormal shift coordinates (u, v)
    for (int k = 0; k < 2000; ++k) {
      for (int ax = 0; ax < 2; ++ax) a[ax] = phi * a[ax] + gm * std::sqrt(1 - phi * phi) * n01(rng);
      ekf::Vec8 e = Q.col(0) * a[0] + Q.col(1) * a[1];
      for (int i = 0; i < 8; ++i) e(i) += white * n01(rng);
      appendQuad(samples, k, tag, z, Q, e);
    }
  }
  const CornerNoiseStats s = summariseCornerErrors(samples);
  std::printf("mode fit: white %.4f %.4f %.4f, correlated %.4f %.4f %.4f px over %.2f %.2f %.2f frames, lag-1 %.3f "
              "%.3f %.3f, chi2 99.9 %% %.2f (%ld)\n",
              s.mode_white_sigma_px[0], s.mode_white_sigma_px[1], s.mode_white_sigma_px[2], s.mode_offset_sigma_px[0],
              s.mode_offset_sigma_px[1], s.mode_offset_sigma_px[2], s.mode_corr_frames[0], s.mode_corr_frames[1],
              s.mode_corr_frames[2], s.mode_lag1[0], s.mode_lag1[1], s.mode_lag1[2], s.mode_chi2_999, s.mode_quads);
  EXPECT_EQ(s.mode_quads, 8000);
  // shift/scale group: 2 of its 3 dimensions carry the shift, so the per-dimension correlated variance is 2/3 gm^2
  EXPECT_NEAR(s.mode_offset_sigma_px[0], gm * std::sqrt(2.0 / 3.0), 0.15 * gm);
  EXPECT_NEAR(s.mode_corr_frames[0], frames_T, 0.35 * frames_T);
  for (int g = 0; g < 3; ++g) EXPECT_NEAR(s.mode_white_sigma_px[g], white, 0.06 * white) << g;
  EXPECT_LT(s.mode_offset_sigma_px[1], 0.3 * gm);
  EXPECT_LT(std::abs(s.mode_lag1[1]), 0.05);
  EXPECT_GT(s.mode_lag1[0], 0.15);
  EXPECT_NEAR(s.mode_chi2_999, 26.12, 0.2 * 26.12);
  // the four tags' shifts are independent: nothing shared by the tags of a frame
  EXPECT_LT(s.mode_common_sigma_px, 0.25 * gm);
  EXPECT_GT(s.mode_common_pairs, 10000);
}

// a shift shared by the three tags of every frame (plus white noise of each): the common part is its per-dimension
// share of the shift/scale group, sqrt(2/3) of the shift's sigma
TEST(CornerNoise, CommonShiftOfTheTagsOfAFrameIsRecovered) {
  const CameraModel cam = SimConfig::eurocCam0Camera(false);
  const double shared = 0.03, white = 0.05;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<CornerErrorSample> samples;
  for (int k = 0; k < 1500; ++k) {
    const Vec2 a(shared * n01(rng), shared * n01(rng));
    for (int tag = 0; tag < 3; ++tag) {
      ekf::Vec8 z;
      Eigen::Matrix<double, 8, 6> Q;
      ASSERT_TRUE(tagRowView(cam, tag, &z, &Q));
      ekf::Vec8 e = Q.col(0) * a[0] + Q.col(1) * a[1];
      for (int i = 0; i < 8; ++i) e(i) += white * n01(rng);
      appendQuad(samples, k, tag, z, Q, e);
    }
  }
  const CornerNoiseStats s = summariseCornerErrors(samples);
  std::printf("common shift/scale sigma %.4f px over %ld tag pairs (expected %.4f)\n", s.mode_common_sigma_px,
              s.mode_common_pairs, shared * std::sqrt(2.0 / 3.0));
  EXPECT_EQ(s.mode_common_pairs, 1500 * 3);
  EXPECT_NEAR(s.mode_common_sigma_px, shared * std::sqrt(2.0 / 3.0), 0.15 * shared);
}

// The shift/scale fit per axis: a Gauss-Markov shift in v shared by the tags of a frame, an own Gauss-Markov shift
// in u per tag, white on all 8 coordinates. The per-axis fit finds the shared part in v only and each tag's own
// correlated part in u (and in v, where the tag's series holds the shared one), with their times.
TEST(CornerNoise, PerAxisSharedAndOwnOffsetsAreRecovered) {
  const CameraModel cam = SimConfig::eurocCam0Camera(false);
  const double sig = 0.03, white = 0.04, phi_v = 0.85, phi_u = 0.9;
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<CornerErrorSample> samples;
  double g = sig * n01(rng);
  std::array<double, 3> own{{sig * n01(rng), sig * n01(rng), sig * n01(rng)}};
  for (int k = 0; k < 4000; ++k) {
    g = phi_v * g + std::sqrt(1 - phi_v * phi_v) * sig * n01(rng);
    for (int tag = 0; tag < 3; ++tag) {
      own[size_t(tag)] = phi_u * own[size_t(tag)] + std::sqrt(1 - phi_u * phi_u) * sig * n01(rng);
      ekf::Vec8 z;
      Eigen::Matrix<double, 8, 6> Q;
      ASSERT_TRUE(tagRowView(cam, tag, &z, &Q));
      ekf::Vec8 e = Q.col(0) * own[size_t(tag)] + Q.col(1) * g;
      for (int i = 0; i < 8; ++i) e(i) += white * n01(rng);
      appendQuad(samples, k, tag, z, Q, e);
    }
  }
  const CornerNoiseStats s = summariseCornerErrors(samples);
  std::printf("shared u/v/scale %.4f %.4f %.4f px over %.2f %.2f %.2f frames; own %.4f %.4f %.4f px over %.2f %.2f %.2f\n",
              s.mode_common_sigmas_px[0], s.mode_common_sigmas_px[1], s.mode_common_sigmas_px[2],
              s.mode_common_frames[0], s.mode_common_frames[1], s.mode_common_frames[2], s.mode_ss_offset_sigmas_px[0],
              s.mode_ss_offset_sigmas_px[1], s.mode_ss_offset_sigmas_px[2], s.mode_ss_corr_frames[0],
              s.mode_ss_corr_frames[1], s.mode_ss_corr_frames[2]);
  EXPECT_LT(s.mode_common_sigmas_px[0], 0.25 * sig);
  EXPECT_NEAR(s.mode_common_sigmas_px[1], sig, 0.2 * sig);
  EXPECT_LT(s.mode_common_sigmas_px[2], 0.25 * sig);
  EXPECT_NEAR(s.mode_common_frames[1], -1.0 / std::log(phi_v), 0.35 / (1 - phi_v));
  EXPECT_NEAR(s.mode_ss_offset_sigmas_px[0], sig, 0.2 * sig);
  EXPECT_NEAR(s.mode_ss_corr_frames[0], -1.0 / std::log(phi_u), 0.35 / (1 - phi_u));
  EXPECT_NEAR(s.mode_ss_offset_sigmas_px[1], sig, 0.2 * sig);
  // the white scale axis: no correlated part, or one shorter than a frame (a chance positive lag-1 value of
  // white noise is fitted at the shortest time, phi 0.1)
  EXPECT_TRUE(s.mode_ss_offset_sigmas_px[2] < 0.25 * sig || s.mode_ss_corr_frames[2] < 1.0)
      << s.mode_ss_offset_sigmas_px[2] << " px over " << s.mode_ss_corr_frames[2] << " frames";
  EXPECT_NEAR(std::sqrt(s.mode_ss_var_px2[0]), std::hypot(sig, white), 0.1 * sig);
}
