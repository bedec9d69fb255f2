// tagvio montecarlo: seeded simulation runs in parallel, NEES/NIS per time step, ANEES with exact chi-square bands.
#include <algorithm>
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
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include "commands.hpp"
#include "run_common.hpp"
#include "tagvio/consistency.hpp"
#include "tagvio/errors.hpp"
#include "tagvio/progress.hpp"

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
  int subframes = 1;
  std::string distortion = "none";
  std::string config;
  std::string run_range;
  double skip_s = 0;
  double min_fraction = 0.9, max_mean_dev = 0.15;
  std::string out;
  bool no_plot = false;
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

std::string simSpec(const McArgs& a, uint64_t seed) {
  std::ostringstream s;
  s.precision(17);
  s << "sim:scene=" << resolveScene(a.scene) << ",motion=" << a.motion << ",duration=" << a.duration_s
    << ",seed=" << seed << ",measurement=" << (a.mode == "measurement" ? 1 : 0) << ",noise_px=" << a.noise_px;
  if (a.exposure_s > 0) s << ",exposure=" << a.exposure_s << ",subframes=" << std::max(a.subframes, 8);
  if (a.occluded > 0) s << ",occluded=" << a.occluded;
  if (a.dropped > 0) s << ",dropped=" << a.dropped;
  if (a.read_noise > 0) s << ",read_noise=" << a.read_noise;
  if (a.shot_gain > 0) s << ",shot_gain=" << a.shot_gain;
  if (a.distortion != "none") s << ",distortion=" << a.distortion;
  return s.str();
}

struct RunSummary {
  int index = 0;
  uint64_t seed = 0;
  long steps = 0, frames = 0, gated = 0, reinit = 0;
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
  std::string cmd = "/usr/bin/python3 '" + s + "'";
  for (const auto& a : args) cmd += " '" + a + "'";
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

// reports, ANEES table, summary and plot of an accumulator
int writeReport(const eval::ConsistencyAccumulator& acc, const std::string& out, double skip_s, double min_fraction,
                double max_mean_dev, bool plot, const std::string& description) {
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
  bool all_ok = true;
  std::ostringstream js;
  js << "{\n  \"description\": \"" << description << "\",\n  \"runs\": " << acc.runs << ",\n  \"failed_runs\": "
     << acc.failed_runs << ",\n  \"skip_s\": " << skip_s << ",\n  \"target\": {\"min_fraction_inside\": " << min_fraction
     << ", \"max_time_mean_deviation\": " << max_mean_dev << "},\n  \"quantities\": [\n";
  for (size_t i = 0; i < reps.size(); ++i) {
    const auto& r = reps[i];
    const bool ok = eval::meetsTarget(r, min_fraction, max_mean_dev);
    all_ok = all_ok && ok;
    const eval::Band full = acc.runs > 0 && r.name != "nis" ? eval::averageChi2Band(acc.runs, r.dim) : eval::Band{};
    js << "    {\"name\": \"" << r.name << "\", \"dim\": " << r.dim << ", \"steps\": " << r.steps
       << ", \"fraction_inside\": " << jsonNum(r.fraction_inside) << ", \"fraction_above\": " << jsonNum(r.fraction_above)
       << ", \"fraction_below\": " << jsonNum(r.fraction_below) << ", \"time_mean\": " << jsonNum(r.time_mean)
       << ", \"time_mean_ratio\": " << jsonNum(r.time_mean_ratio) << ", \"first_above_s\": " << jsonNum(r.first_above_s)
       << ", \"mean_count\": " << jsonNum(r.mean_count) << ", \"invalid\": " << r.invalid
       << ", \"band_all_runs\": [" << jsonNum(full.lo) << ", " << jsonNum(full.hi) << "], \"verdict\": \"" << r.verdict
       << "\", \"meets_target\": " << (ok ? "true" : "false") << "}" << (i + 1 < reps.size() ? "," : "") << "\n";
  }
  js << "  ],\n  \"all_meet_target\": " << (all_ok ? "true" : "false") << "\n}\n";
  std::ofstream(out + "/summary.json") << js.str();

  std::cout << description << "\n" << acc.runs << " runs (" << acc.failed_runs << " failed), steps from t >= " << skip_s
            << " s; band per step from that step's own count (exact chi-square 95 %)\n";
  if (acc.runs > 0)
    std::cout << "band with all " << acc.runs << " runs: d=3 [" << eval::averageChi2Band(acc.runs, 3).lo << ", "
              << eval::averageChi2Band(acc.runs, 3).hi << "], d=6 [" << eval::averageChi2Band(acc.runs, 6).lo << ", "
              << eval::averageChi2Band(acc.runs, 6).hi << "]\n";
  std::cout << eval::formatReports(reps);
  std::cout << "target (inside >= " << 100 * min_fraction << " % of steps, |mean/d - 1| <= " << 100 * max_mean_dev
            << " %): " << (all_ok ? "MET" : "NOT MET") << "\n";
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
  if (a.sigma_px > 0) base.filter.sigma_px = a.sigma_px;
  else if (a.mode == "measurement") base.filter.sigma_px = a.noise_px;
  (void)parseSimSpec(simSpec(a, a.seed));  // validate before starting threads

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
        OpenedSource src = openSource(simSpec(a, seed));
        RunOptions opts = base;
        if (opts.filter.tag_sizes.empty())
          for (const auto& t : src.gt_tags) opts.filter.tag_sizes[t.id] = t.size;
        const eval::RunRecord rec = eval::recordRun(*src.source, opts);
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
    f << "#run,seed,steps,frames,gated,reinitialisations,reference_tag,ate_pos_m,ate_rot_deg,failure\n";
    for (const auto& s : sums)
      f << s.index << "," << s.seed << "," << s.steps << "," << s.frames << "," << s.gated << "," << s.reinit << ","
        << s.reference_tag << "," << s.ate_pos << "," << s.ate_rot_deg << ",\"" << s.failure << "\"\n";
  }
  {
    std::ofstream f(a.out + "/command.txt");
    f << "runs " << r0 << ":" << r1 << " of " << a.runs << ", seeds " << a.seed + r0 << ".." << a.seed + r1 - 1
      << ", spec " << simSpec(a, a.seed) << ", filter sigma_px " << base.filter.sigma_px << "\n";
  }
  double ate = 0;
  for (const auto& s : sums) ate += s.ate_pos;
  std::cout << "mean position ATE over runs " << ate / std::max(1, n) << " m\n";
  std::ostringstream d;
  d << a.mode << "-level, " << fs::path(resolveScene(a.scene)).stem().string() << " / " << a.motion << ", runs " << r0
    << ":" << r1 << " x " << a.duration_s << " s, noise " << a.noise_px << " px";
  return writeReport(acc, a.out, a.skip_s, a.min_fraction, a.max_mean_dev, !a.no_plot, d.str());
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
  for (const auto& d : a.merge_dirs) {
    std::ifstream in(d + "/runs.csv");
    std::string line;
    while (std::getline(in, line)) {
      if (!line.empty() && line[0] == '#') {
        if (header) continue;
        header = true;
      }
      runs << line << "\n";
    }
  }
  return writeReport(acc, a.out, a.skip_s, a.min_fraction, a.max_mean_dev, !a.no_plot,
                     "merged " + std::to_string(a.merge_dirs.size()) + " shards");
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
  sub->add_option("--config", a->config, "YAML config with `filter:` and `detector:` sections");
  sub->add_option("--run-range", a->run_range,
                  "only runs a..b-1 of --runs (a shard; combine the output folders with `montecarlo merge`)");
  sub->add_option("--skip", a->skip_s, "ignore time steps before this time [s] in the verdicts")->capture_default_str();
  sub->add_option("--min-fraction", a->min_fraction, "target: fraction of steps inside the band")->capture_default_str();
  sub->add_option("--max-mean-deviation", a->max_mean_dev, "target: |time mean of ANEES / d - 1|")
      ->capture_default_str();
  sub->add_option("--out", a->out, "output folder");
  sub->add_flag("--no-plot", a->no_plot, "do not call tools/plot_montecarlo.py");
  auto* merge = sub->add_subcommand("merge", "Combine shard folders (--run-range outputs) into one report");
  merge->add_option("dirs", a->merge_dirs, "shard output folders (each with consistency.csv, runs.csv)")->required();
  merge->add_option("--out", a->out, "output folder of the merged report")->required();
  merge->add_option("--skip", a->skip_s, "ignore time steps before this time [s]")->capture_default_str();
  merge->add_option("--min-fraction", a->min_fraction, "target: fraction of steps inside the band")
      ->capture_default_str();
  merge->add_option("--max-mean-deviation", a->max_mean_dev, "target: |time mean of ANEES / d - 1|")
      ->capture_default_str();
  merge->add_flag("--no-plot", a->no_plot, "do not call tools/plot_montecarlo.py");
  sub->require_subcommand(0, 1);
  sub->callback([&action, a, merge] {
    if (merge->parsed()) action = [a] { return runMerge(*a); };
    else action = [a] { return runMonteCarlo(*a); };
  });
}

}  // namespace tagvio::cli
