// Consistency maths: exact chi-square quantiles against tabulated values, ANEES bands, accumulation and merge.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

#include <gtest/gtest.h>

#include "tagvio/eval/consistency.hpp"
#include "tagvio/core/errors.hpp"

using namespace tagvio;
using namespace tagvio::eval;

namespace {
std::string tempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("tagvio_consistency_" + name)).string();
}
}  // namespace

// closed forms: chi2(2) cdf = 1 - exp(-x/2); chi2(1) cdf = erf(sqrt(x/2))
TEST(ChiSquare, CdfMatchesClosedForms) {
  for (double x : {1e-6, 0.01, 0.5, 1.0, 3.0, 10.0, 40.0}) {
    EXPECT_NEAR(chi2Cdf(x, 2), 1 - std::exp(-x / 2), 1e-14) << x;
    EXPECT_NEAR(chi2Cdf(x, 1), std::erf(std::sqrt(x / 2)), 1e-13) << x;
    EXPECT_NEAR(gammaP(2.5, x) + gammaQ(2.5, x), 1.0, 1e-14);
  }
  // chi2(4): 1 - exp(-x/2)(1 + x/2)
  for (double x : {0.3, 2.0, 9.0, 25.0}) EXPECT_NEAR(chi2Cdf(x, 4), 1 - std::exp(-x / 2) * (1 + x / 2), 1e-14);
}

// quantiles of dof 2 in closed form: -2 ln(1 - p); tabulated values (Abramowitz & Stegun table 26.8)
TEST(ChiSquare, QuantilesAreExact) {
  for (double p : {0.001, 0.025, 0.5, 0.975, 0.999}) EXPECT_NEAR(chi2Quantile(p, 2), -2 * std::log(1 - p), 1e-10);
  EXPECT_NEAR(chi2Quantile(0.95, 1), 3.841458820694124, 1e-9);
  EXPECT_NEAR(chi2Quantile(0.975, 8), 17.534546139484654, 1e-9);
  EXPECT_NEAR(chi2Quantile(0.025, 8), 2.179730747252653, 1e-9);
  EXPECT_NEAR(chi2Quantile(0.999, 8), 26.124481558376143, 1e-8);
  EXPECT_NEAR(chi2Quantile(0.975, 300), 349.87446882991526, 1e-7);
  // round trip at large dof (thousands of NIS rows at one step)
  for (double k : {1.0, 7.0, 150.0, 2400.0, 40000.0})
    for (double p : {0.025, 0.3, 0.975}) EXPECT_NEAR(chi2Cdf(chi2Quantile(p, k), k), p, 1e-10) << k << " " << p;
  EXPECT_THROW(chi2Quantile(0.0, 3), ConfigError);
  EXPECT_THROW(chi2Quantile(0.5, 0), ConfigError);
}

// the bands of ANCHORS.md section 7 (three decimals there; its 6.998 is 6.99749 rounded up, so a tolerance of
// one unit in the last digit), and the same bands to 1e-9 against scipy.stats.chi2.ppf (SciPy 1.10, Cephes igami)
TEST(ChiSquare, AneesBandsOfTheAnchors) {
  struct Case {
    long n;
    int d;
    double lo, hi;          // ANCHORS.md
    double lo_ref, hi_ref;  // scipy
  };
  for (const Case& c : {Case{50, 3, 2.360, 3.716, 2.359690308058058, 3.716008940075865},
                        Case{50, 6, 5.078, 6.998, 5.078246452049795, 6.997489376598305},
                        Case{20, 3, 2.024, 4.165, 2.0240874021420914, 4.16488374385866},
                        Case{20, 6, 4.579, 7.611, 4.578632095000726, 7.610570136257577},
                        Case{100, 3, 2.539, 3.499, 2.5391232260248975, 3.4987446882991526},
                        Case{1, 8, 2.18, 17.53, 2.1797307472526497, 17.534546139484647},
                        Case{50, 8, 6.93, 9.15, 6.929635307258293, 9.146109639321299}}) {
    const Band b = averageChi2Band(c.n, c.d);
    const double tol = c.n == 1 || c.d == 8 ? 0.005 : 0.001;
    EXPECT_NEAR(b.lo, c.lo, tol) << c.n << " x " << c.d;
    EXPECT_NEAR(b.hi, c.hi, tol) << c.n << " x " << c.d;
    EXPECT_NEAR(b.lo, c.lo_ref, 1e-9) << c.n << " x " << c.d;
    EXPECT_NEAR(b.hi, c.hi_ref, 1e-9) << c.n << " x " << c.d;
  }
  EXPECT_NEAR(chi2Quantile(0.3, 40000), 39851.195187585115, 1e-7);
  EXPECT_NEAR(chi2Quantile(0.025, 2400), 2266.113830823127, 1e-8);
}

// NEES of correctly-covaried Gaussian errors lands inside the band at ~95 % of steps; scaled errors do not
TEST(Consistency, AccumulatorDetectsOverAndUnderConfidence) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n01;
  ConsistencyAccumulator good, over, under;
  const int runs = 50, steps = 400;
  for (int r = 0; r < runs; ++r)
    for (int k = 0; k < steps; ++k) {
      double q = 0;
      for (int i = 0; i < 3; ++i) q += std::pow(n01(rng), 2);
      good.add("x", 3, k * 1000, q);
      over.add("x", 3, k * 1000, 1.5 * q);  // errors 22 % larger than the covariance says
      under.add("x", 3, k * 1000, 0.6 * q);
    }
  const auto g = summarise("x", good.series().at("x"));
  EXPECT_EQ(g.steps, steps);
  EXPECT_GT(g.fraction_inside, 0.90);
  EXPECT_LT(g.fraction_inside, 0.99);
  EXPECT_NEAR(g.time_mean_ratio, 1.0, 0.03);
  EXPECT_EQ(g.verdict, "consistent");
  const auto o = summarise("x", over.series().at("x"));
  EXPECT_LT(o.fraction_inside, 0.2);
  EXPECT_EQ(o.verdict, "overconfident");
  const auto u = summarise("x", under.series().at("x"));
  EXPECT_EQ(u.verdict, "underconfident");
}

// shards written, read back and merged give the sums of one accumulator over every run
TEST(Consistency, ShardsMergeExactly) {
  ConsistencyAccumulator all, a, b;
  for (int r = 0; r < 6; ++r)
    for (int k = 0; k < 5; ++k) {
      const double v = 0.1 * r + 0.37 * k + 1.0 / 3.0;
      all.add("pose", 6, 1000 + k, v);
      (r < 4 ? a : b).add("pose", 6, 1000 + k, v);
      if (k == 2) (r < 4 ? a : b).add("nis", 8, 1000 + k, std::nan(""));
    }
  a.runs = 4;
  b.runs = 2;
  b.failed_runs = 1;
  a.write(tempPath("a.csv"));
  b.write(tempPath("b.csv"));
  ConsistencyAccumulator m = ConsistencyAccumulator::read(tempPath("a.csv"));
  m.merge(ConsistencyAccumulator::read(tempPath("b.csv")));
  EXPECT_EQ(m.runs, 6);
  EXPECT_EQ(m.failed_runs, 1);
  for (int k = 0; k < 5; ++k) {
    EXPECT_EQ(m.series().at("pose").steps.at(1000 + k).count, 6);
    EXPECT_NEAR(m.series().at("pose").steps.at(1000 + k).sum, all.series().at("pose").steps.at(1000 + k).sum, 1e-12);
  }
  EXPECT_EQ(m.series().at("nis").steps.at(1002).invalid, 6);
  EXPECT_EQ(m.series().at("nis").steps.at(1002).count, 0);
  EXPECT_THROW(m.add("pose", 3, 0, 1.0), ConfigError);
  std::ofstream(tempPath("bad.csv")) << "# runs 1 failed 0\npose,6,12,abc,1,0\n";
  EXPECT_THROW(ConsistencyAccumulator::read(tempPath("bad.csv")), InputError);
}

// the time-mean rule: within 15 % of d, except for a quantity with so few samples that its time mean scatters by more
// (a tag in the state at one step in 44 runs), which is judged by the band of the average of its samples
TEST(Consistency, TimeMeanRuleFollowsTheSampleCount) {
  QuantityReport one_step;
  one_step.dim = 6;
  one_step.steps = 1;
  one_step.samples = 44;
  one_step.fraction_inside = 1.0;
  one_step.time_mean = 0.847 * 6;
  one_step.time_mean_ratio = 0.847;
  EXPECT_TRUE(meetsTarget(one_step, 0.9, 0.15));  // band of the average of 44 chi2(6): about [0.84, 1.18] d
  one_step.time_mean_ratio = 0.80;
  one_step.time_mean = 0.80 * 6;
  EXPECT_FALSE(meetsTarget(one_step, 0.9, 0.15));  // below that band
  QuantityReport long_lived = one_step;
  long_lived.steps = 580;
  long_lived.samples = 580 * 50;
  long_lived.time_mean_ratio = 0.847;
  long_lived.time_mean = 0.847 * 6;
  EXPECT_FALSE(meetsTarget(long_lived, 0.9, 0.15));  // many samples: the 15 % rule
  long_lived.time_mean_ratio = 0.9;
  long_lived.time_mean = 0.9 * 6;
  EXPECT_TRUE(meetsTarget(long_lived, 0.9, 0.15));
  long_lived.fraction_inside = 0.85;
  EXPECT_FALSE(meetsTarget(long_lived, 0.9, 0.15));
}
