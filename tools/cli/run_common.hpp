#pragma once
/// @file run_common.hpp
/// Opening a source from a command-line spec, and printing accuracy when ground truth is at hand.
#include <memory>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "tagvio/eval/evaluation.hpp"
#include "tagvio/eval/online_metrics.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/core/sensor.hpp"
#include "tagvio/io/rosbag_source.hpp"
#include "tagvio/io/sources.hpp"
#include "tagvio/sim/simulator.hpp"

namespace CLI {
class App;
}

namespace tagvio::cli {

/// A source and its ground truth, if it has one: a simulation fills `truth` while it runs, an EuRoC folder with a
/// state_groundtruth_estimate0 has it all from the start.
struct OpenedSource {
  std::unique_ptr<SensorSource> source;
  std::string kind;                         ///< "sim", "euroc", "corners"
  std::string path;                         ///< folder for file sources
  std::shared_ptr<eval::GroundTruthStream> truth = std::make_shared<eval::GroundTruthStream>();
  std::vector<TagPose> gt_tags;       ///< world frame
  /// The simulation stops giving its ground truth (nothing accumulates in `truth`).
  void dropTruth();
};

/// Open "sim:...", a ROS 1 bag (`.bag`; its calibration, unless source_opts has one, and its ground truth from the
/// EuRoC folder it sits in), an EuRoC folder or a corner-CSV folder. Throws InputError for anything else.
OpenedSource openSource(const std::string& spec, const SourceOptions& source_opts = {}, const BagTopics& topics = {});
/// The calibration `--calib camchain-imucam.yaml [--imu imu.yaml]` gives (Kalibr), or none without --calib. Without
/// --imu the IMU noise comes from the recording's EuRoC imu0/sensor.yaml if it has one, else the defaults (a note).
std::optional<Calibration> commandLineCalibration(const std::string& camchain, const std::string& imu_yaml,
                                                  const std::string& source);
/// The scene's tag family (if it has one) and sizes (unless the config gives per-id sizes) into the options,
/// saying on stderr what changed (`tagvio <command>: ...`).
void applySceneTags(const std::vector<TagPose>& tags, RunOptions& opts, const std::string& command);
/// Print position/orientation/velocity and tag-map accuracy of a run that kept its history (RunOptions::keep_history)
/// if ground truth is available; returns false if not.
bool printAccuracy(const OpenedSource& src, const RunResult& r, std::ostream& os);
/// The same from trajectory metrics accumulated while the run went (eval::LiveEvaluation) and the run's map.
bool printAccuracy(const OpenedSource& src, const RunResult& r, eval::Metrics trajectory, std::ostream& os);

/// `--out` of a command that writes `outputs` (file names): a new or empty folder, or with `force` one whose earlier
/// outputs are removed (so no earlier file stays behind); `command` names it in the message. Throws InputError, or
/// RuntimeFailure when a file cannot be removed.
void prepareOutDir(const std::string& out, bool force, const std::vector<std::string>& outputs,
                   const std::string& command);

/// Apply camera profile `profile` (sim/camera_profile.hpp) to `stress` and `render`, keeping the values of the
/// render and stress options given explicitly on `sub`'s command line (--supersample, --optics-blur, --exposure,
/// --blur-subframes or --subframes, --read-noise, --shot-gain, --exposure-scale, --vignetting, --black-level, as far
/// as `sub` has them). Throws ConfigError on an unknown profile.
void applyCameraProfileUnderOptions(const CLI::App& sub, const std::string& profile, sim::StressConfig& stress,
                                    sim::RenderOptions& render);

}  // namespace tagvio::cli
