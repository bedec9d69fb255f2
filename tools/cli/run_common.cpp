#include "run_common.hpp"

#include <filesystem>
#include <functional>
#include <iostream>
#include <set>
#include <sstream>
#include <vector>

#include <CLI/CLI.hpp>

#include "tagvio/core/errors.hpp"
#include "tagvio/sim/camera_profile.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "tagvio/sim/sim_spec.hpp"
#include "tagvio/io/calibration_io.hpp"
#include "tagvio/io/rosbag_source.hpp"
#include "tagvio/io/sources.hpp"

namespace tagvio::cli {
namespace fs = std::filesystem;

namespace {
// the EuRoC folder that holds a bag's calibration and ground truth: the bag's own folder, if it has mav0/
std::string bagDataset(const std::string& bag) {
  const fs::path dir = fs::path(bag).parent_path();
  return fs::is_directory(dir / "mav0") ? (dir.empty() ? std::string(".") : dir.string()) : std::string();
}

// ground truth and true tags of an EuRoC folder, where it has them
void readDatasetTruth(const std::string& dir, OpenedSource& o) {
  if (fs::exists(dir + "/mav0/state_groundtruth_estimate0/data.csv"))
    for (const GtState& g : eval::readEurocGroundTruth(dir)) o.truth->push(g);
  if (fs::exists(dir + "/mav0/tags_groundtruth/data.csv")) o.gt_tags = eval::readTagsGroundTruth(dir);
}
}  // namespace

std::optional<Calibration> commandLineCalibration(const std::string& camchain, const std::string& imu_yaml,
                                                  const std::string& source) {
  if (camchain.empty()) {
    if (!imu_yaml.empty()) throw ConfigError("--imu needs --calib (the camera-IMU calibration it completes)");
    return std::nullopt;
  }
  ImuNoise imu;
  if (!imu_yaml.empty()) {
    imu = readKalibrImuYaml(imu_yaml);
  } else {
    // the IMU noise of the recording's own files, if it has them
    const std::string dir = isRosbag(source) ? bagDataset(source) : source;
    const fs::path cam = fs::path(dir) / "mav0" / "cam0" / "sensor.yaml", imu0 = fs::path(dir) / "mav0" / "imu0" / "sensor.yaml";
    // (a corner-CSV recording keeps them as cam0_sensor.yaml and imu0_sensor.yaml)
    const fs::path cam_csv = fs::path(dir) / "cam0_sensor.yaml", imu_csv = fs::path(dir) / "imu0_sensor.yaml";
    if (!dir.empty() && fs::exists(cam) && fs::exists(imu0)) imu = readEurocCalibration(cam.string(), imu0.string()).imu;
    else if (!dir.empty() && fs::exists(cam_csv) && fs::exists(imu_csv))
      imu = readEurocCalibration(cam_csv.string(), imu_csv.string()).imu;
    else
      std::cerr << "tagvio: IMU noise and rate: the defaults (ADIS16448 at " << imu.rate_hz
                << " Hz); give the Kalibr imu.yaml with --imu\n";
  }
  return readKalibrCamchain(camchain, imu);
}

OpenedSource openSource(const std::string& spec, const SourceOptions& source_opts, const BagTopics& topics) {
  OpenedSource o;
  if (spec.rfind("sim:", 0) == 0) {
    o.kind = "sim";
    auto truth = o.truth;
    sim::SimConfig cfg = sim::parseSimSpec(spec);
    if (source_opts.max_cameras > 0 && cfg.extra_cameras.size() + 1 > static_cast<size_t>(source_opts.max_cameras))
      cfg.extra_cameras.resize(static_cast<size_t>(source_opts.max_cameras - 1));
    auto src = std::make_unique<sim::SimSource>(cfg,
                                                sim::groundTruthRecorder([truth](const GtState& g) { truth->push(g); }));
    o.gt_tags = sim::groundTruthTags(src->simulator());
    o.source = std::move(src);
    return o;
  }
  if (isRosbag(spec)) {
    // calibration (and ground truth) from the EuRoC folder the bag sits in, unless --calib gives it
    if (!fs::is_regular_file(spec)) throw InputError(spec, 0, "no such ROS bag");
    o.kind = "bag";
    o.path = spec;
    SourceOptions so = source_opts;
    const std::string dir = bagDataset(spec);
    if (!so.calibration && !dir.empty() && fs::exists(dir + "/mav0/cam0/sensor.yaml")) {
      // the folder's cameras (cam1, ... from their sensor.yaml), whose topics the bag source then looks for
      const std::string mav0 = dir + "/mav0", imu_yaml = mav0 + "/imu0/sensor.yaml";
      Calibration c = readEurocCalibration(mav0 + "/cam0/sensor.yaml", imu_yaml);
      SourceOptions folder = so;
      recordingCameras(mav0, [&](int k) { return mav0 + "/cam" + std::to_string(k) + "/sensor.yaml"; }, imu_yaml,
                       folder, c);
      so.calibration = c;
    }
    o.source = std::make_unique<RosbagSource>(spec, so, topics);
    if (!dir.empty()) readDatasetTruth(dir, o);
    return o;
  }
  if (!fs::is_directory(spec)) throw InputError(spec, 0, "source is neither 'sim:...', a ROS bag (.bag) nor a folder");
  o.path = spec;
  if (fs::is_directory(spec + "/mav0")) {
    o.kind = "euroc";
    o.source = std::make_unique<EurocSource>(spec, source_opts);
    readDatasetTruth(spec, o);
    return o;
  }
  if (fs::exists(spec + "/imu0.csv") && fs::is_directory(spec + "/cam0")) {
    o.kind = "corners";
    o.source = std::make_unique<CornerCsvSource>(spec, source_opts);
    return o;
  }
  if (fs::is_directory(spec + "/mav0.partial"))
    throw InputError(spec, 0, "the simulation writing this folder did not finish (mav0.partial, no mav0/); simulate it again");
  throw InputError(spec, 0, "folder is not an EuRoC dataset (no mav0/) nor a corner-CSV recording (imu0.csv + cam0/)");
}

void OpenedSource::dropTruth() {
  if (auto* sim = dynamic_cast<sim::SimSource*>(source.get())) sim->setTruthSink({});
  truth = std::make_shared<eval::GroundTruthStream>();
}

void applySceneTags(const std::vector<TagPose>& tags, RunOptions& opts, const std::string& command) {
  std::set<std::string> families;
  for (const auto& t : tags)
    if (!t.family.empty()) families.insert(t.family);
  if (families.size() == 1 && *families.begin() != opts.detector.family) {
    std::cerr << "tagvio " << command << ": detector family " << *families.begin() << " taken from the scene description (the "
              << "configuration names " << opts.detector.family << ")\n";
    opts.detector.family = *families.begin();
  } else if (families.size() > 1) {
    std::cerr << "tagvio " << command << ": the scene has tags of " << families.size() << " families; the detector reads "
              << opts.detector.family << " only\n";
  }
  if (opts.filter.tags.sizes.empty()) {
    for (const auto& t : tags) opts.filter.tags.sizes[t.id] = t.size;
    std::cerr << "tagvio " << command << ": tag sizes of " << tags.size() << " tags taken from the scene description\n";
  }
}

bool printAccuracy(const OpenedSource& src, const RunResult& r, std::ostream& os) {
  if (src.truth->empty() || src.gt_tags.empty() || r.reference_tag < 0) return false;
  const TagPose* ref = nullptr;
  for (const auto& t : src.gt_tags)
    if (t.id == r.reference_tag) ref = &t;
  if (!ref) return false;
  return printAccuracy(src, r, eval::evaluate(r.states, eval::toReferenceFrame(src.truth->samples(), ref->T)), os);
}

bool printAccuracy(const OpenedSource& src, const RunResult& r, eval::Metrics m, std::ostream& os) {
  if (m.n == 0 || src.gt_tags.empty() || r.reference_tag < 0) return false;
  eval::evaluateTags(eval::tagPoses(r.map), src.gt_tags, r.reference_tag, m);
  os << "accuracy against ground truth (reference tag " << r.reference_tag << ", no alignment):\n"
     << eval::formatMetrics(m);
  return true;
}

void applyCameraProfileUnderOptions(const CLI::App& sub, const std::string& profile, sim::StressConfig& s,
                                    sim::RenderOptions& r) {
  const sim::StressConfig gs = s;
  const sim::RenderOptions gr = r;
  sim::SimConfig c;
  c.stress = s;
  c.render = r;
  sim::applyCameraProfile(profile, c);
  s = c.stress;
  r = c.render;
  const std::pair<const char*, std::function<void()>> explicit_options[] = {
      {"--supersample", [&] { r.supersample = gr.supersample; }},
      {"--optics-blur", [&] { r.optics_blur_px = gr.optics_blur_px; }},
      {"--exposure", [&] { s.exposure_s = gs.exposure_s; }},
      {"--blur-subframes", [&] { s.blur_subframes = gs.blur_subframes; }},
      {"--subframes", [&] { s.blur_subframes = gs.blur_subframes; }},
      {"--read-noise", [&] { s.read_noise_dn = gs.read_noise_dn; }},
      {"--shot-gain", [&] { s.shot_noise_gain = gs.shot_noise_gain; }},
      {"--exposure-scale", [&] { s.exposure_scale = gs.exposure_scale; }},
      {"--vignetting", [&] { s.vignetting_a2 = gs.vignetting_a2; s.vignetting_a4 = gs.vignetting_a4; }},
      {"--black-level", [&] { s.black_level_dn = gs.black_level_dn; }},
  };
  for (const auto& [name, keep] : explicit_options) {
    const CLI::Option* o = sub.get_option_no_throw(name);
    if (o && o->count() > 0) keep();
  }
}

void prepareOutDir(const std::string& out, bool force, const std::vector<std::string>& outputs,
                   const std::string& command) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::exists(out, ec)) return;
  if (!fs::is_directory(out, ec)) throw InputError(out, 0, "--out exists and is not a folder");
  if (fs::directory_iterator(out, ec) == fs::directory_iterator()) return;
  if (!force)
    throw InputError(out, 0, "--out is not empty (use --force to replace the outputs of an earlier " + command + ")");
  for (const std::string& name : outputs) {
    fs::remove(fs::path(out) / name, ec);
    if (ec) throw RuntimeFailure("cannot remove " + (fs::path(out) / name).string() + ": " + ec.message());
  }
}

}  // namespace tagvio::cli
