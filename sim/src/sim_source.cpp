#include "tagvio/sim/sim_source.hpp"

#include <utility>

#include "tagvio/core/errors.hpp"

namespace tagvio::sim {

std::optional<SensorEvent> toSensorEvent(const SimEvent& e) {
  if (const auto* imu = std::get_if<SimImu>(&e)) {
    if (imu->dropped) return std::nullopt;
    return SensorEvent(imu->measured);
  }
  const auto& f = std::get<SimFrame>(e);
  if (f.dropped) return std::nullopt;
  // only what a camera delivers: stamp, image or detections; no pose
  CameraFrame c;
  c.t_ns = f.t_cam_ns;
  c.image = f.image;
  c.detections = f.detections;
  c.camera = f.camera;
  c.source_name = "sim frame " + std::to_string(f.index) + (f.camera > 0 ? " cam" + std::to_string(f.camera) : "");
  return SensorEvent(std::move(c));
}

SimSource::SimSource(SimConfig cfg, TruthSink truth)
    : sim_(std::make_unique<Simulator>(std::move(cfg))), truth_(std::move(truth)) {}

SimSource::SimSource(std::unique_ptr<Simulator> sim, TruthSink truth) : sim_(std::move(sim)), truth_(std::move(truth)) {
  if (!sim_) throw ConfigError("SimSource: null simulator");
}

SimSource::~SimSource() = default;

const Calibration& SimSource::calibration() const { return sim_->calibration(); }

std::optional<SensorEvent> SimSource::next() {
  // skip dropped frames and samples: a real sensor never delivers them
  while (auto e = sim_->next()) {
    if (truth_) truth_(*e);
    if (auto s = toSensorEvent(*e)) return s;
  }
  return std::nullopt;
}

std::string SimSource::describe() const { return "simulation " + sim_->describe(); }

long SimSource::sizeHint() const {
  return static_cast<long>(sim_->numImuSamples() + sim_->numDeliveredFrames() * sim_->numCameras());
}

SimSource::TruthSink groundTruthRecorder(std::shared_ptr<std::vector<GtState>> out) {
  return groundTruthRecorder([out](const GtState& g) { out->push_back(g); });
}

SimSource::TruthSink groundTruthRecorder(std::function<void(const GtState&)> sink) {
  return [sink = std::move(sink)](const SimEvent& e) {
    if (const auto* imu = std::get_if<SimImu>(&e)) {
      GtState g;
      g.t_ns = imu->truth.t_ns;
      g.T_world_imu = imu->truth.state.T_world_imu;
      g.v_world = imu->truth.state.v_world;
      g.omega_imu = imu->truth.state.omega_imu;
      g.bg = imu->truth.gyro_bias;
      g.ba = imu->truth.accel_bias;
      sink(g);
    }
  };
}

std::vector<TagPose> groundTruthTags(const Simulator& sim) {
  std::vector<TagPose> tags;
  for (const auto& t : sim.tags()) {
    TagPose tp;
    tp.id = t.id;
    tp.family = t.family;
    tp.size = t.size;
    tp.T = t.T_world_tag;
    tags.push_back(tp);
  }
  return tags;
}

}  // namespace tagvio::sim
