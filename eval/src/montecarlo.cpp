// The Monte Carlo consistency study: seeded runs in parallel, NEES/NIS per step, verdicts, outputs.
#include "tagvio/eval/montecarlo.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <ostream>
#include <random>
#include <sstream>
#include <thread>
#include <variant>

#include "tagvio/core/errors.hpp"
#include "tagvio/core/out_file.hpp"
#include "tagvio/core/progress.hpp"
#include "tagvio/eval/evaluation.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "tagvio/sim/trajectory.hpp"

namespace tagvio::eval {
namespace {
namespace fs = std::filesystem;

std::string jsonNum(double v) {
  if (!std::isfinite(v)) return "null";
  char b[64];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}

std::string jsonString(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    o += c;
  }
  return o + "\"";
}

// body(k) for k = 0 .. n-1 on min(jobs, n) threads; the first exception stops the others and is rethrown
template <class Body>
void parallelFor(int n, int jobs, Body&& body) {
  std::atomic<int> next{0};
  std::mutex mu;
  std::exception_ptr error;
  auto worker = [&] {
    for (int k = next++; k < n; k = next++) {
      try {
        body(k);
      } catch (...) {
        std::lock_guard<std::mutex> lk(mu);
        if (!error) error = std::current_exception();
        next = n;
        return;
      }
    }
  };
  std::vector<std::thread> threads;
  for (int j = 0; j < std::min(jobs, n); ++j) threads.emplace_back(worker);
  for (auto& t : threads) t.join();
  if (error) std::rethrow_exception(error);
}

// start of run `seed` into the motion [s]: U[0, vary_offset_s) from the seed's own stream (0 when not varied)
double motionOffset(double vary_offset_s, uint64_t seed) {
  if (!(vary_offset_s > 0)) return 0.0;
  std::mt19937_64 rng(sim::streamSeed(seed, sim::SeedStream::MotionOffset));
  return std::uniform_real_distribution<double>(0.0, vary_offset_s)(rng);
}

bool imagesDifferBetweenSeeds(const MonteCarloOptions& o) {
  const sim::StressConfig& s = o.stress;
  return s.read_noise_dn > 0 || s.shot_noise_gain > 0 || s.occluded_fraction > 0 || s.dropped_fraction > 0 ||
         o.vary_offset_s > 0;
}

// the calibration's sequences: as asked, else 2 when the images differ between seeds (never the thread count)
int calibrationSequences(const MonteCarloOptions& o) {
  if (o.calibration.sequences > 0) return o.calibration.sequences;
  return imagesDifferBetweenSeeds(o) ? 2 : 1;
}

// the image-level configuration of calibration sequence `seed`, long enough for the frames asked for
sim::SimConfig calibrationConfig(const MonteCarloOptions& o, uint64_t seed) {
  sim::SimConfig c = simulationConfig(o, seed, true);
  if (o.calibration.frames > 0)
    c.duration_s = std::max(c.duration_s, (double(o.calibration.frames) + 1) / c.camera_rate_hz);
  return c;
}

// render + detect the calibration sequences in parallel; the statistics, corrected for the corner bias if asked
CornerCalibration calibrate(const MonteCarloOptions& o, const DetectorConfig& detector) {
  if (o.calibration.frames < 0) throw ConfigError("calibration frames must be >= 0");
  if (o.calibration.sequences < 0) throw ConfigError("calibration sequences must be >= 0");
  if (o.jobs <= 0) throw ConfigError("jobs must be positive");
  const sim::SimConfig first = calibrationConfig(o, o.calibration.seed);
  first.validate();
  const int nseq = calibrationSequences(o);
  CornerCalibration cal;
  cal.first_seed = o.calibration.seed;
  cal.sequences.resize(size_t(nseq));
  CornerNoiseOptions copts;
  copts.max_frames = o.calibration.frames;
  copts.detector = detector;
  const long per_seq =
      o.calibration.frames > 0 ? o.calibration.frames : std::lround(o.duration_s * first.camera_rate_hz);
  ProgressBar bar(per_seq * nseq, "calibrate-noise", o.progress ? -1 : 0);
  std::vector<long> done(size_t(nseq), 0);
  std::mutex mu;
  parallelFor(nseq, o.jobs, [&](int j) {
    sim::Simulator simulator(calibrationConfig(o, o.calibration.seed + uint64_t(j)));
    cal.sequences[size_t(j)] = collectCornerErrors(simulator, j, copts, [&](long k) {
      std::lock_guard<std::mutex> lk(mu);
      done[size_t(j)] = k;
      long total = 0;
      for (long d : done) total += d;
      bar.update(total);
    });
  });
  bar.finish();
  cal.stats = combineCornerRuns(cal.sequences);
  if (o.calibration.corner_bias_correction) {
    // mean error per corner index, removed from every detection; the sigma is then the rms of what remains
    cal.before_correction = cal.stats;
    cal.corner_bias_px = cal.stats.corner_bias_px;
    removeCornerBias(cal.sequences, cal.corner_bias_px);
    cal.stats = combineCornerRuns(cal.sequences);
  }
  if (o.log) {
    std::ostream& os = *o.log;
    if (cal.before_correction) {
      os << formatCornerNoise(*cal.before_correction) << "corner bias removed (per corner index, u v [px]):";
      for (const auto& b : cal.corner_bias_px) os << " (" << b.x() << ", " << b.y() << ")";
      os << "\nafter the correction:\n";
    }
    os << formatCornerNoise(cal.stats) << std::flush;
  }
  return cal;
}

// a source that runs the detector itself (what recordRun would do) so the frames with detections can be counted,
// and removes a per-corner bias from image detections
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
  long frames = 0, detected = 0;  // delivered frames, frames with >= 1 detection

 private:
  SensorSource& inner_;
  DetectorConfig cfg_;
  std::array<Vec2, 4> bias_;
  std::unique_ptr<TagDetector> detector_;
};

// one run: simulate, estimate, accumulate its NEES/NIS
RunSummary runOne(const MonteCarloOptions& o, const RunOptions& base, const std::array<Vec2, 4>& bias, int index,
                  ConsistencyAccumulator& acc) {
  RunSummary s;
  s.index = index;
  s.seed = o.seed + uint64_t(index);
  auto gt = std::make_shared<std::vector<GtState>>();
  sim::SimSource src(simulationConfig(o, s.seed), sim::groundTruthRecorder(gt));
  const std::vector<TagPose> gt_tags = sim::groundTruthTags(src.simulator());
  RunOptions opts = base;
  if (opts.filter.tags.sizes.empty())
    for (const auto& t : gt_tags) opts.filter.tags.sizes[t.id] = (1.0 + o.size_error) * t.size;
  DetectingSource det_src(src, opts.detector, bias);
  const RunRecord rec = recordRun(det_src, opts);
  accumulateRun(rec, *gt, gt_tags, acc);
  s.steps = long(rec.steps.size());
  s.frames = rec.frames;
  s.gated = rec.gated;
  s.reinitialisations = rec.reinitialisations;
  s.reference_tag = rec.reference_tag;
  s.failure = rec.failure;
  s.frames_delivered = det_src.frames;
  s.frames_detected = det_src.detected;
  if (rec.last) {
    const sim::SimConfig truth = simulationConfig(o, s.seed);
    if (rec.last->intrinsics_sigma.size() > 0) s.fx_error = rec.last->camera.fx / truth.camera.fx - 1.0;
    if (rec.last->time_offset_sigma_s >= 0.0) {
      s.time_offset_error_s = rec.last->time_offset_s - (truth.timeshift_cam_imu_s + sim::writtenCalibrationError(truth).time_offset_s);
      s.time_offset_sigma_s = rec.last->time_offset_sigma_s;
    }
    if (rec.last->tag_scale_sigma > 0.0) {
      const double true_scale = 1.0 / (1.0 + o.size_error);
      s.tag_scale_error = rec.last->tag_scale / true_scale - 1.0;
      s.tag_scale_z = (rec.last->tag_scale - true_scale) / rec.last->tag_scale_sigma;
    }
  }
  if (!rec.steps.empty() && rec.reference_tag >= 0) {
    const auto ref =
        std::find_if(gt_tags.begin(), gt_tags.end(), [&](const TagPose& t) { return t.id == rec.reference_tag; });
    if (ref != gt_tags.end()) {
      std::vector<EstState> est;
      est.reserve(rec.steps.size());
      for (const auto& st : rec.steps) est.push_back(st.est);
      const Metrics m = evaluate(est, toReferenceFrame(*gt, ref->T));
      s.ate_pos_m = m.ate_pos_rmse;
      s.ate_rot_deg = m.ate_rot_rmse_deg;
    }
  }
  return s;
}

void writeAnees(const ConsistencyAccumulator& acc, const std::vector<QuantityVerdict>& q, const std::string& path) {
  std::ostringstream f;
  f << "#quantity,dim,t_s,anees,count,band_lo,band_hi\n";
  char buf[256];
  for (const auto& v : q) {
    const Series& series = acc.series().at(v.report.name);
    for (const auto& a : aneesSeries(series)) {
      std::snprintf(buf, sizeof buf, "%s,%d,%.6f,%.9g,%ld,%.9g,%.9g\n", v.report.name.c_str(), series.dim,
                    a.t_ns * 1e-9, a.anees, a.count, a.band.lo, a.band.hi);
      f << buf;
    }
  }
  writeTextFile(path, f.str());
}

// summary.json; `extra` holds complete `  "key": value,\n` lines placed after failed_runs
void writeSummary(const MonteCarloResult& r, const std::string& extra, const std::string& path) {
  const TargetOptions& t = r.target;
  std::ostringstream js;
  js << "{\n  \"description\": " << jsonString(r.description) << ",\n  \"runs\": " << r.consistency.runs
     << ",\n  \"failed_runs\": " << r.consistency.failed_runs << ",\n"
     << extra << "  \"skip_s\": " << t.skip_s << ",\n  \"target\": {\"min_fraction_inside\": " << t.min_fraction
     << ", \"max_time_mean_deviation\": " << t.max_mean_deviation << "},\n  \"quantities\": [\n";
  for (size_t i = 0; i < r.quantities.size(); ++i) {
    const QuantityVerdict& v = r.quantities[i];
    const QuantityReport& q = v.report;
    js << "    {\"name\": \"" << q.name << "\", \"dim\": " << q.dim << ", \"steps\": " << q.steps
       << ", \"fraction_inside\": " << jsonNum(q.fraction_inside)
       << ", \"fraction_above\": " << jsonNum(q.fraction_above)
       << ", \"fraction_below\": " << jsonNum(q.fraction_below) << ", \"time_mean\": " << jsonNum(q.time_mean)
       << ", \"time_mean_ratio\": " << jsonNum(q.time_mean_ratio) << ", \"first_above_s\": " << jsonNum(q.first_above_s)
       << ", \"mean_count\": " << jsonNum(q.mean_count) << ", \"invalid\": " << q.invalid << ", \"band_all_runs\": ["
       << jsonNum(v.band_all_runs.lo) << ", " << jsonNum(v.band_all_runs.hi) << "], \"verdict\": \"" << q.verdict
       << "\", \"meets_target\": " << (v.meets_target ? "true" : "false")
       << ", \"judged\": " << (v.judged ? "true" : "false") << "}" << (i + 1 < r.quantities.size() ? "," : "") << "\n";
  }
  js << "  ],\n  \"anees_only\": " << (t.anees_only ? "true" : "false")
     << ",\n  \"all_meet_target\": " << (r.all_meet_target ? "true" : "false") << "\n}\n";
  writeTextFile(path, js.str());
}

void writeRunsCsv(const std::vector<RunSummary>& runs, const std::string& path) {
  std::ostringstream f;
  f << "#run,seed,steps,frames,gated,reinitialisations,reference_tag,ate_pos_m,ate_rot_deg,frames_detected,"
       "detection_rate,fx_error,time_offset_error_s,time_offset_sigma_s,failure\n";
  // online calibration's final errors: empty where not estimated
  auto opt = [](double v) {
    char buf[32] = "";
    if (std::isfinite(v)) std::snprintf(buf, sizeof buf, "%.6g", v);
    return std::string(buf);
  };
  for (const auto& s : runs)
    f << s.index << "," << s.seed << "," << s.steps << "," << s.frames << "," << s.gated << "," << s.reinitialisations
      << "," << s.reference_tag << "," << s.ate_pos_m << "," << s.ate_rot_deg << "," << s.frames_detected << ","
      << (s.frames_delivered > 0 ? double(s.frames_detected) / double(s.frames_delivered) : 0.0) << ","
      << opt(s.fx_error) << "," << opt(s.time_offset_error_s) << "," << opt(s.time_offset_sigma_s) << ",\"" << s.failure
      << "\"\n";
  writeTextFile(path, f.str());
}

// per run and quantity: which runs drive an ANEES out of its band
void writeRunNees(const std::vector<RunSummary>& runs, const std::vector<ConsistencyAccumulator>& per_run,
                  const std::string& path) {
  std::ostringstream f;
  f << "#run,seed,quantity,dim,steps,mean_nees,max_nees,max_at_s\n";
  for (size_t k = 0; k < runs.size(); ++k)
    for (const auto& [name, series] : per_run[k].series()) {
      double sum = 0, mx = -1;
      long cnt = 0;
      int64_t t_max = 0;
      for (const auto& [t, st] : series.steps) {
        if (st.count == 0) continue;
        const double v = st.sum / double(st.count);
        sum += v;
        ++cnt;
        if (v > mx) {
          mx = v;
          t_max = t;
        }
      }
      if (cnt == 0) continue;
      f << runs[k].index << "," << runs[k].seed << "," << name << "," << series.dim << "," << cnt << ","
        << sum / double(cnt) << "," << mx << "," << double(t_max) * 1e-9 << "\n";
    }
  writeTextFile(path, f.str());
}

}  // namespace

// ---------------------------------------------------------------------------------------------------------------
// options

std::string resolveScene(const std::string& s) {
  if (fs::exists(s)) return s;
  const std::string p = "scenes/" + s + ".xml";
  if (fs::exists(p)) return p;
  throw InputError(s, 0, "scene not found (neither a file nor scenes/<name>.xml from the current folder)");
}

sim::SimConfig simulationConfig(const MonteCarloOptions& o, uint64_t seed, bool image) {
  sim::SimConfig c;
  c.scene_path = resolveScene(o.scene);
  c.motion = o.motion;
  c.duration_s = o.duration_s;
  c.seed = seed;
  c.motion_offset_s = motionOffset(o.vary_offset_s, seed);
  c.render_images = image;
  c.detection_noise_px = o.noise_px;
  c.stress = o.stress;
  // an exposure without a sub-frame count (1) gets 8; a camera profile brings its own
  c.stress.blur_subframes = o.stress.exposure_s > 0 ? (o.stress.blur_subframes > 1 ? o.stress.blur_subframes : 8) : 1;
  c.render = o.render;
  if (o.fovy_deg > 0) c.camera = sim::SimConfig::pinholeFromFovy(c.camera.width, c.camera.height, o.fovy_deg);
  else if (o.radtan_distortion) c.camera = sim::SimConfig::eurocCam0Camera(true);
  c.calib_error.focal = o.focal_error;
  c.calib_error.time_offset_s = o.time_offset_s;
  c.calib_error_scale = o.calib_error_scale;
  return c;
}

sim::SimConfig simulationConfig(const MonteCarloOptions& o, uint64_t seed) {
  return simulationConfig(o, seed, o.level == SimulationLevel::Image);
}

std::string simulationSpec(const MonteCarloOptions& o, uint64_t seed) {
  const sim::SimConfig c = simulationConfig(o, seed);
  std::ostringstream s;
  s.precision(17);
  s << "sim:scene=" << c.scene_path << ",motion=" << c.motion << ",duration=" << c.duration_s << ",seed=" << seed
    << ",measurement=" << (c.render_images ? 0 : 1) << ",noise_px=" << c.detection_noise_px;
  const sim::StressConfig& st = c.stress;
  if (c.motion_offset_s > 0) s << ",offset=" << c.motion_offset_s;
  if (st.exposure_s > 0) s << ",exposure=" << st.exposure_s << ",subframes=" << st.blur_subframes;
  if (st.occluded_fraction > 0) s << ",occluded=" << st.occluded_fraction;
  if (st.dropped_fraction > 0) s << ",dropped=" << st.dropped_fraction;
  if (st.read_noise_dn > 0) s << ",read_noise=" << st.read_noise_dn;
  if (st.shot_noise_gain > 0) s << ",shot_gain=" << st.shot_noise_gain;
  if (st.exposure_scale != 1) s << ",exposure_scale=" << st.exposure_scale;
  if (st.black_level_dn > 0) s << ",black_level=" << st.black_level_dn;
  if (st.vignetting_a2 != 0 || st.vignetting_a4 != 0)
    s << ",vignetting_a2=" << st.vignetting_a2 << ",vignetting_a4=" << st.vignetting_a4;
  if (c.calib_error_scale > 0) s << ",calib_error=" << c.calib_error_scale;
  if (c.render.supersample > 1) s << ",supersample=" << c.render.supersample;
  if (c.render.optics_blur_px > 0) s << ",optics_blur=" << c.render.optics_blur_px;
  if (o.fovy_deg > 0) s << ",fovy=" << o.fovy_deg;
  if (o.radtan_distortion) s << ",distortion=radtan";
  if (o.focal_error != 0) s << ",focal_error=" << o.focal_error;
  if (o.time_offset_s != 0) s << ",time_offset=" << o.time_offset_s;
  return s.str();
}

void MonteCarloOptions::validate() const {
  if (runs <= 0) throw ConfigError("runs must be positive, got " + std::to_string(runs));
  if (jobs <= 0) throw ConfigError("jobs must be positive, got " + std::to_string(jobs));
  const int end = run_end < 0 ? runs : run_end;
  if (run_begin < 0 || end <= run_begin || end > runs)
    throw ConfigError("run range: need 0 <= begin < end <= runs, got " + std::to_string(run_begin) + ":" +
                      std::to_string(end) + " of " + std::to_string(runs));
  if (!(duration_s > 0)) throw ConfigError("duration must be > 0 s");
  const std::vector<std::string> presets = sim::presetTrajectoryNames();
  if (std::find(presets.begin(), presets.end(), motion) == presets.end()) {
    std::string names;
    for (const auto& p : presets) names += (names.empty() ? "" : ", ") + p;
    throw ConfigError("unknown motion '" + motion + "' (presets: " + names + ")");
  }
  if (fovy_deg > 0 && radtan_distortion)
    throw ConfigError("a fovy pinhole has no distortion: give either fovy or radtan distortion");
  if (!(fovy_deg >= 0 && fovy_deg < 180)) throw ConfigError("fovy must be in [0, 180) deg");
  if (!(vary_offset_s >= 0)) throw ConfigError("vary offset must be >= 0 s");
  if (calibration.frames < 0) throw ConfigError("calibration frames must be >= 0");
  if (calibration.sequences < 0) throw ConfigError("calibration sequences must be >= 0");
  if (calibration.corner_bias_correction && !(level == SimulationLevel::Image && calibration.frames > 0))
    throw ConfigError("corner bias correction needs image level and a calibration (calibration frames > 0)");
  if (!(target.min_fraction >= 0 && target.min_fraction <= 1)) throw ConfigError("target fraction must be in [0, 1]");
  if (!(target.max_mean_deviation >= 0)) throw ConfigError("target mean deviation must be >= 0");
  simulationConfig(*this, seed).validate();
}

// ---------------------------------------------------------------------------------------------------------------
// the study

CornerCalibration calibrateCornerNoise(const MonteCarloOptions& o) {
  DetectorConfig detector = o.detector;
  if (!o.config_path.empty()) {
    RunOptions r;
    loadRunConfig(o.config_path, r);
    detector = r.detector;
  }
  if (o.log) {
    const uint64_t nseq = uint64_t(calibrationSequences(o));
    MonteCarloOptions img = o;
    img.level = SimulationLevel::Image;
    *o.log << "scene " << resolveScene(o.scene) << ", motion " << o.motion << ", " << nseq << " sequences, seeds "
           << o.calibration.seed << ".." << o.calibration.seed + nseq - 1 << ", spec "
           << simulationSpec(img, o.calibration.seed) << "\n";
  }
  CornerCalibration cal = calibrate(o, detector);
  if (!o.out_dir.empty()) {
    fs::create_directories(o.out_dir);
    writeTextFile(o.out_dir + "/corner_noise.json", cornerNoiseJson(cal.stats) + "\n");
    writeCornerErrorsCsv(cal.sequences, o.out_dir + "/corner_errors.csv");
    if (cal.stats.modes.views > 0) {
      const double rate = calibrationConfig(o, o.calibration.seed).camera_rate_hz;
      writeTextFile(o.out_dir + "/corner_noise_model.yaml",
                    cornerNoiseModelYaml(fitCornerNoiseModel(cal.stats, rate),
                                         std::max(ekf::TagUpdateOptions().chi2_threshold, cal.stats.modes.chi2_999)));
    }
  }
  return cal;
}

MonteCarloResult judge(const ConsistencyAccumulator& acc, const TargetOptions& target) {
  MonteCarloResult r;
  r.consistency = acc;
  r.target = target;
  const int64_t t_min = std::llround(target.skip_s * 1e9);
  // fixed order: imu quantities, tags, nis
  std::vector<std::string> order = {"pose", "position", "orientation", "velocity"};
  for (const auto& [name, s] : acc.series())
    if (name.rfind("tag", 0) == 0) order.push_back(name);
  order.push_back("nis");
  // no quantity at all (no run ever started up) is not a met target
  r.all_meet_target = false;
  bool all_ok = true;
  for (const auto& name : order) {
    const auto it = acc.series().find(name);
    if (it == acc.series().end()) continue;
    QuantityVerdict v;
    v.report = summarise(name, it->second, t_min);
    v.judged = !(target.anees_only && name == "nis") && v.report.steps >= kMinJudgedSteps;
    if (v.report.steps < kMinJudgedSteps) v.report.verdict += " (not judged)";
    v.meets_target = meetsTarget(v.report, target.min_fraction, target.max_mean_deviation);
    if (acc.runs > 0 && name != "nis") v.band_all_runs = averageChi2Band(acc.runs, v.report.dim);
    all_ok = all_ok && (v.meets_target || !v.judged);
    r.quantities.push_back(v);
  }
  r.all_meet_target = all_ok && !r.quantities.empty();
  return r;
}

MonteCarloResult runMonteCarlo(const MonteCarloOptions& o) {
  o.validate();
  const int r0 = o.run_begin, r1 = o.run_end < 0 ? o.runs : o.run_end;
  const bool image = o.level == SimulationLevel::Image;
  if (!o.out_dir.empty()) fs::create_directories(o.out_dir);

  RunOptions base;
  base.filter = o.filter;
  base.detector = o.detector;
  if (!o.config_path.empty()) loadRunConfig(o.config_path, base);
  base.progress = false;

  // the filter's corner sigma: given, the noise added (measurement level), calibrated on renders, or the config's
  std::optional<CornerCalibration> cal;
  if (image && o.calibration.frames > 0 && (o.sigma_px <= 0 || o.calibration.corner_bias_correction))
    cal = calibrate(o, base.detector);
  std::string source = "config";
  if (o.sigma_px > 0) {
    base.filter.setWhiteCornerNoise(o.sigma_px);
    source = "sigma_px";
  } else if (!image) {
    base.filter.setWhiteCornerNoise(o.noise_px);
    source = "noise_px";
  } else if (cal) {
    source = cal->before_correction ? "calibrated, corner bias removed" : "calibrated";
    if (o.calibration.sigma_model == CornerSigmaModel::GaussMarkov) {
      // the Gauss-Markov corner model, gated at the calibrated views' own 99.9 % point (heavy tails), never below
      // the Gaussian one
      base.filter.corner_noise = fitCornerNoiseModel(cal->stats, calibrationConfig(o, o.calibration.seed).camera_rate_hz);
      base.filter.update.chi2_threshold = std::max(26.12, cal->stats.modes.chi2_999);
      const ekf::CornerNoiseOptions& m = base.filter.corner_noise;
      std::ostringstream os;
      os.precision(4);
      os << ", Gauss-Markov corner model: white " << m.white_px[0] << " / " << m.white_px[1] << " / " << m.white_px[2]
         << " px (shift-scale / rotation / non-rigid), per tag " << m.tag_sigma_px[0] << " / " << m.tag_sigma_px[1]
         << " / " << m.tag_sigma_px[2] << " / " << m.tag_sigma_px[3] << " px over " << m.tag_time_s[0] << " / "
         << m.tag_time_s[1] << " / " << m.tag_time_s[2] << " / " << m.tag_time_s[3]
         << " s (shift u / shift v / scale / rotation), shared " << m.shared_sigma_px[0] << " / " << m.shared_sigma_px[1]
         << " / " << m.shared_sigma_px[2] << " px over " << m.shared_time_s[0] << " / " << m.shared_time_s[1] << " / "
         << m.shared_time_s[2] << " s; gate chi2 " << base.filter.update.chi2_threshold;
      source += os.str();
      base.filter.update.sigma_px = ekf::CornerNoiseModel(m, 1.0).singleViewSigma();
    } else {
      base.filter.setWhiteCornerNoise(cal->stats.filter_sigma_px);
      source += ", rms";
    }
  }
  if (cal && !o.out_dir.empty()) writeTextFile(o.out_dir + "/corner_noise.json", cornerNoiseJson(cal->stats) + "\n");
  if (o.log) *o.log << "filter sigma_px " << base.filter.update.sigma_px << " px (" << source << ")" << std::endl;
  const std::array<Vec2, 4> bias = cal ? cal->corner_bias_px : std::array<Vec2, 4>{};

  // the runs, each with its own simulator, renderer and detector
  const int n = r1 - r0;
  std::vector<ConsistencyAccumulator> per_run(static_cast<size_t>(n));
  std::vector<RunSummary> sums(static_cast<size_t>(n));
  ProgressBar bar(n, "montecarlo", o.progress ? -1 : 0);
  std::mutex mu;
  int done = 0;
  parallelFor(n, o.jobs, [&](int k) {
    sums[size_t(k)] = runOne(o, base, bias, r0 + k, per_run[size_t(k)]);
    std::lock_guard<std::mutex> lk(mu);
    bar.update(++done);
  });
  bar.finish();

  // merged in run order (deterministic sums whatever the thread schedule)
  ConsistencyAccumulator acc;
  for (int k = 0; k < n; ++k) {
    per_run[size_t(k)].runs = 1;
    per_run[size_t(k)].failed_runs = sums[size_t(k)].failure.empty() ? 0 : 1;
    acc.merge(per_run[size_t(k)]);
  }
  MonteCarloResult r = judge(acc, o.target);
  r.runs = sums;
  r.filter_sigma_px = base.filter.update.sigma_px;
  r.sigma_source = source;
  r.calibration = cal;
  double ate = 0;
  long fr = 0, fd = 0;
  for (const auto& s : sums) {
    ate += s.ate_pos_m;
    fr += s.frames_delivered;
    fd += s.frames_detected;
    if (s.frames_delivered > 0)
      r.detection_rate_min_run =
          std::min(r.detection_rate_min_run, double(s.frames_detected) / double(s.frames_delivered));
  }
  r.detection_rate = fr > 0 ? double(fd) / double(fr) : 0.0;
  r.mean_ate_pos_m = ate / std::max(1, n);
  std::ostringstream d;
  d << (image ? "image" : "measurement") << "-level, " << fs::path(resolveScene(o.scene)).stem().string() << " / "
    << o.motion << ", runs " << r0 << ":" << r1 << " x " << o.duration_s << " s, ";
  if (!image) d << "noise " << o.noise_px << " px";
  else d << "filter sigma " << jsonNum(r.filter_sigma_px) << " px (" << source << ")";
  // blur and read noise are image stress: a measurement-level study has neither
  if (image && o.stress.exposure_s > 0) d << ", exposure " << o.stress.exposure_s * 1e3 << " ms";
  if (o.stress.occluded_fraction > 0) d << ", occluded " << o.stress.occluded_fraction;
  if (image && o.stress.read_noise_dn > 0) d << ", read noise " << o.stress.read_noise_dn << " DN";
  if (o.vary_offset_s > 0) d << ", start offsets U[0, " << o.vary_offset_s << ") s";
  r.description = d.str();

  if (!o.out_dir.empty()) {
    const std::string& out = o.out_dir;
    acc.write(out + "/consistency.csv");
    writeRunsCsv(sums, out + "/runs.csv");
    if (o.write_runs) {
      fs::create_directories(out + "/runs");
      for (int k = 0; k < n; ++k)
        per_run[size_t(k)].write(out + "/runs/run_" + std::to_string(sums[size_t(k)].index) + ".csv");
    }
    writeRunNees(sums, per_run, out + "/run_nees.csv");
    std::ostringstream command;
    command << "runs " << r0 << ":" << r1 << " of " << o.runs << ", seeds " << o.seed + uint64_t(r0) << ".."
            << o.seed + uint64_t(r1) - 1 << ", spec " << simulationSpec(o, o.seed) << ", filter sigma_px "
            << r.filter_sigma_px << " (" << source << ")\n";
    writeTextFile(out + "/command.txt", command.str());
    writeAnees(acc, r.quantities, out + "/anees.csv");
    std::string extra = "  \"filter_sigma_px\": " + jsonNum(r.filter_sigma_px) + ",\n  \"sigma_px_source\": " +
                        jsonString(source) + ",\n  \"detection_rate\": " + jsonNum(r.detection_rate) +
                        ",\n  \"detection_rate_min_run\": " + jsonNum(r.detection_rate_min_run) +
                        ",\n  \"mean_ate_pos_m\": " + jsonNum(r.mean_ate_pos_m) + ",\n";
    if (cal) extra += "  \"corner_noise\": " + cornerNoiseJson(cal->stats) + ",\n";
    writeSummary(r, extra, out + "/summary.json");
  }
  return r;
}

MonteCarloResult mergeShards(const std::vector<std::string>& dirs, const std::string& out,
                             const TargetOptions& target) {
  if (dirs.empty()) throw ConfigError("merge: no shard folders given");
  ConsistencyAccumulator acc;
  for (const auto& d : dirs) acc.merge(ConsistencyAccumulator::read(d + "/consistency.csv"));
  // the per-run tables concatenated (one header); frames (column 3) and frames_detected (column 9) give the
  // detection rate
  std::ostringstream runs;
  bool header = false;
  long fr = 0, fd = 0;
  for (const auto& d : dirs) {
    std::ifstream in(d + "/runs.csv");
    for (std::string line; std::getline(in, line);) {
      if (!line.empty() && line[0] == '#') {
        if (header) continue;
        header = true;
      } else {
        std::vector<std::string> f;
        std::stringstream ss(line);
        for (std::string x; std::getline(ss, x, ',') && f.size() < 10;) f.push_back(x);
        if (f.size() >= 10) {
          try {
            fr += std::stol(f[3]);
            fd += std::stol(f[9]);
          } catch (const std::logic_error&) {
            throw InputError(d + "/runs.csv", 0, "malformed row '" + line + "'");
          }
        }
      }
      runs << line << "\n";
    }
  }
  MonteCarloResult r = judge(acc, target);
  r.description = "merged " + std::to_string(dirs.size()) + " shards";
  r.detection_rate = fr > 0 ? double(fd) / double(fr) : 0.0;
  if (!out.empty()) {
    fs::create_directories(out);
    acc.write(out + "/consistency.csv");
    writeTextFile(out + "/runs.csv", runs.str());
    writeAnees(acc, r.quantities, out + "/anees.csv");
    writeSummary(r, fr > 0 ? "  \"detection_rate\": " + jsonNum(r.detection_rate) + ",\n" : "", out + "/summary.json");
  }
  return r;
}

std::string formatMonteCarloResult(const MonteCarloResult& r) {
  std::ostringstream os;
  if (!r.runs.empty()) {
    os << "mean position ATE over runs " << r.mean_ate_pos_m << " m\n";
    os << "detection rate (delivered frames with >= 1 detection) " << 100 * r.detection_rate << " % (lowest run "
       << 100 * r.detection_rate_min_run << " %)\n";
    // the online calibration's final errors, when estimated: worst run and RMS over runs
    auto report = [&](const char* what, double scale, const char* unit, double RunSummary::*field) {
      double worst = 0, ss = 0;
      int n = 0;
      for (const auto& run : r.runs) {
        const double e = run.*field;
        if (!std::isfinite(e)) continue;
        worst = std::max(worst, std::abs(e));
        ss += e * e;
        ++n;
      }
      if (n > 0)
        os << "online calibration, final " << what << " error: RMS " << scale * std::sqrt(ss / n) << " " << unit
           << ", worst run " << scale * worst << " " << unit << " (" << n << " runs)\n";
    };
    report("fx", 100.0, "%", &RunSummary::fx_error);
    report("time offset", 1e3, "ms", &RunSummary::time_offset_error_s);
    report("tag size scale", 100.0, "%", &RunSummary::tag_scale_error);
    double z2 = 0;
    int nz = 0;
    for (const auto& run : r.runs)
      if (std::isfinite(run.tag_scale_z)) z2 += run.tag_scale_z * run.tag_scale_z, ++nz;
    if (nz > 0)
      os << "online tag size scale, final NEES (d = 1) averaged over runs " << z2 / nz << " (95 % band ["
         << averageChi2Band(nz, 1).lo << ", " << averageChi2Band(nz, 1).hi << "])\n";
  }
  const ConsistencyAccumulator& acc = r.consistency;
  const TargetOptions& t = r.target;
  os << r.description << "\n"
     << acc.runs << " runs (" << acc.failed_runs << " failed), steps from t >= " << t.skip_s
     << " s; band per step from that step's own count (exact chi-square 95 %)\n";
  if (acc.runs > 0) {
    const Band b3 = averageChi2Band(acc.runs, 3), b6 = averageChi2Band(acc.runs, 6);
    os << "band with all " << acc.runs << " runs: d=3 [" << b3.lo << ", " << b3.hi << "], d=6 [" << b6.lo << ", "
       << b6.hi << "]\n";
  }
  std::vector<QuantityReport> reps;
  for (const auto& q : r.quantities) reps.push_back(q.report);
  os << formatReports(reps);
  os << "target (inside >= " << 100 * t.min_fraction << " % of steps, |mean/d - 1| <= " << 100 * t.max_mean_deviation
     << " % or, with too few samples for that, inside the band of their average; quantities present at fewer than "
     << kMinJudgedSteps << " steps are not judged"
     << (t.anees_only ? ", ANEES only: NIS not judged" : "") << "): " << (r.all_meet_target ? "MET" : "NOT MET")
     << "\n";
  return os.str();
}

}  // namespace tagvio::eval
