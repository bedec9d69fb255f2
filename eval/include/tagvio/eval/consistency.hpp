#pragma once
/// @file consistency.hpp
/// Filter consistency over Monte Carlo runs (Bar-Shalom, Li, Kirubarajan, "Estimation with Applications to
/// Tracking and Navigation", 2001, section 5.4).
///
/// NEES of a d-dimensional error e with covariance P: e^T P^-1 e ~ chi2(d) for a consistent filter.
/// ANEES over N runs at one time step: N * ANEES ~ chi2(N d), so its two-sided 95 % band is
///   [chi2_{N d}(0.025) / N, chi2_{N d}(0.975) / N]
/// with the EXACT quantiles below (regularised incomplete gamma, no normal approximation). NIS of the tag updates
/// (8 rows each) is accumulated the same way over every update at a time step: sequential Kalman innovations
/// are white, so n updates sum to chi2(8 n).
///
/// Quantities (all relative to the reference tag, no alignment): "pose" (6), "position" (3), "orientation" (3),
/// "velocity" (3), "tag<id>" (6, that tag's T_ref_tag) and "nis" (8). Errors use evaluation.hpp's convention
/// e = T_gt [-] T_est = [p_gt - p_est; Log(R_est^T R_gt)].
///
/// Accumulators hold per-time-step sums and counts, so partial results (shards of a run range) merge exactly.
#include <cstdint>
#include <map>
#include <string>
#include <optional>
#include <vector>

#include "tagvio/eval/evaluation.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/core/sensor.hpp"

namespace tagvio::eval {

/// Regularised lower incomplete gamma P(a, x) = gamma(a, x) / Gamma(a), a > 0, x >= 0 (series for x < a + 1,
/// Lentz continued fraction otherwise; Numerical Recipes 6.2). Relative accuracy ~1e-14.
double gammaP(double a, double x);
/// Upper Q(a, x) = 1 - P(a, x), computed without cancellation.
double gammaQ(double a, double x);
/// Chi-square CDF with `dof` degrees of freedom.
double chi2Cdf(double x, double dof);
/// Chi-square quantile: x with chi2Cdf(x, dof) = p, 0 < p < 1 (Newton on the CDF, safeguarded by bisection;
/// absolute accuracy 1e-10 * max(1, x)). Throws ConfigError for p outside (0, 1) or dof <= 0.
double chi2Quantile(double p, double dof);

/// A two-sided acceptance interval of an average of chi-square samples.
struct Band {
  double lo = 0, hi = 0;
  bool contains(double v) const { return v >= lo && v <= hi; }
};
/// Band of the average of n chi2(dim) samples: [chi2_{n dim}((1-c)/2) / n, chi2_{n dim}((1+c)/2) / n].
Band averageChi2Band(long n, int dim, double confidence = 0.95);

/// Sum and count at one time step.
struct StepSum {
  double sum = 0;
  long count = 0;
  long invalid = 0;  ///< samples whose covariance was not positive definite (NaN NEES), not in sum/count
};

/// One quantity's per-time-step sums over runs.
struct Series {
  int dim = 0;
  std::map<int64_t, StepSum> steps;  ///< key: IMU-clock time [ns]
};

/// Per-time-step NEES/NIS sums of every quantity, mergeable across shards.
class ConsistencyAccumulator {
 public:
  /// Add one sample (NaN counts as invalid). Throws ConfigError if `quantity` was added with another dim.
  void add(const std::string& quantity, int dim, int64_t t_ns, double value);
  /// Add every sum of another accumulator (shards of disjoint run ranges).
  void merge(const ConsistencyAccumulator& other);
  const std::map<std::string, Series>& series() const { return series_; }
  /// Runs contributing (set by the caller) and the failed ones among them.
  long runs = 0, failed_runs = 0;

  /// CSV `quantity,dim,t_ns,sum,count,invalid` with a `# runs N failed F` line; sums at full precision.
  void write(const std::string& path) const;
  /// Read what write() wrote. Throws InputError naming file and line.
  static ConsistencyAccumulator read(const std::string& path);

 private:
  std::map<std::string, Series> series_;
};

/// The consistency verdict of one quantity.
struct QuantityReport {
  std::string name;
  int dim = 0;
  long steps = 0;                 ///< time steps evaluated (t >= t_min, count >= min_count)
  double fraction_inside = 0;     ///< of those steps, ANEES inside its exact 95 % band
  double fraction_above = 0;      ///< above the band (overconfident: covariance too small)
  double fraction_below = 0;      ///< below the band (underconfident: covariance too large)
  double time_mean = 0;           ///< mean over steps of ANEES
  double time_mean_ratio = 0;     ///< time_mean / dim
  double first_above_s = -1;      ///< time of the first step above the band [s from the first step], -1 none
  long samples = 0, invalid = 0;  ///< NEES samples summed, and NaN ones
  double mean_count = 0;          ///< mean runs (updates for nis) per step
  /// "consistent", "overconfident", "underconfident" or "mixed", by the majority of out-of-band steps and the
  /// time mean (> d: over, < d: under).
  std::string verdict;
};

/// Per-step ANEES with its band (for plots and tables).
struct AneesStep {
  int64_t t_ns = 0;
  double anees = 0;
  long count = 0;
  Band band;
};
std::vector<AneesStep> aneesSeries(const Series& s, double confidence = 0.95);

/// Summarise a series over steps with t >= t_min_ns and at least min_count samples.
QuantityReport summarise(const std::string& name, const Series& s, int64_t t_min_ns = 0, long min_count = 1,
                         double confidence = 0.95);

/// The consistency target: fraction inside >= min_fraction, and the time mean of ANEES within max_mean_deviation
/// of d, or, for a quantity with so few NEES samples in all that the time mean itself scatters by more than that,
/// inside the exact 95 % band of the average of all its samples (averageChi2Band(samples, d)). The second case
/// applies only below about 2 (1.96 / max_mean_deviation)^2 / d samples (57 for d = 6 at 15 %): in practice a tag
/// in the state at one or two time steps, whose time mean is a single average over the runs.
bool meetsTarget(const QuantityReport& r, double min_fraction, double max_mean_deviation);

/// What one run estimated at one frame.
struct RecordedStep {
  EstState est;                   ///< IMU state with pose and velocity covariance
  std::vector<TagPose> tags;      ///< estimated tags (T_ref_tag, covariance), reference excluded
  std::vector<double> nis;        ///< NIS of this frame's update attempts (re-initialisations excluded)
};

/// A whole run, recorded frame by frame.
struct RunRecord {
  std::vector<RecordedStep> steps;
  int reference_tag = -1;
  long frames = 0, gated = 0, reinitialisations = 0;
  std::string failure;            ///< non-empty if the filter failed (the steps before it are kept)
  std::optional<FilterState> last;  ///< the estimate after the last frame (once initialised)
};

/// Run the estimator over a source like runEstimator (detector on images, provided detections otherwise; no
/// files written) and record every frame's estimate, tag covariances and NIS. A RuntimeFailure of the filter
/// ends the run and is recorded in RunRecord::failure (not thrown).
RunRecord recordRun(SensorSource& source, const RunOptions& opts);

/// Add one run's NEES (against ground truth in the simulator's world frame, moved to its reference tag) and NIS
/// to an accumulator. Frames outside the ground truth's span are skipped. Throws InputError if the reference tag
/// is not in gt_tags.
void accumulateRun(const RunRecord& run, const std::vector<GtState>& gt_world, const std::vector<TagPose>& gt_tags,
                   ConsistencyAccumulator& acc);

/// A fixed-width table of reports (one line per quantity) with bands, for stdout.
std::string formatReports(const std::vector<QuantityReport>& reports);

}  // namespace tagvio::eval
