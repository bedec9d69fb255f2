#pragma once
/// @file run_common.hpp
/// Opening a source from a command-line spec, and printing accuracy when ground truth is at hand.
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include "tagvio/eval/evaluation.hpp"
#include "tagvio/pipeline.hpp"
#include "tagvio/core/sensor.hpp"
#include "tagvio/io/sources.hpp"
#include "tagvio/sim/simulator.hpp"

namespace tagvio::cli {

/// A source and, if the source is simulated, the ground truth it yields (filled while it runs).
struct OpenedSource {
  std::unique_ptr<SensorSource> source;
  std::string kind;                         ///< "sim", "euroc", "corners"
  std::string path;                         ///< folder for file sources
  std::shared_ptr<std::vector<GtState>> gt = std::make_shared<std::vector<GtState>>();
  std::vector<TagPose> gt_tags;       ///< world frame
};

/// Parse `sim:key=value,...` into a SimConfig (throws ConfigError naming a bad key or value).
sim::SimConfig parseSimSpec(const std::string& spec);
/// Open "sim:...", an EuRoC folder or a corner-CSV folder. Throws InputError for anything else.
OpenedSource openSource(const std::string& spec, const SourceOptions& source_opts = {});
/// Print position/orientation/velocity and tag-map accuracy if ground truth is available; returns false if not.
bool printAccuracy(const OpenedSource& src, const RunResult& r, std::ostream& os, eval::Metrics* out = nullptr);

}  // namespace tagvio::cli
