#include "tagvio/eval/consistency.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>

#include <Eigen/Cholesky>

#include "tagvio/frontend/detector.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/out_file.hpp"
#include "tagvio/filter/tag_ekf.hpp"

namespace tagvio::eval {
namespace {

constexpr double kEps = 1e-16;
constexpr double kTiny = 1e-300;
constexpr int kMaxIter = 10000000;

// log of the common prefactor x^a e^-x / Gamma(a)
double logPrefactor(double a, double x) { return a * std::log(x) - x - std::lgamma(a); }

// series for P(a, x), valid (fast) for x < a + 1
double gammaPSeries(double a, double x) {
  double ap = a, del = 1.0 / a, sum = del;
  for (int n = 0; n < kMaxIter; ++n) {
    ap += 1.0;
    del *= x / ap;
    sum += del;
    if (std::abs(del) < std::abs(sum) * kEps) break;
  }
  return sum * std::exp(logPrefactor(a, x));
}

// modified Lentz continued fraction for Q(a, x), valid (fast) for x >= a + 1
double gammaQContinuedFraction(double a, double x) {
  double b = x + 1.0 - a, c = 1.0 / kTiny, d = 1.0 / b, h = d;
  for (int i = 1; i < kMaxIter; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < kTiny) d = kTiny;
    c = b + an / c;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    const double del = d * c;
    h *= del;
    if (std::abs(del - 1.0) < kEps) break;
  }
  return std::exp(logPrefactor(a, x)) * h;
}

double chi2Pdf(double x, double k) {
  if (x <= 0) return 0.0;
  return std::exp((0.5 * k - 1.0) * std::log(0.5 * x) - 0.5 * x - std::lgamma(0.5 * k)) * 0.5;
}

template <int D>
double quadForm(const Eigen::Matrix<double, D, 1>& e, const Eigen::Matrix<double, D, D>& P) {
  Eigen::LLT<Eigen::Matrix<double, D, D>> llt(P);
  if (llt.info() != Eigen::Success) return std::numeric_limits<double>::quiet_NaN();
  return e.dot(llt.solve(e));
}

}  // namespace

double gammaP(double a, double x) {
  if (!(a > 0) || !(x >= 0)) throw ConfigError("gammaP: need a > 0 and x >= 0");
  if (x == 0) return 0.0;
  if (x < a + 1.0) return gammaPSeries(a, x);
  return 1.0 - gammaQContinuedFraction(a, x);
}

double gammaQ(double a, double x) {
  if (!(a > 0) || !(x >= 0)) throw ConfigError("gammaQ: need a > 0 and x >= 0");
  if (x == 0) return 1.0;
  if (x < a + 1.0) return 1.0 - gammaPSeries(a, x);
  return gammaQContinuedFraction(a, x);
}

double chi2Cdf(double x, double dof) {
  if (x <= 0) return 0.0;
  return gammaP(0.5 * dof, 0.5 * x);
}

double chi2Quantile(double p, double dof) {
  if (!(p > 0 && p < 1)) throw ConfigError("chi2Quantile: p must be in (0, 1)");
  if (!(dof > 0)) throw ConfigError("chi2Quantile: dof must be positive");
  // bracket [lo, hi] with cdf(lo) <= p <= cdf(hi)
  double lo = 0.0, hi = std::max(1.0, dof);
  while (chi2Cdf(hi, dof) < p) {
    lo = hi;
    hi *= 2.0;
  }
  // start from the Wilson-Hilferty approximation (normal quantile by Abramowitz-Stegun 26.2.23), then
  // safeguarded Newton on the exact CDF
  const double q = p < 0.5 ? p : 1.0 - p;
  const double tq = std::sqrt(-2.0 * std::log(q));
  const double zq = tq - (2.515517 + 0.802853 * tq + 0.010328 * tq * tq) /
                             (1.0 + 1.432788 * tq + 0.189269 * tq * tq + 0.001308 * tq * tq * tq);
  const double z = p < 0.5 ? -zq : zq;
  const double h = 2.0 / (9.0 * dof);
  double x = dof * std::pow(std::max(1e-6, 1.0 - h + z * std::sqrt(h)), 3);
  if (!(x > lo && x < hi)) x = 0.5 * (lo + hi);
  for (int it = 0; it < 200; ++it) {
    const double f = chi2Cdf(x, dof) - p;
    if (f < 0) lo = x;
    else hi = x;
    const double fp = chi2Pdf(x, dof);
    double xn = fp > 0 ? x - f / fp : 0.5 * (lo + hi);
    if (!(xn > lo && xn < hi)) xn = 0.5 * (lo + hi);
    const double dx = std::abs(xn - x);
    x = xn;
    if (dx < 1e-13 * std::max(1.0, x) || hi - lo < 1e-13 * std::max(1.0, x)) break;
  }
  return x;
}

Band averageChi2Band(long n, int dim, double confidence) {
  if (n <= 0 || dim <= 0) throw ConfigError("averageChi2Band: need n > 0 and dim > 0");
  if (!(confidence > 0 && confidence < 1)) throw ConfigError("averageChi2Band: confidence must be in (0, 1)");
  const double k = static_cast<double>(n) * dim;
  Band b;
  b.lo = chi2Quantile(0.5 * (1.0 - confidence), k) / n;
  b.hi = chi2Quantile(0.5 * (1.0 + confidence), k) / n;
  return b;
}

// ---- accumulator

void ConsistencyAccumulator::add(const std::string& quantity, int dim, int64_t t_ns, double value) {
  Series& s = series_[quantity];
  if (s.dim == 0) s.dim = dim;
  if (s.dim != dim) throw ConfigError("consistency quantity '" + quantity + "' added with two dimensions");
  StepSum& st = s.steps[t_ns];
  if (std::isfinite(value)) {
    st.sum += value;
    ++st.count;
  } else {
    ++st.invalid;
  }
}

void ConsistencyAccumulator::merge(const ConsistencyAccumulator& other) {
  for (const auto& [name, os] : other.series_) {
    Series& s = series_[name];
    if (s.dim == 0) s.dim = os.dim;
    if (s.dim != os.dim) throw ConfigError("consistency quantity '" + name + "' merged with two dimensions");
    for (const auto& [t, st] : os.steps) {
      StepSum& d = s.steps[t];
      d.sum += st.sum;
      d.count += st.count;
      d.invalid += st.invalid;
    }
  }
  runs += other.runs;
  failed_runs += other.failed_runs;
}

void ConsistencyAccumulator::write(const std::string& path) const {
  OutFile out(path);
  std::FILE* f = out.f;
  std::fprintf(f, "# runs %ld failed %ld\n#quantity,dim,t_ns,sum,count,invalid\n", runs, failed_runs);
  for (const auto& [name, s] : series_)
    for (const auto& [t, st] : s.steps)
      std::fprintf(f, "%s,%d,%lld,%.17g,%ld,%ld\n", name.c_str(), s.dim, static_cast<long long>(t), st.sum, st.count,
                   st.invalid);
  out.close();
}

ConsistencyAccumulator ConsistencyAccumulator::read(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, 0, "cannot read consistency file");
  ConsistencyAccumulator acc;
  std::string line;
  long ln = 0;
  bool have_runs = false;
  while (std::getline(in, line)) {
    ++ln;
    if (line.empty()) continue;
    if (line[0] == '#') {
      long r = 0, fl = 0;
      if (std::sscanf(line.c_str(), "# runs %ld failed %ld", &r, &fl) == 2) {
        acc.runs = r;
        acc.failed_runs = fl;
        have_runs = true;
      }
      continue;
    }
    std::stringstream ss(line);
    std::string name, f_dim, f_t, f_sum, f_count, f_inv;
    if (!std::getline(ss, name, ',') || !std::getline(ss, f_dim, ',') || !std::getline(ss, f_t, ',') ||
        !std::getline(ss, f_sum, ',') || !std::getline(ss, f_count, ',') || !std::getline(ss, f_inv))
      throw InputError(path, ln, "expected 6 fields quantity,dim,t_ns,sum,count,invalid");
    try {
      size_t pos = 0;
      const int dim = std::stoi(f_dim, &pos);
      const long long t = std::stoll(f_t);
      const double sum = std::stod(f_sum);
      const long count = std::stol(f_count), inv = std::stol(f_inv);
      if (dim <= 0 || count < 0 || inv < 0 || !std::isfinite(sum)) throw std::invalid_argument("range");
      Series& s = acc.series_[name];
      if (s.dim == 0) s.dim = dim;
      if (s.dim != dim) throw InputError(path, ln, "quantity '" + name + "' with two dimensions");
      StepSum& st = s.steps[t];
      st.sum += sum;
      st.count += count;
      st.invalid += inv;
    } catch (const std::logic_error&) {
      throw InputError(path, ln, "bad number in '" + line + "'");
    }
  }
  if (!have_runs) throw InputError(path, 1, "missing '# runs N failed F' header");
  return acc;
}

// ---- reports

std::vector<AneesStep> aneesSeries(const Series& s, double confidence) {
  std::vector<AneesStep> out;
  std::map<long, Band> band_cache;
  for (const auto& [t, st] : s.steps) {
    if (st.count <= 0) continue;
    AneesStep a;
    a.t_ns = t;
    a.count = st.count;
    a.anees = st.sum / st.count;
    auto it = band_cache.find(st.count);
    if (it == band_cache.end()) it = band_cache.emplace(st.count, averageChi2Band(st.count, s.dim, confidence)).first;
    a.band = it->second;
    out.push_back(a);
  }
  return out;
}

QuantityReport summarise(const std::string& name, const Series& s, int64_t t_min_ns, long min_count,
                         double confidence) {
  QuantityReport r;
  r.name = name;
  r.dim = s.dim;
  long inside = 0, above = 0, below = 0;
  double sum = 0, cnt = 0;
  for (const auto& [t, st] : s.steps) r.invalid += st.invalid;
  for (const AneesStep& a : aneesSeries(s, confidence)) {
    if (a.t_ns < t_min_ns || a.count < min_count) continue;
    ++r.steps;
    r.samples += a.count;
    cnt += a.count;
    sum += a.anees;
    if (a.band.contains(a.anees)) {
      ++inside;
    } else if (a.anees > a.band.hi) {
      ++above;
      if (r.first_above_s < 0) r.first_above_s = a.t_ns * 1e-9;
    } else {
      ++below;
    }
  }
  if (r.steps > 0) {
    r.fraction_inside = double(inside) / r.steps;
    r.fraction_above = double(above) / r.steps;
    r.fraction_below = double(below) / r.steps;
    r.time_mean = sum / r.steps;
    r.time_mean_ratio = r.time_mean / r.dim;
    r.mean_count = cnt / r.steps;
  }
  if (r.steps == 0) r.verdict = "no data";
  else if (meetsTarget(r, 0.9, 0.15)) r.verdict = "consistent";
  else if (above > below && r.time_mean_ratio > 1) r.verdict = "overconfident";
  else if (below > above && r.time_mean_ratio < 1) r.verdict = "underconfident";
  else r.verdict = "mixed";
  return r;
}

bool meetsTarget(const QuantityReport& r, double min_fraction, double max_mean_deviation) {
  if (r.steps <= 0 || r.fraction_inside < min_fraction) return false;
  if (std::abs(r.time_mean_ratio - 1.0) <= max_mean_deviation) return true;
  // the time mean is an average of r.samples chi2(d) values at most as independent as samples: its own band
  const Band b = averageChi2Band(r.samples, r.dim);
  return b.hi - b.lo > 2.0 * max_mean_deviation * r.dim && b.contains(r.time_mean);
}

std::string formatReports(const std::vector<QuantityReport>& reports) {
  std::ostringstream os;
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-12s %3s %6s %7s %7s %7s %9s %7s %8s  %s\n", "quantity", "d", "steps", "inside",
                "above", "below", "mean", "mean/d", "runs/st", "verdict");
  os << buf;
  for (const auto& r : reports) {
    std::snprintf(buf, sizeof buf, "%-12s %3d %6ld %6.1f%% %6.1f%% %6.1f%% %9.3f %7.3f %8.1f  %s%s\n", r.name.c_str(),
                  r.dim, r.steps, 100 * r.fraction_inside, 100 * r.fraction_above, 100 * r.fraction_below, r.time_mean,
                  r.time_mean_ratio, r.mean_count, r.verdict.c_str(),
                  r.invalid ? (" (" + std::to_string(r.invalid) + " invalid)").c_str() : "");
    os << buf;
  }
  return os.str();
}

// ---- recording runs

RunRecord recordRun(SensorSource& source, const RunOptions& opts) {
  RunRecord rec;
  // the pipeline's own loop, in memory only: record every frame's estimate, covariances, tags and NIS
  RunOptions o = opts;
  o.out_dir.clear();
  o.progress = false;
  o.on_frame = [&rec](const TagEkf& ekf, int64_t) {
    ++rec.frames;
    if (!ekf.initialised()) return;
    RecordedStep step;
    for (const auto& u : ekf.lastUpdates()) {
      if (!u.accepted && !u.reinitialised) ++rec.gated;
      if (u.reinitialised) {
        ++rec.reinitialisations;
        continue;
      }
      step.nis.push_back(u.nis);
    }
    const FilterState& s = ekf.stateAtLastFrame();
    rec.last = s;
    step.est.t_ns = s.t_ns;
    step.est.T_ref_imu = s.T_ref_imu;
    step.est.v_ref = s.v_ref;
    step.est.omega_imu = s.body_rate;
    step.est.bg = s.gyro_bias;
    step.est.ba = s.accel_bias;
    step.est.P_pose = ekf.poseCovariance();
    step.est.P_vel = ekf.velocityCovariance();
    for (int id : ekf.tagIds()) {
      const auto P = ekf.tagCovariance(id);
      const auto T = ekf.tagPose(id);
      if (!P || !T) continue;
      TagPose tp;
      tp.id = id;
      tp.T = *T;
      tp.P = *P;
      step.tags.push_back(tp);
    }
    rec.steps.push_back(std::move(step));
    rec.reference_tag = ekf.referenceTagId();
  };
  try {
    rec.reference_tag = runEstimator(source, o).reference_tag;
  } catch (const RuntimeFailure& e) {
    rec.failure = e.what();
  }
  return rec;
}

void accumulateRun(const RunRecord& run, const std::vector<GtState>& gt_world, const std::vector<TagPose>& gt_tags,
                   ConsistencyAccumulator& acc) {
  if (run.steps.empty()) return;
  const TagPose* ref = nullptr;
  std::map<int, const TagPose*> gt_by_id;
  for (const auto& t : gt_tags) {
    gt_by_id[t.id] = &t;
    if (t.id == run.reference_tag) ref = &t;
  }
  if (!ref) throw InputError("reference tag " + std::to_string(run.reference_tag) + " is not in the ground truth");
  const Pose T_ref_world = ref->T.inverse();
  const std::vector<GtState> gt = toReferenceFrame(gt_world, ref->T);
  for (const RecordedStep& st : run.steps) {
    const auto g = interpolate(gt, st.est.t_ns);
    if (!g) continue;
    const int64_t t = st.est.t_ns;
    // imu state: e = T_gt [-] T_est, velocity difference
    const Vec6 e = boxminus(g->T_world_imu, st.est.T_ref_imu);
    const Vec3 ep = e.head<3>(), er = e.tail<3>(), ev = g->v_world - st.est.v_ref;
    acc.add("pose", 6, t, quadForm<6>(e, st.est.P_pose));
    acc.add("position", 3, t, quadForm<3>(ep, Mat3(st.est.P_pose.topLeftCorner<3, 3>())));
    acc.add("orientation", 3, t, quadForm<3>(er, Mat3(st.est.P_pose.bottomRightCorner<3, 3>())));
    acc.add("velocity", 3, t, quadForm<3>(ev, st.est.P_vel));
    // each estimated tag relative to the reference tag
    for (const TagPose& tp : st.tags) {
      auto it = gt_by_id.find(tp.id);
      if (it == gt_by_id.end()) continue;
      const Vec6 et = boxminus(T_ref_world * it->second->T, tp.T);
      acc.add("tag" + std::to_string(tp.id), 6, t, quadForm<6>(et, tp.P));
    }
    for (double nis : st.nis) acc.add("nis", 8, t, nis);
  }
}

}  // namespace tagvio::eval
