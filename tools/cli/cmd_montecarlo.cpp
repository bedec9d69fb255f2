// tagvio montecarlo: seeded simulation runs in parallel, NEES/NIS per time step, ANEES with exact chi-square bands.
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include "commands.hpp"
#include "run_common.hpp"
#include "tagvio/consistency.hpp"
#include "tagvio/detector.hpp"
#include "tagvio/errors.hpp"
#include "tagvio/progress.hpp"
#include "tagvio/sim/corner_noise.hpp"
#include "tagvio/sim/simulator.hpp"

namespace tagvio::cli {
namespace {
namespace fs = std::filesystem;

struct McArgs {
  std::string scene = "table";
  std::string motion = "handheld";
  int runs = 50;
  int jobs = 2;
  double duration_s = 30;
  uint64_t seed = 1;
  std::string mode = "measurement";
  double noise_px = 0.5;
  double sigma_px = -1;  // filter corner sigma; < 0: noise_px (measurement) or the config's
  double exposure_s = 0, occluded = 0, dropped = 0, read_noise = 0, shot_gain = 0;
  int supersample = 1;
  double optics_blur_px = 0, fovy_deg = 0;
  bool common_offset = false;
  bool synthetic_modes = false;     // measurement mode: corner errors drawn from the filter's own corner-mode model
  bool common_offset_axes = false;  // the shift/scale group per axis (u, v, scale), own and shared, each with its time
  int subframes = 1;
  double vary_offset_s = 0;  // run i starts U[0, vary_offset_s) into the motion (seeded by its seed)
  std::string noise_model = "white";  // calibrated filter sigma: rms (white) or white-equivalent of correlated
  std::string distortion = "none";
  std::string config;
  std::string run_range;
  double skip_s = 0;
  double min_fraction = 0.9, max_mean_dev = 0.15;
  bool anees_only = false;  // the verdict over the ANEES quantities only (NIS reported, not judged)
  std::string out;
  bool no_plot = false;
  bool write_runs = false;
  // corner-noise calibration (image mode): sequences x frames rendered before the runs, seeds calib_seed + j
  long calib_frames = 200;
  int calib_sequences = 0;  // 0: --jobs
  uint64_t calib_seed = 1000001;
  std::string calib_out;    // calibrate-noise: optional CSV of every corner error
  std::string bias_correction = "none";  // none | corner: subtract the calibrated mean error of each corner index
  // merge
  std::vector<std::string> merge_dirs;
};

// "table" -> scenes/table.xml when the argument is not a file
std::string resolveScene(const std::string& s) {
  if (fs::exists(s)) return s;
  const std::string p = "scenes/" + s + ".xml";
  if (fs::exists(p)) return p;
  throw InputError(s, 0, "scene not found (neither a file nor scenes/<name>.xml from the current folder)");
}

// start of run `seed` into the motion [s]: U[0, vary_offset_s) from its own stream of the seed (0 when not varied)
double motionOffset(const McArgs& a, uint64_t seed) {
  if (!(a.vary_offset_s > 0)) return 0.0;
  std::mt19937_64 rng(sim::streamSeed(seed, sim::SeedStream::MotionOffset));
  return std::uniform_real_distribution<double>(0.0, a.vary_offset_s)(rng);
}

std::string simSpec(const McArgs& a, uint64_t seed) {
  std::ostringstream s;
  s.precision(17);
  s << "sim:scene=" << resolveScene(a.scene) << ",motion=" << a.motion << ",duration=" << a.duration_s
    << ",seed=" << seed << ",measurement=" << (a.mode == "measurement" ? 1 : 0) << ",noise_px=" << a.noise_px;
  if (const double off = motionOffset(a, seed); off > 0) s << ",offset=" << off;
  if (a.exposure_s > 0) s << ",exposure=" << a.exposure_s << ",subframes=" << std::max(a.subframes, 8);
  if (a.occluded > 0) s << ",occluded=" << a.occluded;
  if (a.dropped > 0) s << ",dropped=" << a.dropped;
  if (a.read_noise > 0) s << ",read_noise=" << a.read_noise;
  if (a.shot_gain > 0) s << ",shot_gain=" << a.shot_gain;
  if (a.supersample > 1) s << ",supersample=" << a.supersample;
  if (a.optics_blur_px > 0) s << ",optics_blur=" << a.optics_blur_px;
  if (a.fovy_deg > 0) s << ",fovy=" << a.fovy_deg;
  if (a.distortion != "none") s << ",distortion=" << a.distortion;
  return s.str();
}

struct RunSummary {
  int index = 0;
  uint64_t seed = 0;
  long steps = 0, frames = 0, gated = 0, reinit = 0;
  long frames_delivered = 0, frames_detected = 0;  // delivered frames, and those with >= 1 detection
  int reference_tag = -1;
  double ate_pos = 0, ate_rot_deg = 0;
  std::string failure;
};

// locate tools/<name> from the current folder or next to the executable (build-*/tools/cli/tagvio)
std::string findScript(const std::string& name) {
  std::vector<fs::path> cands = {fs::path("tools") / name};
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec)
    for (fs::path d = exe.parent_path(); !d.empty() && d != d.root_path(); d = d.parent_path())
      cands.push_back(d / "tools" / name);
  for (const auto& c : cands)
    if (fs::exists(c)) return c.string();
  return {};
}

// Debian's python (with matplotlib and numpy), not whatever python3 is first on PATH
int runPlot(const std::string& script, const std::vector<std::string>& args) {
  const std::string s = findScript(script);
  if (s.empty()) {
    std::cerr << "tagvio: plot script tools/" << script << " not found; skipping plots\n";
    return -1;
  }
  // each argument single-quoted for the shell, its own single quotes as '\''
  auto quoted = [](const std::string& a) {
    std::string q = "'";
    for (char ch : a) q += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
    return q + "'";
  };
  std::string cmd = "/usr/bin/python3 " + quoted(s);
  for (const auto& a : args) cmd += " " + quoted(a);
  const int rc = std::system(cmd.c_str());
  if (rc != 0) std::cerr << "tagvio: plotting failed (" << cmd << ")\n";
  return rc;
}

std::string jsonNum(double v) {
  if (!std::isfinite(v)) return "null";
  char b[64];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}

// a source that runs the detector itself (what recordRun would do) so the frames with detections can be counted
class DetectingSource : public SensorSource {
 public:
  DetectingSource(SensorSource& inner, const DetectorConfig& cfg, const std::array<Vec2, 4>& bias)
      : inner_(inner), cfg_(cfg), bias_(bias) {}
  const Calibration& calibration() const override { return inner_.calibration(); }
  std::string describe() const override { return inner_.describe(); }
  long sizeHint() const override { return inner_.sizeHint(); }
  std::optional<SensorEvent> next() override {
    auto ev = inner_.next();
    if (!ev) return ev;
    if (auto* f = std::get_if<CameraFrame>(&*ev)) {
      if (!f->detections && !f->image.empty()) {
        if (!detector_) detector_ = std::make_unique<TagDetector>(cfg_);
        f->detections = detector_->detect(f->image);
        f->image = cv::Mat();
        for (auto& d : *f->detections)
          for (size_t c = 0; c < 4; ++c) d.corners_px[c] -= bias_[c];
      }
      ++frames;
      if (f->detections && !f->detections->empty()) ++detected;
    }
    return ev;
  }
  long frames = 0, detected = 0;  ///< delivered frames, frames with >= 1 detection

 private:
  SensorSource& inner_;
  DetectorConfig cfg_;
  std::array<Vec2, 4> bias_;  // subtracted from corner i of every image detection [px]
  std::unique_ptr<TagDetector> detector_;
};

// the simulator config of the study's settings (image mode) for a calibration sequence
sim::SimConfig calibrationConfig(const McArgs& a, uint64_t seed) {
  McArgs c = a;
  c.mode = "image";
  sim::SimConfig cfg = parseSimSpec(simSpec(c, seed));
  if (a.calib_frames > 0) cfg.duration_s = std::max(cfg.duration_s, (double(a.calib_frames) + 1) / cfg.camera_rate_hz);
  return cfg;
}

// render + detect calib_sequences sequences in parallel, corner errors against the analytic projection
std::pair<sim::CornerNoiseStats, std::vector<sim::CornerNoiseRun>> calibrateNoise(const McArgs& a,
                                                                                   const DetectorConfig& det) {
  // without random image stress every seed renders the same images (the motion is deterministic): one sequence
  // sequences differ with random image stress, or when every seed starts elsewhere in the motion
  const bool random_images =
      a.read_noise > 0 || a.shot_gain > 0 || a.occluded > 0 || a.dropped > 0 || a.vary_offset_s > 0;
  const int nseq = a.calib_sequences > 0 ? a.calib_sequences : (random_images ? a.jobs : 1);
  std::vector<sim::CornerNoiseRun> runs(static_cast<size_t>(nseq));
  std::vector<long> done(static_cast<size_t>(nseq), 0);
  sim::CornerNoiseOptions opts;
  opts.max_frames = a.calib_frames;
  opts.detector = det;
  const long per_seq = a.calib_frames > 0 ? a.calib_frames
                                          : std::lround(a.duration_s * calibrationConfig(a, a.calib_seed).camera_rate_hz);
  ProgressBar bar(per_seq * nseq, "calibrate-noise");
  std::mutex mu;
  std::atomic<int> next{0};
  std::exception_ptr error;
  auto worker = [&] {
    for (int j = next++; j < nseq; j = next++) {
      try {
        sim::Simulator simulator(calibrationConfig(a, a.calib_seed + static_cast<uint64_t>(j)));
        runs[size_t(j)] = sim::collectCornerErrors(simulator, j, opts, [&](long k) {
          std::lock_guard<std::mutex> lk(mu);
          done[size_t(j)] = k;
          long tot = 0;
          for (long d : done) tot += d;
          bar.update(tot);
        });
      } catch (...) {
        std::lock_guard<std::mutex> lk(mu);
        if (!error) error = std::current_exception();
        next = nseq;
        return;
      }
    }
  };
  std::vector<std::thread> threads;
  for (int j = 0; j < std::min(a.jobs, nseq); ++j) threads.emplace_back(worker);
  for (auto& t : threads) t.join();
  bar.finish();
  if (error) std::rethrow_exception(error);
  return {sim::combineCornerRuns(runs), std::move(runs)};
}

std::string cornerNoiseJson(const sim::CornerNoiseStats& s) {
  auto v2 = [](const Vec2& v) { return "[" + jsonNum(v.x()) + ", " + jsonNum(v.y()) + "]"; };
  auto v3 = [](const Eigen::Vector3d& v) { return "[" + jsonNum(v.x()) + ", " + jsonNum(v.y()) + ", " + jsonNum(v.z()) + "]"; };
  std::ostringstream js;
  js << "{\"frames\": " << s.frames << ", \"frames_with_detection\": " << s.frames_with_detection
     << ", \"detection_rate\": " << jsonNum(s.detectionRate()) << ", \"projected_tags\": " << s.projected_tags
     << ", \"matched_tags\": " << s.matched_tags << ", \"unmatched_detections\": " << s.unmatched_detections
     << ", \"corners\": " << s.corners << ", \"bias_px\": " << v2(s.bias_px) << ", \"sigma_px\": " << v2(s.sigma_px)
     << ", \"rms_px\": " << v2(s.rms_px) << ", \"median_px\": " << v2(s.median_px)
     << ", \"robust_sigma_px\": " << v2(s.robust_sigma_px) << ", \"max_abs_px\": " << jsonNum(s.max_abs_px)
     << ", \"lag1_corr\": " << v2(s.lag1_corr) << ", \"lag1_pairs\": " << s.lag1_pairs
     << ", \"within_tag_corr\": " << v2(s.within_tag_corr) << ", \"radial_bias_px\": " << jsonNum(s.radial_bias_px)
     << ", \"radial_sigma_px\": " << jsonNum(s.radial_sigma_px) << ", \"random_sigma_px\": " << v2(s.random_sigma_px)
     << ", \"shared_rms_px\": " << v2(s.shared_rms_px) << ", \"seed_pairs\": " << s.seed_pairs
     << ", \"filter_sigma_px\": " << jsonNum(s.filter_sigma_px) << ", \"autocorr_time\": " << v2(s.autocorr_time)
     << ", \"correlated_sigma_px\": " << jsonNum(s.correlated_sigma_px) << ", \"gm_fraction\": " << jsonNum(s.gm_fraction)
     << ", \"gm_corr_frames\": " << jsonNum(s.gm_corr_frames) << ", \"gm_white_sigma_px\": " << jsonNum(s.gm_white_sigma_px)
     << ", \"gm_offset_sigma_px\": " << jsonNum(s.gm_offset_sigma_px)
     << ", \"modes\": {\"groups\": [\"shift_scale\", \"rotation\", \"non_rigid\"], \"white_sigma_px\": "
     << v3(s.mode_white_sigma_px) << ", \"offset_sigma_px\": " << v3(s.mode_offset_sigma_px) << ", \"corr_frames\": "
     << v3(s.mode_corr_frames) << ", \"lag1_corr\": " << v3(s.mode_lag1) << ", \"chi2_999\": "
     << jsonNum(s.mode_chi2_999) << ", \"quads\": " << s.mode_quads
     << ", \"common_sigma_px\": " << jsonNum(s.mode_common_sigma_px) << ", \"common_pairs\": " << s.mode_common_pairs
     << ", \"common_sigmas_px\": " << v3(s.mode_common_sigmas_px) << ", \"common_frames\": " << v3(s.mode_common_frames)
     << ", \"shift_scale_var_px2\": " << v3(s.mode_ss_var_px2) << ", \"shift_scale_offset_sigmas_px\": "
     << v3(s.mode_ss_offset_sigmas_px) << ", \"shift_scale_corr_frames\": " << v3(s.mode_ss_corr_frames)
     << "}}";
  return js.str();
}

void printCornerNoise(const sim::CornerNoiseStats& s, std::ostream& os) {
  char b[1024];
  std::snprintf(b, sizeof b,
                "corner noise (detected - projected ground truth), %ld frames, %ld with a detection (%.1f %%), "
                "%ld of %ld projected tags detected, %ld other detections, %ld corners\n"
                "  axis    bias     sigma    rms      median   robust(MAD) lag-1 corr\n"
                "  u     %+8.4f %8.4f %8.4f %+8.4f %8.4f    %+6.3f\n"
                "  v     %+8.4f %8.4f %8.4f %+8.4f %8.4f    %+6.3f   (%ld pairs)\n"
                "  corner-to-corner correlation within a tag: u %+.3f, v %+.3f; radial error (outward +) mean %+.4f, "
                "sigma %.4f px\n"
                "  max |error| %.3f px; filter sigma_px = sqrt((rms_u^2 + rms_v^2)/2) = %.4f px\n",
                s.frames, s.frames_with_detection, 100 * s.detectionRate(), s.matched_tags, s.projected_tags,
                s.unmatched_detections, s.corners, s.bias_px.x(), s.sigma_px.x(), s.rms_px.x(), s.median_px.x(),
                s.robust_sigma_px.x(), s.lag1_corr.x(), s.bias_px.y(), s.sigma_px.y(), s.rms_px.y(), s.median_px.y(),
                s.robust_sigma_px.y(), s.lag1_corr.y(), s.lag1_pairs, s.within_tag_corr.x(), s.within_tag_corr.y(),
                s.radial_bias_px, s.radial_sigma_px, s.max_abs_px, s.filter_sigma_px);
  os << b;
  std::snprintf(b, sizeof b,
                "  autocorrelation time (frames) u %.2f v %.2f; white-equivalent sigma for a filter using every frame "
                "sqrt(bias^2 + sigma^2 tau) = %.4f px\n"
                "  Gauss-Markov fit rho_k = f phi^k: f %.3f, correlation time %.2f frames -> white %.4f px + "
                "correlated %.4f px\n",
                s.autocorr_time.x(), s.autocorr_time.y(), s.correlated_sigma_px, s.gm_fraction, s.gm_corr_frames,
                s.gm_white_sigma_px, s.gm_offset_sigma_px);
  os << b;
  std::snprintf(b, sizeof b,
                "  tag image modes (orthonormal, per dimension): shift/scale, rotation, non-rigid: lag-1 corr %+.3f "
                "%+.3f %+.3f; Gauss-Markov fit: white %.4f %.4f %.4f px + correlated %.4f %.4f %.4f px over %.2f %.2f "
                "%.2f frames; 8-row chi-square 99.9 %% point %.2f (%ld tags; Gaussian 26.12)\n",
                s.mode_lag1[0], s.mode_lag1[1], s.mode_lag1[2], s.mode_white_sigma_px[0], s.mode_white_sigma_px[1],
                s.mode_white_sigma_px[2], s.mode_offset_sigma_px[0], s.mode_offset_sigma_px[1],
                s.mode_offset_sigma_px[2], s.mode_corr_frames[0], s.mode_corr_frames[1], s.mode_corr_frames[2],
                s.mode_chi2_999, s.mode_quads);
  os << b;
  if (s.mode_common_pairs > 0) {
    std::snprintf(b, sizeof b,
                  "  shift/scale per axis u / v / scale: sd %.4f / %.4f / %.4f px, Gauss-Markov %.4f / %.4f / %.4f px "
                  "over %.2f / %.2f / %.2f frames; shared by the tags of a frame (%ld pairs): %.4f px pooled, per axis "
                  "%.4f / %.4f / %.4f px over %.2f / %.2f / %.2f frames\n",
                  std::sqrt(s.mode_ss_var_px2[0]), std::sqrt(s.mode_ss_var_px2[1]), std::sqrt(s.mode_ss_var_px2[2]),
                  s.mode_ss_offset_sigmas_px[0], s.mode_ss_offset_sigmas_px[1], s.mode_ss_offset_sigmas_px[2],
                  s.mode_ss_corr_frames[0], s.mode_ss_corr_frames[1], s.mode_ss_corr_frames[2], s.mode_common_pairs,
                  s.mode_common_sigma_px, s.mode_common_sigmas_px[0], s.mode_common_sigmas_px[1],
                  s.mode_common_sigmas_px[2], s.mode_common_frames[0], s.mode_common_frames[1], s.mode_common_frames[2]);
    os << b;
  }
  if (s.seed_pairs >= 2) {
    std::snprintf(b, sizeof b,
                  "  across seeds (%ld corner pairs): seed-dependent sigma u %.4f v %.4f px, shared by every seed "
                  "(rms) u %.4f v %.4f px\n",
                  s.seed_pairs, s.random_sigma_px.x(), s.random_sigma_px.y(), s.shared_rms_px.x(), s.shared_rms_px.y());
    os << b;
  } else {
    os << "  one image realisation only (noise-free images of one motion segment are identical for every seed): "
          "without --vary-offset every Monte Carlo run sees these same corner errors\n";
  }
}

// reports, ANEES table, summary and plot of an accumulator
int writeReport(const eval::ConsistencyAccumulator& acc, const std::string& out, double skip_s, double min_fraction,
                double max_mean_dev, bool anees_only, bool plot, const std::string& description, const std::string& extra_json = {}) {
  std::vector<eval::QuantityReport> reps;
  const int64_t t_min = static_cast<int64_t>(std::llround(skip_s * 1e9));
  // fixed order: imu quantities, tags, nis
  std::vector<std::string> order = {"pose", "position", "orientation", "velocity"};
  for (const auto& [name, s] : acc.series())
    if (name.rfind("tag", 0) == 0) order.push_back(name);
  order.push_back("nis");
  for (const auto& name : order) {
    auto it = acc.series().find(name);
    if (it != acc.series().end()) reps.push_back(eval::summarise(name, it->second, t_min));
  }
  // per-step anees with bands
  {
    std::ofstream f(out + "/anees.csv");
    if (!f) throw InputError(out + "/anees.csv", 0, "cannot open for writing");
    f << "#quantity,dim,t_s,anees,count,band_lo,band_hi\n";
    char buf[256];
    for (const auto& name : order) {
      auto it = acc.series().find(name);
      if (it == acc.series().end()) continue;
      for (const auto& a : eval::aneesSeries(it->second)) {
        std::snprintf(buf, sizeof buf, "%s,%d,%.6f,%.9g,%ld,%.9g,%.9g\n", name.c_str(), it->second.dim, a.t_ns * 1e-9,
                      a.anees, a.count, a.band.lo, a.band.hi);
        f << buf;
      }
    }
  }
  // verdicts against the issue-4 target
  // no quantity at all (no run ever started up) is not a met target
  bool all_ok = !reps.empty();
  std::ostringstream js;
  js << "{\n  \"description\": \"" << description << "\",\n  \"runs\": " << acc.runs << ",\n  \"failed_runs\": "
     << acc.failed_runs << ",\n" << extra_json << "  \"skip_s\": " << skip_s << ",\n  \"target\": {\"min_fraction_inside\": " << min_fraction
     << ", \"max_time_mean_deviation\": " << max_mean_dev << "},\n  \"quantities\": [\n";
  for (size_t i = 0; i < reps.size(); ++i) {
    const auto& r = reps[i];
    const bool judged = !(anees_only && r.name == "nis");
    const bool ok = eval::meetsTarget(r, min_fraction, max_mean_dev);
    all_ok = all_ok && (ok || !judged);
    const eval::Band full = acc.runs > 0 && r.name != "nis" ? eval::averageChi2Band(acc.runs, r.dim) : eval::Band{};
    js << "    {\"name\": \"" << r.name << "\", \"dim\": " << r.dim << ", \"steps\": " << r.steps
       << ", \"fraction_inside\": " << jsonNum(r.fraction_inside) << ", \"fraction_above\": " << jsonNum(r.fraction_above)
       << ", \"fraction_below\": " << jsonNum(r.fraction_below) << ", \"time_mean\": " << jsonNum(r.time_mean)
       << ", \"time_mean_ratio\": " << jsonNum(r.time_mean_ratio) << ", \"first_above_s\": " << jsonNum(r.first_above_s)
       << ", \"mean_count\": " << jsonNum(r.mean_count) << ", \"invalid\": " << r.invalid
       << ", \"band_all_runs\": [" << jsonNum(full.lo) << ", " << jsonNum(full.hi) << "], \"verdict\": \"" << r.verdict
       << "\", \"meets_target\": " << (ok ? "true" : "false") << ", \"judged\": " << (judged ? "true" : "false") << "}" << (i + 1 < reps.size() ? "," : "") << "\n";
  }
  js << "  ],\n  \"anees_only\": " << (anees_only ? "true" : "false") << ",\n  \"all_meet_target\": " << (all_ok ? "true" : "false") << "\n}\n";
  std::ofstream(out + "/summary.json") << js.str();

  std::cout << description << "\n" << acc.runs << " runs (" << acc.failed_runs << " failed), steps from t >= " << skip_s
            << " s; band per step from that step's own count (exact chi-square 95 %)\n";
  if (acc.runs > 0)
    std::cout << "band with all " << acc.runs << " runs: d=3 [" << eval::averageChi2Band(acc.runs, 3).lo << ", "
              << eval::averageChi2Band(acc.runs, 3).hi << "], d=6 [" << eval::averageChi2Band(acc.runs, 6).lo << ", "
              << eval::averageChi2Band(acc.runs, 6).hi << "]\n";
  std::cout << eval::formatReports(reps);
  std::cout << "target (inside >= " << 100 * min_fraction << " % of steps, |mean/d - 1| <= " << 100 * max_mean_dev
            << " %" << (anees_only ? ", ANEES only: NIS not judged" : "") << "): " << (all_ok ? "MET" : "NOT MET") << "\n";
  if (plot) runPlot("plot_montecarlo.py", {out + "/anees.csv", out + "/anees.png", description});
  return all_ok ? 0 : 1;
}

std::pair<int, int> parseRange(const std::string& s, int runs) {
  if (s.empty()) return {0, runs};
  const auto c = s.find(':');
  if (c == std::string::npos) throw ConfigError("--run-range: expected a:b, got '" + s + "'");
  int a = 0, b = 0;
  try {
    a = std::stoi(s.substr(0, c));
    b = std::stoi(s.substr(c + 1));
  } catch (const std::logic_error&) {
    throw ConfigError("--run-range: expected integers a:b, got '" + s + "'");
  }
  if (a < 0 || b <= a || b > runs) throw ConfigError("--run-range: need 0 <= a < b <= --runs");
  return {a, b};
}

int runMonteCarlo(const McArgs& a) {
  if (a.mode != "measurement" && a.mode != "image") throw ConfigError("--mode must be measurement or image");
  if (a.runs <= 0 || a.jobs <= 0) throw ConfigError("--runs and --jobs must be positive");
  if (a.out.empty()) throw ConfigError("--out is required");
  const auto [r0, r1] = parseRange(a.run_range, a.runs);
  fs::create_directories(a.out);

  RunOptions base;
  if (!a.config.empty()) loadRunConfig(a.config, base);
  base.progress = false;
  (void)parseSimSpec(simSpec(a, a.seed));  // validate before starting threads
  // the filter's corner sigma: given, the noise added (measurement), calibrated from rendered frames, or the config's
  std::string sigma_source = "config";
  std::string calib_json;
  std::array<Vec2, 4> bias{Vec2::Zero(), Vec2::Zero(), Vec2::Zero(), Vec2::Zero()};
  if (a.bias_correction != "none" && a.bias_correction != "corner")
    throw ConfigError("--bias-correction must be none or corner");
  if (a.synthetic_modes && a.mode != "measurement") throw ConfigError("--synthetic-modes needs --mode measurement");
  // calibrated from rendered frames: image mode, or measurement mode drawing from the calibrated mode model
  const bool calibrate = a.calib_frames != 0 && (a.mode == "image" || (a.synthetic_modes && a.noise_model == "modes"));
  if ((a.common_offset || a.common_offset_axes) && !(calibrate && a.noise_model == "modes"))
    throw ConfigError("--common-offset / --common-offset-axes need --noise-model modes and a calibration "
                      "(--calibrate-frames > 0, --mode image or --synthetic-modes)");
  if (a.bias_correction == "corner" && !calibrate)
    throw ConfigError("--bias-correction corner needs a calibration (--calibrate-frames > 0) and --mode image, or "
                      "--synthetic-modes --noise-model modes");
  if (a.sigma_px > 0) {
    base.filter.sigma_px = a.sigma_px;
    sigma_source = "--sigma-px";
  } else if (a.mode == "measurement" && !calibrate) {
    if (!a.synthetic_modes) base.filter.sigma_px = a.noise_px;
    sigma_source = a.synthetic_modes ? "config" : "--noise-px";
  } else if (calibrate) {
    auto [st, runs] = calibrateNoise(a, base.detector);
    printCornerNoise(st, std::cout);
    if (a.bias_correction == "corner") {
      // mean error per corner index, removed from every detection; the sigma is then the rms of what remains
      std::array<Vec2, 4> sum{Vec2::Zero(), Vec2::Zero(), Vec2::Zero(), Vec2::Zero()};
      std::array<long, 4> cnt{0, 0, 0, 0};
      for (const auto& r : runs)
        for (const auto& c : r.samples) {
          sum[size_t(c.corner)] += c.error_px;
          ++cnt[size_t(c.corner)];
        }
      for (size_t c = 0; c < 4; ++c) bias[c] = cnt[c] > 0 ? Vec2(sum[c] / double(cnt[c])) : Vec2::Zero();
      for (auto& r : runs)
        for (auto& c : r.samples) c.error_px -= bias[size_t(c.corner)];
      st = sim::combineCornerRuns(runs);
      std::cout << "corner bias removed (per corner index, u v [px]):";
      for (const auto& b : bias) std::cout << " (" << b.x() << ", " << b.y() << ")";
      std::cout << "\nafter the correction:\n";
      printCornerNoise(st, std::cout);
      sigma_source = "calibrated, corner bias removed";
    } else {
      sigma_source = "calibrated";
    }
    if (a.noise_model == "correlated") {
      base.filter.sigma_px = st.correlated_sigma_px;
      sigma_source += ", white-equivalent of the correlated errors";
    } else if (a.noise_model == "gauss-markov") {
      const double rate = calibrationConfig(a, a.calib_seed).camera_rate_hz;
      base.filter.sigma_px = st.gm_white_sigma_px;
      base.filter.corner_offset_sigma_px = st.gm_offset_sigma_px;
      base.filter.corner_offset_time_s = st.gm_corr_frames / rate;
      std::ostringstream os;
      os << ", white part; correlated part " << st.gm_offset_sigma_px << " px over " << st.gm_corr_frames
         << " frames as Gauss-Markov corner offsets";
      sigma_source += os.str();
    } else if (a.noise_model == "modes") {
      const double rate = calibrationConfig(a, a.calib_seed).camera_rate_hz;
      // the non-rigid modes have no offset states: their white sigma carries all of their variance
      base.filter.sigma_px = std::hypot(st.mode_white_sigma_px[2], st.mode_offset_sigma_px[2]);
      // gate at the calibrated corners' own 99.9 % point (heavy tails), never below the Gaussian one
      base.filter.chi2_threshold = std::max(base.filter.chi2_threshold, st.mode_chi2_999);
      base.filter.sigma_shift_scale_px = st.mode_white_sigma_px[0];
      base.filter.sigma_rotation_px = st.mode_white_sigma_px[1];
      base.filter.corner_offset_model = "modes";
      base.filter.corner_offset_sigma_px = st.mode_offset_sigma_px[0];
      base.filter.corner_offset_time_s = std::max(st.mode_corr_frames[0], 0.1) / rate;
      base.filter.corner_offset_rotation_sigma_px = st.mode_offset_sigma_px[1];
      base.filter.corner_offset_rotation_time_s = std::max(st.mode_corr_frames[1], 0.1) / rate;
      std::ostringstream os;
      if ((a.common_offset && st.mode_common_sigma_px > 0.0) || (a.common_offset_axes && st.mode_common_sigmas_px.maxCoeff() > 0.0)) {
        // the shared part moves from the tags' own shift/scale offsets (then from their white part) to the common
        // offsets: one sigma with the tags' correlation time, or per dimension with its own fitted time
        const double g2 = a.common_offset_axes ? st.mode_common_sigmas_px.squaredNorm() / 3.0
                                               : st.mode_common_sigma_px * st.mode_common_sigma_px;
        const double A = base.filter.corner_offset_sigma_px * base.filter.corner_offset_sigma_px;
        if (g2 <= A) {
          base.filter.corner_offset_sigma_px = std::sqrt(std::max(A - g2, 1e-8));
        } else {
          base.filter.corner_offset_sigma_px = 1e-4;
          const double w2 = base.filter.sigma_shift_scale_px * base.filter.sigma_shift_scale_px;
          base.filter.sigma_shift_scale_px = std::sqrt(std::max(w2 - (g2 - A), 1e-8));
        }
        if (a.common_offset_axes) {
          // each coordinate's own fit, less the part the tags share
          for (int d = 0; d < 3; ++d) {
            const double Ad = st.mode_ss_offset_sigmas_px[d] * st.mode_ss_offset_sigmas_px[d] -
                              st.mode_common_sigmas_px[d] * st.mode_common_sigmas_px[d];
            base.filter.corner_offset_shift_scale_sigmas_px[size_t(d)] = std::sqrt(std::max(Ad, 1e-8));
            base.filter.corner_offset_shift_scale_times_s[size_t(d)] = std::max(st.mode_ss_corr_frames[d], 0.1) / rate;
          }
          os << ", per-tag shift/scale offsets per axis u / v / scale " << base.filter.corner_offset_shift_scale_sigmas_px[0]
             << " / " << base.filter.corner_offset_shift_scale_sigmas_px[1] << " / "
             << base.filter.corner_offset_shift_scale_sigmas_px[2] << " px over " << st.mode_ss_corr_frames[0] << " / "
             << st.mode_ss_corr_frames[1] << " / " << st.mode_ss_corr_frames[2] << " frames";
          for (int d = 0; d < 3; ++d) {
            // a dimension without a shared part keeps a negligible state (the array form needs all three)
            base.filter.corner_offset_common_sigmas_px[size_t(d)] = std::max(st.mode_common_sigmas_px[d], 1e-5);
            base.filter.corner_offset_common_times_s[size_t(d)] = std::max(st.mode_common_frames[d], 0.1) / rate;
          }
          os << ", common shift/scale offsets per axis u / v / scale " << st.mode_common_sigmas_px[0] << " / "
             << st.mode_common_sigmas_px[1] << " / " << st.mode_common_sigmas_px[2] << " px over "
             << st.mode_common_frames[0] << " / " << st.mode_common_frames[1] << " / " << st.mode_common_frames[2]
             << " frames";
        } else {
          base.filter.corner_offset_common_sigma_px = st.mode_common_sigma_px;
          base.filter.corner_offset_common_time_s = base.filter.corner_offset_time_s;
          os << ", common shift/scale offset " << st.mode_common_sigma_px << " px";
        }
        os << " (" << st.mode_common_pairs << " tag pairs; ";
        if (!a.common_offset_axes) os << "per-tag shift/scale offsets then " << base.filter.corner_offset_sigma_px << " px, ";
        os << "white " << base.filter.sigma_shift_scale_px << " px)";
      }
      os << ", per mode group: white " << st.mode_white_sigma_px[0] << " / " << st.mode_white_sigma_px[1] << " / "
         << st.mode_white_sigma_px[2] << " px (shift-scale / rotation / non-rigid), Gauss-Markov offsets "
         << st.mode_offset_sigma_px[0] << " px over " << st.mode_corr_frames[0] << " frames / "
         << st.mode_offset_sigma_px[1] << " px over " << st.mode_corr_frames[1] << " frames; gate chi2 "
         << base.filter.chi2_threshold;
      sigma_source += os.str();
    } else {
      base.filter.sigma_px = st.filter_sigma_px;
      sigma_source += ", rms";
    }
    calib_json = "  \"corner_noise\": " + cornerNoiseJson(st) + ",\n";
    std::ofstream(a.out + "/corner_noise.json") << cornerNoiseJson(st) << "\n";
  }
  std::cout << "filter sigma_px " << base.filter.sigma_px << " px (" << sigma_source << ")" << std::endl;
  // --synthetic-modes: the simulator draws each view's corner errors from the filter's corner model (white per
  // mode group, Gauss-Markov offsets per tag, the shared offset): the filter's consistency under its own model
  std::string modes_spec;
  if (a.synthetic_modes) {
    const FilterConfig& f = base.filter;
    if (f.corner_offset_sigma_px > 0 && f.corner_offset_model != "modes")
      throw ConfigError("--synthetic-modes: the filter's corner offsets must use corner_offset_model modes (got " +
                        f.corner_offset_model + ")");
    const double ws = f.sigma_shift_scale_px > 0 ? f.sigma_shift_scale_px : f.sigma_px;
    const double wr = f.sigma_rotation_px > 0 ? f.sigma_rotation_px : f.sigma_px;
    std::ostringstream m;
    m.precision(9);
    const bool offsets = f.corner_offset_sigma_px > 0;
    m << ",corner_modes=" << ws << ':' << wr << ':' << f.sigma_px;
    for (int j = 0; j < 3; ++j) m << ':' << (offsets ? f.shiftScaleOffsetSigma(j) : 0.0);
    for (int j = 0; j < 3; ++j) m << ':' << f.shiftScaleOffsetTime(j);
    m << ':' << (offsets ? f.corner_offset_rotation_sigma_px : 0.0) << ':' << f.corner_offset_rotation_time_s
      << ':' << f.commonSigma(0) << ':' << f.commonSigma(1) << ':' << f.commonSigma(2) << ':' << f.commonTime(0) << ':'
      << f.commonTime(1) << ':' << f.commonTime(2);
    modes_spec = m.str();
    (void)parseSimSpec(simSpec(a, a.seed) + modes_spec);
    std::cout << "synthetic corner errors from the filter's model: spec" << modes_spec << std::endl;
  }

  const int n = r1 - r0;
  std::vector<eval::ConsistencyAccumulator> per_run(n);
  std::vector<RunSummary> sums(n);
  std::atomic<int> next{0};
  std::mutex mu;
  std::exception_ptr error;
  int done = 0;
  ProgressBar bar(n, "montecarlo");
  auto worker = [&] {
    for (;;) {
      const int k = next++;
      if (k >= n) return;
      try {
        const int i = r0 + k;
        const uint64_t seed = a.seed + static_cast<uint64_t>(i);
        // each run owns its simulator (and renderer in image mode) and detector
        OpenedSource src = openSource(simSpec(a, seed) + modes_spec);
        RunOptions opts = base;
        if (opts.filter.tag_sizes.empty())
          for (const auto& t : src.gt_tags) opts.filter.tag_sizes[t.id] = t.size;
        DetectingSource det_src(*src.source, opts.detector, bias);
        const eval::RunRecord rec = eval::recordRun(det_src, opts);
        eval::accumulateRun(rec, *src.gt, src.gt_tags, per_run[k]);
        RunSummary& s = sums[k];
        s.index = i;
        s.seed = seed;
        s.steps = static_cast<long>(rec.steps.size());
        s.frames = rec.frames;
        s.gated = rec.gated;
        s.reinit = rec.reinitialisations;
        s.reference_tag = rec.reference_tag;
        s.failure = rec.failure;
        s.frames_delivered = det_src.frames;
        s.frames_detected = det_src.detected;
        if (!rec.steps.empty() && rec.reference_tag >= 0) {
          std::vector<eval::EstState> est;
          for (const auto& st : rec.steps) est.push_back(st.est);
          const eval::TagPose* ref = nullptr;
          for (const auto& t : src.gt_tags)
            if (t.id == rec.reference_tag) ref = &t;
          if (ref) {
            const auto m = eval::evaluate(est, eval::toReferenceFrame(*src.gt, ref->T));
            s.ate_pos = m.ate_pos_rmse;
            s.ate_rot_deg = m.ate_rot_rmse_deg;
          }
        }
      } catch (...) {
        std::lock_guard<std::mutex> lk(mu);
        if (!error) error = std::current_exception();
        next = n;
        return;
      }
      std::lock_guard<std::mutex> lk(mu);
      bar.update(++done);
    }
  };
  std::vector<std::thread> threads;
  for (int j = 0; j < std::min(a.jobs, n); ++j) threads.emplace_back(worker);
  for (auto& t : threads) t.join();
  bar.finish();
  if (error) std::rethrow_exception(error);

  // merge in run order (deterministic sums whatever the thread schedule)
  eval::ConsistencyAccumulator acc;
  for (int k = 0; k < n; ++k) {
    per_run[k].runs = 1;
    per_run[k].failed_runs = sums[k].failure.empty() ? 0 : 1;
    acc.merge(per_run[k]);
  }
  acc.write(a.out + "/consistency.csv");
  {
    std::ofstream f(a.out + "/runs.csv");
    f << "#run,seed,steps,frames,gated,reinitialisations,reference_tag,ate_pos_m,ate_rot_deg,frames_detected,"
         "detection_rate,failure\n";
    for (const auto& s : sums)
      f << s.index << "," << s.seed << "," << s.steps << "," << s.frames << "," << s.gated << "," << s.reinit << ","
        << s.reference_tag << "," << s.ate_pos << "," << s.ate_rot_deg << "," << s.frames_detected << ","
        << (s.frames_delivered > 0 ? double(s.frames_detected) / double(s.frames_delivered) : 0.0) << ",\""
        << s.failure << "\"\n";
  }
  if (a.write_runs) {
    // every run's own per-step NEES (consistency.csv format, one run per file)
    std::filesystem::create_directories(a.out + "/runs");
    for (int k = 0; k < n; ++k) per_run[k].write(a.out + "/runs/run_" + std::to_string(sums[k].index) + ".csv");
  }
  {
    // per run and quantity: which runs drive an ANEES out of its band
    std::ofstream f(a.out + "/run_nees.csv");
    f << "#run,seed,quantity,dim,steps,mean_nees,max_nees,max_at_s\n";
    for (int k = 0; k < n; ++k) {
      for (const auto& [name, series] : per_run[k].series()) {
        double sum = 0, mx = -1;
        long cnt = 0;
        int64_t t_max = 0;
        for (const auto& [t, st] : series.steps) {
          if (st.count == 0) continue;
          const double v = st.sum / static_cast<double>(st.count);
          sum += v;
          ++cnt;
          if (v > mx) {
            mx = v;
            t_max = t;
          }
        }
        if (cnt == 0) continue;
        f << sums[k].index << "," << sums[k].seed << "," << name << "," << series.dim << "," << cnt << ","
          << sum / static_cast<double>(cnt) << "," << mx << "," << static_cast<double>(t_max) * 1e-9 << "\n";
      }
    }
  }
  {
    std::ofstream f(a.out + "/command.txt");
    f << "runs " << r0 << ":" << r1 << " of " << a.runs << ", seeds " << a.seed + r0 << ".." << a.seed + r1 - 1
      << ", spec " << simSpec(a, a.seed) << modes_spec << ", filter sigma_px " << base.filter.sigma_px << " (" << sigma_source
      << ")\n";
  }
  double ate = 0;
  long fr = 0, fd = 0;
  double rate_min = 1;
  for (const auto& s : sums) {
    ate += s.ate_pos;
    fr += s.frames_delivered;
    fd += s.frames_detected;
    if (s.frames_delivered > 0) rate_min = std::min(rate_min, double(s.frames_detected) / double(s.frames_delivered));
  }
  const double rate = fr > 0 ? double(fd) / double(fr) : 0.0;
  std::cout << "mean position ATE over runs " << ate / std::max(1, n) << " m\n";
  std::cout << "detection rate (delivered frames with >= 1 detection) " << 100 * rate << " % (lowest run "
            << 100 * rate_min << " %)\n";
  const std::string extra = "  \"filter_sigma_px\": " + jsonNum(base.filter.sigma_px) + ",\n  \"sigma_px_source\": \"" +
                            sigma_source + "\",\n  \"detection_rate\": " + jsonNum(rate) +
                            ",\n  \"detection_rate_min_run\": " + jsonNum(rate_min) + ",\n  \"mean_ate_pos_m\": " +
                            jsonNum(ate / std::max(1, n)) + ",\n" + calib_json;
  std::ostringstream d;
  d << a.mode << "-level, " << fs::path(resolveScene(a.scene)).stem().string() << " / " << a.motion << ", runs " << r0
    << ":" << r1 << " x " << a.duration_s << " s, ";
  if (a.mode == "measurement" && a.synthetic_modes)
    d << "corner errors from the filter's mode model" << modes_spec << " (" << sigma_source << ")";
  else if (a.mode == "measurement") d << "noise " << a.noise_px << " px";
  else d << "filter sigma " << jsonNum(base.filter.sigma_px) << " px (" << sigma_source << ")";
  if (a.exposure_s > 0) d << ", exposure " << a.exposure_s * 1e3 << " ms";
  if (a.occluded > 0) d << ", occluded " << a.occluded;
  if (a.read_noise > 0) d << ", read noise " << a.read_noise << " DN";
  if (a.vary_offset_s > 0) d << ", start offsets U[0, " << a.vary_offset_s << ") s";
  return writeReport(acc, a.out, a.skip_s, a.min_fraction, a.max_mean_dev, a.anees_only, !a.no_plot, d.str(), extra);
}

int runMerge(const McArgs& a) {
  if (a.out.empty()) throw ConfigError("merge: --out is required");
  eval::ConsistencyAccumulator acc;
  for (const auto& d : a.merge_dirs) acc.merge(eval::ConsistencyAccumulator::read(d + "/consistency.csv"));
  fs::create_directories(a.out);
  acc.write(a.out + "/consistency.csv");
  // concatenate the per-run tables
  std::ofstream runs(a.out + "/runs.csv");
  bool header = false;
  long fr = 0, fd = 0;
  for (const auto& d : a.merge_dirs) {
    std::ifstream in(d + "/runs.csv");
    std::string line;
    while (std::getline(in, line)) {
      if (!line.empty() && line[0] == '#') {
        if (header) continue;
        header = true;
      } else {
        // frames (column 3) and frames_detected (column 9) for the detection rate
        std::vector<std::string> f;
        std::stringstream ss(line);
        for (std::string x; std::getline(ss, x, ',') && f.size() < 10;) f.push_back(x);
        if (f.size() >= 10) {
          try {
            fr += std::stol(f[3]);
            fd += std::stol(f[9]);
          } catch (const std::logic_error&) {
          }
        }
      }
      runs << line << "\n";
    }
  }
  const std::string extra = fr > 0 ? "  \"detection_rate\": " + jsonNum(double(fd) / double(fr)) + ",\n" : "";
  return writeReport(acc, a.out, a.skip_s, a.min_fraction, a.max_mean_dev, a.anees_only, !a.no_plot,
                     "merged " + std::to_string(a.merge_dirs.size()) + " shards", extra);
}

// tagvio montecarlo calibrate-noise: the corner-noise statistics alone
int runCalibrate(const McArgs& a) {
  if (a.calib_frames < 0) throw ConfigError("--frames must be >= 0");
  RunOptions base;
  if (!a.config.empty()) loadRunConfig(a.config, base);
  const auto [st, runs] = calibrateNoise(a, base.detector);
  McArgs img = a;
  img.mode = "image";
  std::cout << "scene " << resolveScene(a.scene) << ", motion " << a.motion << ", " << runs.size()
            << " sequences, seeds " << a.calib_seed << ".." << a.calib_seed + runs.size() - 1 << ", spec "
            << simSpec(img, a.calib_seed) << "\n";
  printCornerNoise(st, std::cout);
  if (!a.calib_out.empty()) {
    fs::create_directories(a.calib_out);
    std::ofstream(a.calib_out + "/corner_noise.json") << cornerNoiseJson(st) << "\n";
    std::ofstream f(a.calib_out + "/corner_errors.csv");
    f << "#sequence,frame,tag_id,corner,error_u_px,error_v_px,radial_u,radial_v,u_px,v_px\n";
    char b[200];
    for (const auto& r : runs)
      for (const auto& c : r.samples) {
        std::snprintf(b, sizeof b, "%d,%ld,%d,%d,%.6f,%.6f,%.5f,%.5f,%.3f,%.3f\n", c.sequence, static_cast<long>(c.frame),
                      c.tag_id, c.corner, c.error_px.x(), c.error_px.y(), c.radial.x(), c.radial.y(), c.projected_px.x(),
                      c.projected_px.y());
        f << b;
      }
    // the same errors in each tag's mode coordinates (corner bias removed): cross-tag and lag correlations per mode
    std::vector<sim::CornerErrorSample> all;
    for (const auto& r : runs) all.insert(all.end(), r.samples.begin(), r.samples.end());
    std::ofstream fm(a.calib_out + "/corner_modes.csv");
    fm << "#sequence,frame,tag_id,shift_u_px,shift_v_px,scale_px,rot_x_px,rot_y_px,rot_z_px,rest0..rest7_px\n";
    for (const auto& m : sim::cornerModeSamples(all, st.bias_px)) {
      std::snprintf(b, sizeof b, "%d,%ld,%d", m.sequence, static_cast<long>(m.frame), m.tag_id);
      fm << b;
      for (int k = 0; k < 3; ++k) fm << ',' << m.shift_scale[k];
      for (int k = 0; k < 3; ++k) fm << ',' << m.rotation[k];
      for (int k = 0; k < 8; ++k) fm << ',' << m.rest[k];
      fm << '\n';
    }
  }
  return 0;
}

}  // namespace

void addMonteCarloCommand(CLI::App& app, Action& action) {
  auto a = std::make_shared<McArgs>();
  auto* sub = app.add_subcommand(
      "montecarlo",
      "Seeded simulation runs in parallel; per-step NEES of pose (6), position (3), orientation (3), velocity (3), "
      "each tag's pose relative to the reference tag (6), and NIS of tag updates (8); ANEES with exact chi-square 95 % "
      "bands. Writes consistency.csv (mergeable sums), anees.csv, runs.csv, summary.json, anees.png. Exit code 1 if "
      "the target is not met.");
  sub->add_option("--scene", a->scene, "scene file or name under scenes/ (table, dense, room, aprilgrid)")
      ->capture_default_str();
  sub->add_option("--motion", a->motion, "motion preset (handheld, fast, orbit)")->capture_default_str();
  sub->add_option("--runs", a->runs, "number of runs N (run i uses seed --seed + i)")->capture_default_str();
  sub->add_option("--jobs,-j", a->jobs, "parallel runs (threads; each owns its simulator and renderer)")
      ->capture_default_str();
  sub->add_option("--duration", a->duration_s, "simulated time per run [s]")->capture_default_str();
  sub->add_option("--seed", a->seed, "seed of run 0")->capture_default_str();
  sub->add_option("--mode", a->mode,
                  "measurement: corners projected from ground truth + Gaussian noise, no rendering; image: render, "
                  "detect, filter")
      ->capture_default_str();
  sub->add_option("--noise-px", a->noise_px, "measurement-level corner noise sigma [px]")->capture_default_str();
  sub->add_option("--sigma-px", a->sigma_px,
                  "filter corner noise sigma [px] (default: --noise-px in measurement mode, the config's otherwise)");
  sub->add_option("--exposure", a->exposure_s, "exposure time, motion blur [s] (image mode)");
  sub->add_option("--subframes", a->subframes, "renders averaged over the exposure (>= 8 when --exposure > 0)");
  sub->add_option("--occluded", a->occluded, "fraction of frames with an occluder [0..1] (image mode)");
  sub->add_option("--dropped", a->dropped, "fraction of frames dropped [0..1]");
  sub->add_option("--read-noise", a->read_noise, "image read noise sigma [DN] (image mode)");
  sub->add_option("--shot-gain", a->shot_gain, "image shot-noise gain [DN^2/DN] (image mode)");
  sub->add_option("--distortion", a->distortion, "none or radtan (EuRoC cam0 coefficients)")->capture_default_str();
  sub->add_option("--supersample", a->supersample, "render supersampling factor: S times larger, pixel footprint and optics blur applied there (image mode)")
      ->capture_default_str();
  sub->add_option("--optics-blur", a->optics_blur_px, "Gaussian optics blur sigma [px] (image mode)");
  sub->add_option("--fovy", a->fovy_deg,
                  "centred pinhole camera with this vertical field of view [deg] instead of the EuRoC cam0 intrinsics "
                  "(MuJoCo renders it directly, no resampling)");
  sub->add_option("--noise-model", a->noise_model,
                  "image mode, calibrated filter sigma: white = the pooled rms; correlated = sqrt(bias^2 + sigma^2 "
                  "tau) with tau the corners' integrated frame-to-frame autocorrelation time (what a filter using "
                  "every frame must assume to average them right); gauss-markov = white part as sigma_px plus the "
                  "fitted correlated part as Gauss-Markov corner-offset states (corner_offset_sigma_px, _time_s); "
                  "modes = white and Gauss-Markov parts fitted per group of each tag's image modes (shift/scale, "
                  "rotation, non-rigid; corner_offset_model modes, 6 offset states per tag)")
      ->check(CLI::IsMember({"correlated", "white", "gauss-markov", "modes"}))
      ->capture_default_str();
  sub->add_flag("--common-offset-axes", a->common_offset_axes,
                "with --noise-model modes: the common offset per dimension (shift u, shift v, scale), each with its own "
                "sigma and correlation time fitted from two tags' lagged cross-covariance (corner_offset_common_sigmas_px, "
                "_times_s)");
  sub->add_flag("--synthetic-modes", a->synthetic_modes,
                "measurement mode: draw each view's corner errors from the filter's own corner model (white per image-mode "
                "group, Gauss-Markov offsets per tag, the common offset) instead of white --noise-px; with --noise-model "
                "modes and --calibrate-frames that model is calibrated from rendered frames first, else the config's");
  sub->add_flag("--common-offset", a->common_offset,
               "with --noise-model modes: also a common shift/scale offset shared by the tags of a frame, calibrated "
               "from two tags' shift/scale errors in the same frame (corner_offset_common_sigma_px)");
  sub->add_option("--vary-offset", a->vary_offset_s,
                  "run i starts U[0, S) seconds into the motion, drawn from its seed: runs see different geometry "
                  "(without it every image-level run renders the same clean images) [s]");
  sub->add_option("--config", a->config, "YAML config with `filter:` and `detector:` sections");
  sub->add_flag("--write-runs", a->write_runs,
                "also write each run's per-step NEES to OUT/runs/run_<i>.csv (consistency.csv format): which run "
                "is off, and when");
  sub->add_option("--run-range", a->run_range,
                  "only runs a..b-1 of --runs (a shard; combine the output folders with `montecarlo merge`)");
  sub->add_option("--skip", a->skip_s, "ignore time steps before this time [s] in the verdicts")->capture_default_str();
  sub->add_option("--min-fraction", a->min_fraction, "target: fraction of steps inside the band")->capture_default_str();
  sub->add_flag("--anees-target-only", a->anees_only,
                "judge the target on the ANEES quantities only (issue 4's image-level target); NIS is still reported");
  sub->add_option("--max-mean-deviation", a->max_mean_dev, "target: |time mean of ANEES / d - 1|")
      ->capture_default_str();
  sub->add_option("--out", a->out, "output folder");
  sub->add_flag("--no-plot", a->no_plot, "do not call tools/plot_montecarlo.py");
  sub->add_option("--calibrate-frames", a->calib_frames,
                  "image mode without --sigma-px: render and detect this many frames per calibration sequence first "
                  "and use the calibrated corner sigma as the filter's sigma_px (0: the config's sigma_px instead)")
      ->capture_default_str();
  sub->add_option("--calibrate-sequences", a->calib_sequences,
                  "calibration sequences, run in parallel (0: --jobs with read/shot noise, occluders, drops or "
                  "--vary-offset, else 1: noise-free images of one motion segment are the same for every seed)")
      ->capture_default_str();
  sub->add_option("--calibrate-seed", a->calib_seed,
                  "seed of calibration sequence 0 (sequence j: + j); apart from the runs' seeds")
      ->capture_default_str();
  sub->add_option("--bias-correction", a->bias_correction,
                  "none, or corner: subtract the calibrated mean error of each corner index (0..3) from every "
                  "detection (a diagnostic: the bias is a property of this renderer and view geometry)")
      ->capture_default_str();
  auto* cal = sub->add_subcommand(
      "calibrate-noise",
      "Corner noise of the detector on rendered frames: every detected corner against the analytic projection of "
      "its ground-truth corner; prints per-axis bias, sigma, RMS, median, MAD sigma, lag-1 (frame-to-frame) "
      "correlation and the filter sigma_px (pooled RMS). Same scene, motion and stress flags as the runs.");
  cal->add_option("--scene", a->scene, "scene file or name under scenes/")->capture_default_str();
  cal->add_option("--motion", a->motion, "motion preset")->capture_default_str();
  cal->add_option("--frames", a->calib_frames, "frames per sequence (0: the whole --duration)")->capture_default_str();
  cal->add_option("--sequences", a->calib_sequences,
                  "sequences (seeds --seed + j; 0: --jobs with random image stress, else 1)")->capture_default_str();
  cal->add_option("--seed", a->calib_seed, "seed of sequence 0")->capture_default_str();
  cal->add_option("--jobs,-j", a->jobs, "parallel sequences")->capture_default_str();
  cal->add_option("--duration", a->duration_s, "simulated time [s] (extended to cover --frames)")->capture_default_str();
  cal->add_option("--exposure", a->exposure_s, "exposure time, motion blur [s]");
  cal->add_option("--subframes", a->subframes, "renders averaged over the exposure (>= 8 when --exposure > 0)");
  cal->add_option("--occluded", a->occluded, "fraction of frames with an occluder [0..1]");
  cal->add_option("--dropped", a->dropped, "fraction of frames dropped [0..1]");
  cal->add_option("--read-noise", a->read_noise, "image read noise sigma [DN]");
  cal->add_option("--shot-gain", a->shot_gain, "image shot-noise gain [DN^2/DN]");
  cal->add_option("--distortion", a->distortion, "none or radtan")->capture_default_str();
  cal->add_option("--supersample", a->supersample, "render supersampling factor")->capture_default_str();
  cal->add_option("--optics-blur", a->optics_blur_px, "Gaussian optics blur sigma [px]");
  cal->add_option("--fovy", a->fovy_deg, "centred pinhole camera with this vertical field of view [deg]");
  cal->add_option("--vary-offset", a->vary_offset_s,
                  "sequence i starts U[0, S) seconds into the motion, drawn from its seed (as montecarlo's runs) [s]");
  cal->add_option("--config", a->config, "YAML config (its `detector:` section is used)");
  cal->add_option("--out", a->calib_out, "folder for corner_noise.json, corner_errors.csv and corner_modes.csv (optional)");
  auto* merge = sub->add_subcommand("merge", "Combine shard folders (--run-range outputs) into one report");
  merge->add_option("dirs", a->merge_dirs, "shard output folders (each with consistency.csv, runs.csv)")->required();
  merge->add_option("--out", a->out, "output folder of the merged report")->required();
  merge->add_option("--skip", a->skip_s, "ignore time steps before this time [s]")->capture_default_str();
  merge->add_option("--min-fraction", a->min_fraction, "target: fraction of steps inside the band")
      ->capture_default_str();
  merge->add_option("--max-mean-deviation", a->max_mean_dev, "target: |time mean of ANEES / d - 1|")
      ->capture_default_str();
  merge->add_flag("--anees-target-only", a->anees_only, "judge the target on the ANEES quantities only");
  merge->add_flag("--no-plot", a->no_plot, "do not call tools/plot_montecarlo.py");
  sub->require_subcommand(0, 1);
  sub->callback([&action, a, merge, cal] {
    if (merge->parsed()) action = [a] { return runMerge(*a); };
    else if (cal->parsed()) action = [a] { return runCalibrate(*a); };
    else action = [a] { return runMonteCarlo(*a); };
  });
}

}  // namespace tagvio::cli
