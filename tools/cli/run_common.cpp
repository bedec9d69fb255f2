#include "run_common.hpp"

#include <filesystem>
#include <sstream>
#include <vector>

#include "tagvio/core/errors.hpp"
#include "tagvio/sim/sim_source.hpp"
#include "tagvio/sim/sim_spec.hpp"
#include "tagvio/io/sources.hpp"

namespace tagvio::cli {
namespace fs = std::filesystem;

OpenedSource openSource(const std::string& spec, const SourceOptions& source_opts) {
  OpenedSource o;
  if (spec.rfind("sim:", 0) == 0) {
    o.kind = "sim";
    auto truth = o.truth;
    auto src = std::make_unique<sim::SimSource>(sim::parseSimSpec(spec),
                                                sim::groundTruthRecorder([truth](const GtState& g) { truth->push(g); }));
    o.gt_tags = sim::groundTruthTags(src->simulator());
    o.source = std::move(src);
    return o;
  }
  if (!fs::is_directory(spec)) throw InputError(spec, 0, "source is neither 'sim:...' nor a folder");
  o.path = spec;
  if (fs::is_directory(spec + "/mav0")) {
    o.kind = "euroc";
    o.source = std::make_unique<EurocSource>(spec, source_opts);
    if (fs::exists(spec + "/mav0/state_groundtruth_estimate0/data.csv"))
      for (const GtState& g : eval::readEurocGroundTruth(spec)) o.truth->push(g);
    if (fs::exists(spec + "/mav0/tags_groundtruth/data.csv")) o.gt_tags = eval::readTagsGroundTruth(spec);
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

}  // namespace tagvio::cli
