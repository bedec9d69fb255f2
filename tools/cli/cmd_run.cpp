// tagvio run: the estimator over any source (in-process simulation, EuRoC folder, corner CSVs).
#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>

#include <yaml-cpp/yaml.h>

#include "commands.hpp"
#include "run_common.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/eval/evaluation.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/eval/real_eval.hpp"
#include "tagvio/io/sources.hpp"
#include "tagvio/sim/sim_source.hpp"

namespace tagvio::cli {
namespace {

struct RunArgs {
  std::string source;
  std::string config;
  std::string out;
  std::string map;
  bool map_fixed = false;
  bool imu_rate = false;
  int reference = -2;
  bool no_eval = false;
  bool no_scene_tags = false;
  bool detect_only = false;
  bool force = false;
  double max_imu_gap_s = SourceOptions{}.max_imu_gap_s;
  std::string calib, imu_calib;
  BagTopics topics;
  bool no_extrinsic_check = false;
  bool mono = false;
};

// SIGINT / SIGTERM: the run stops after the current event and writes what it has, marked incomplete
std::atomic<bool> g_stop{false};
extern "C" void onStopSignal(int) { g_stop.store(true); }

// the files `tagvio run` writes into --out (removed first with --force, so no earlier run's file stays behind)
const std::vector<std::string> kRunOutputs = {"trajectory.tum", "states.csv", "updates.csv", "frames.csv",
                                              "tags_over_time.csv", "imu_rate.csv", "tags.yaml", "summary.json"};

// after the run: an interrupted one is exit 3 (its outputs are written and marked)
int finish(const RunResult& r, const std::string& out) {
  if (r.complete) return 0;
  std::cerr << "tagvio run: " << r.end_reason << " before the end of the source"
            << (out.empty() ? "" : "; the outputs in " + out + " stop there (summary.json: \"complete\": false)") << "\n";
  return 3;
}

int runMain(const RunArgs& a) {
  if (!a.out.empty()) prepareOutDir(a.out, a.force, kRunOutputs, "run");
  std::signal(SIGINT, onStopSignal);
  std::signal(SIGTERM, onStopSignal);
  RunOptions opts;
  opts.stop = &g_stop;
  if (!a.config.empty()) loadRunConfig(a.config, opts);
  if (a.reference != -2) opts.filter.tags.reference_id = a.reference;
  opts.out_dir = a.out;
  opts.imu_rate_output = a.imu_rate;
  opts.check_extrinsics = !a.no_extrinsic_check;
  opts.detect_only = a.detect_only;
  if (!a.map.empty()) {
    opts.map_prior = loadTagMap(a.map);
    opts.map_mode = a.map_fixed ? MapPriorMode::Fixed : MapPriorMode::WithCovariance;
  }
  if (!(a.max_imu_gap_s > 0.0 && a.max_imu_gap_s <= 10.0))
    throw ConfigError("--max-imu-gap must be in (0, 10] s, got " + std::to_string(a.max_imu_gap_s));
  SourceOptions so;
  so.max_imu_gap_s = a.max_imu_gap_s;
  so.calibration = commandLineCalibration(a.calib, a.imu_calib, a.source);
  if (a.mono) so.max_cameras = 1;
  OpenedSource src = openSource(a.source, so, a.topics);
  std::cerr << "tagvio run: " << src.source->describe() << "\n";
  // replayed corners need no detector: say so when the config sets one up
  if (dynamic_cast<CornerCsvSource*>(src.source.get()) && !a.config.empty()) {
    const YAML::Node root = YAML::LoadFile(a.config);
    if (root.IsMap() && root["detector"])
      std::cerr << "tagvio run: " << a.config << ":" << root["detector"].Mark().line
                << ": the detector section is not used: this recording gives the tag corners\n";
  }
  // the printed tags (family, sizes) are known to the user, like a calibration: a simulated scene states them, so
  // use them, the sizes unless the config gives per-id sizes
  if (!src.gt_tags.empty() && !a.no_scene_tags) applySceneTags(src.gt_tags, opts, "run");
  RunResult r;
  if (a.detect_only) {
    opts.keep_history = false;
    src.dropTruth();
    r = runEstimator(*src.source, opts);
    const auto& c = r.counters;
    std::cout << "frames " << c.frames << ", with detections " << c.frames_with_detections << ", detections "
              << c.detections << " (detection only, no filter)\n";
    std::cout << "time: detection " << r.time_detect_s << " s, total " << r.time_total_s << " s, "
              << (r.time_total_s > 0 ? c.frames / r.time_total_s : 0.0) << " frames/s\n";
    if (!a.out.empty()) std::cout << "outputs in " << a.out << "\n";
    return finish(r, a.out);
  }
  std::optional<RealValidation> real;
  std::optional<eval::LiveEvaluation> live;
  auto* corners = dynamic_cast<CornerCsvSource*>(src.source.get());
  if (corners && !corners->hasBoard() && opts.filter.tags.sizes.empty()) {
    // corners from `tagvio detect`: their rows carry the printed sizes
    opts.filter.tags.sizes = corners->tagSizes();
    std::cerr << "tagvio run: tag sizes of " << opts.filter.tags.sizes.size() << " tags taken from the corner files\n";
  }
  if (corners && corners->hasBoard() && !a.no_eval) {
    // a recording of a known AprilGrid: run with the map unknown, then compare with the board
    real = runRealValidation(*corners, opts, {}, &r);
    if (real->diverged()) throw RuntimeFailure("estimator failed: " + real->failure);
  } else {
    // evaluated while it runs, keeping nothing it has passed: memory stays flat over a run of any length
    opts.keep_history = false;
    if (a.no_eval || src.gt_tags.empty()) src.dropTruth();
    else {
      live.emplace(src.truth, src.gt_tags);
      opts.on_state = [&live](const EstState& e, int reference_tag) { live->addEstimate(e, reference_tag); };
      opts.on_frame = [&live](const TagEkf&, int64_t t_ns) { live->advance(t_ns); };
    }
    r = runEstimator(*src.source, opts);
  }
  const auto& c = r.counters;
  std::cout << "frames " << c.frames << ", with detections " << c.frames_with_detections << ", detections "
            << c.detections << ", tags " << r.map.tags.size() << ", gated outliers " << c.outliers_gated
            << ", re-initialisations " << c.reinitialisations << ", mean NIS " << r.meanNis() << " (8 rows)\n";
  std::cout << r.startupReport(opts.filter) << "\n";
  if (r.extrinsic_rotation_deg >= 0) {
    char settled[64] = "";
    if (r.extrinsic_check_settled_s >= 0)
      std::snprintf(settled, sizeof settled, " (settled %.1f s after the first frame)", r.extrinsic_check_settled_s);
    std::printf("camera-IMU rotation check: the data put it %.2f +- %.2f deg from the calibration's%s\n",
                r.extrinsic_rotation_deg, r.extrinsic_rotation_sigma_deg, settled);
  }
  if (r.time_lag.valid || r.size_scale.valid || r.imu_noise.valid) {
    // the health checks' measurements of the settings (summary.json: time_lag, tag_size_scale, imu_noise, health)
    std::string line = "health:";
    char b[160];
    if (r.time_lag.valid) {
      std::snprintf(b, sizeof b, " images %.1f +- %.1f ms behind their stamps (vision vs gyro rates);",
                    1e3 * r.time_lag.lag_s, 1e3 * r.time_lag.sigma_s);
      line += b;
    }
    if (r.size_scale.valid) {
      std::snprintf(b, sizeof b, " tags %.3f +- %.3f times their configured size (vision vs accelerometer);",
                    r.size_scale.scale, r.size_scale.sigma);
      line += b;
    }
    if (r.imu_noise.valid) {
      const double k = opts.filter.imu.noise_scale;
      std::snprintf(b, sizeof b, " IMU white noise %.2f (gyro) and %.2f (accel) times the configured (its samples);",
                    r.imu_noise.gyro_density / (k * src.source->calibration().imu.gyro_noise),
                    r.imu_noise.accel_density / (k * src.source->calibration().imu.accel_noise));
      line += b;
    }
    line.pop_back();
    std::cout << line << "\n";
  }
  for (const std::string& w : r.warnings()) std::cout << w << "\n";
  if (opts.filter.corner_noise.estimate_scale)
    std::cout << "corner noise (scale auto): the model scaled by " << c.corner_noise_scale << " at the end; at the start "
              << c.corner_noise_px << " px single-tag PnP residual over " << c.corner_noise_views << " views\n";
  if (r.final_state) {
    // the online calibration at the end, against the calibration it started from
    const FilterState& f = *r.final_state;
    const Calibration& cal = src.source->calibration();
    if (f.extrinsics_cov.size() > 0) {
      // the estimate against the calibration: rotation angle, translation difference, with their sigmas
      const Vec3 dth = logQuat(cal.T_imu_cam.q.conjugate() * f.T_imu_cam.q);
      const Vec3 dp = 1e3 * (f.T_imu_cam.p - cal.T_imu_cam.p);
      const Vec3 sp = 1e3 * f.extrinsics_cov.diagonal().head<3>().cwiseSqrt();
      const double sth = std::sqrt(f.extrinsics_cov.diagonal().tail<3>().sum() / 3.0) * 180.0 / M_PI;
      char b[320];
      std::snprintf(b, sizeof b,
                    "online extrinsics: T_imu_cam rotated %.3f deg from the calibration's (sigma %.3f deg per axis), "
                    "translated [%.2f %.2f %.2f] +- [%.2f %.2f %.2f] mm\n",
                    dth.norm() * 180.0 / M_PI, sth, dp.x(), dp.y(), dp.z(), sp.x(), sp.y(), sp.z());
      std::cout << b;
    }
    if (f.intrinsics_sigma.size() > 0) {
      const Eigen::VectorXd k = f.camera.intrinsics(), k0 = cal.camera.intrinsics();
      const char* names[] = {"fx", "fy", "cx", "cy"};
      std::cout << "online intrinsics (estimate +- sigma, calibration):";
      for (int i = 0; i < k.size(); ++i)
        std::cout << (i ? ", " : " ") << (i < 4 ? std::string(names[i]) : "d" + std::to_string(i - 4)) << " " << k(i)
                  << " +- " << f.intrinsics_sigma(i) << " (" << k0(i) << ")";
      std::cout << "\n";
    }
    if (f.time_offset_sigma_s >= 0.0)
      std::cout << "online time shift: " << f.time_offset_s * 1e3 << " +- " << f.time_offset_sigma_s * 1e3
                << " ms (calibration " << cal.timeshift_cam_imu * 1e3 << " ms)\n";
    if (f.tag_scale_sigma >= 0.0)
      std::cout << "online tag size: " << f.tag_scale << " +- " << f.tag_scale_sigma
                << " times the configured sizes (tags.yaml holds the estimated sizes)\n";
  }
  std::cout << "time: detection " << r.time_detect_s << " s (its own thread, a frame ahead), filter "
            << r.time_filter_s << " s, waiting for detections " << r.time_wait_detection_s << " s, total "
            << r.time_total_s << " s, " << (r.time_total_s > 0 ? c.frames / r.time_total_s : 0.0) << " frames/s\n";
  if (real) std::cout << formatRealValidation(*real);
  else if (live) printAccuracy(src, r, live->finish(), std::cout);
  if (!a.out.empty()) std::cout << "outputs in " << a.out << "\n";
  return finish(r, a.out);
}

}  // namespace

void addRunCommand(CLI::App& app, Action& action) {
  auto args = std::make_shared<RunArgs>();
  auto* sub = app.add_subcommand("run", "Run the estimator on a source and write its outputs");
  sub->add_option("source", args->source,
                  "EuRoC/ASL folder (with mav0/), ROS 1 bag (.bag), corner-CSV folder (imu0.csv + cam0/<ts>.csv), or an in-process "
                  "simulation 'sim:scene=scenes/table.xml,motion=handheld,duration=60,seed=1[,measurement=1,"
                  "noise_px=0.5,exposure=0.01,subframes=8,occluded=0.2,dropped=0.05,read_noise=2,offset=12.5,supersample=2,"
                  "msaa=4,optics_blur=0.8,fovy=55.4,focal_error=0.01,time_offset=0.005]' (fovy: centred pinhole instead of the "
                  "EuRoC cam0 intrinsics; focal_error: the calibration handed to the estimator has fx, fy that much "
                  "too large; time_offset: images are taken that long after their stamps [s]; profile=vi_sensor: the real VI-Sensor's "
                  "image formation (keys after it override its values); calib_error=1: a Kalibr-typical calibration error drawn from the seed; stereo=1: EuRoC's cam1 beside cam0, both feeding the filter; faults: extrinsic_error_deg=2 (the calibration's "
                  "camera turned about its y axis), spike_at=10 (50 g for 5 ms on IMU x), dropout_at=10 (0.5 s without "
                  "IMU), bad_stamp_at=10 (one frame stamped 30 ms late), moved_tag=ID,moved_at=10 (moved 5 cm), "
                  "duplicate_of=ID,duplicate_as=ID2 (one id at two places); times in s from the start, tag faults with "
                  "measurement=1)")
      ->required();
  sub->add_option("--calib", args->calib,
                  "Kalibr camchain-imucam.yaml (cam0, cam1, ...) to use instead of the recording's own calibration (a ROS bag has "
                  "none: without --calib it is read from mav0/cam0/sensor.yaml and mav0/imu0/sensor.yaml beside the bag)");
  sub->add_option("--imu", args->imu_calib, "Kalibr imu.yaml with the IMU noise and rate, with --calib");
  sub->add_flag("--mono", args->mono,
                "cam0 only (default: every camera the recording has, cam0, cam1, ..., feeding one filter)");
  sub->add_option("--image-topic", args->topics.image, "ROS bag: the sensor_msgs/Image (or CompressedImage) topic")
      ->capture_default_str();
  sub->add_option("--imu-topic", args->topics.imu, "ROS bag: the sensor_msgs/Imu topic")->capture_default_str();
  sub->add_option("--config", args->config, "YAML config with `filter:` and `detector:` sections (config/vi_sensor.yaml)");
  sub->add_option("--out", args->out, "output folder (trajectory.tum, states.csv, tags.yaml, summary.json, ...)");
  sub->add_flag("--force", args->force, "write into a non-empty --out, removing an earlier run's outputs first");
  sub->add_option("--max-imu-gap", args->max_imu_gap_s,
                  "longest interval between IMU samples a recording may have [s]; a longer gap is refused");
  sub->add_option("--map", args->map, "known tag map (tags.yaml) to localise against");
  sub->add_flag("--map-fixed", args->map_fixed, "treat the --map poses as exact (default: use their covariance)");
  sub->add_flag("--imu-rate", args->imu_rate, "also write imu_rate.csv, the low-latency IMU-rate estimate");
  sub->add_option("--reference-tag", args->reference, "id of the tag defining the workspace frame (-1: first seen)");
  sub->add_flag("--no-scene-tags", args->no_scene_tags,
                "do not take the tag family and sizes from a simulated scene's description (use the config's)");
  sub->add_flag("--no-eval", args->no_eval, "do not print accuracy even when ground truth is available");
  sub->add_flag("--no-extrinsic-check", args->no_extrinsic_check,
                "skip the camera-IMU rotation check (a second filter that estimates the extrinsics beside the first "
                "until it has settled, at 0.05 deg: it doubles the filter's cost for those first seconds)");
  sub->add_flag("--detect-only", args->detect_only,
                "read and detect only, no filter (frames.csv, summary.json): the throughput a run can reach at most");
  sub->callback([&action, args] { action = [args] { return runMain(*args); }; });
}

}  // namespace tagvio::cli
