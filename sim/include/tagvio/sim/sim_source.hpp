#pragma once
/// @file sim_source.hpp
/// The in-process simulation as a tagvio::SensorSource: the same events an EuRoC folder written by
/// `tagvio simulate` would give (IMU samples, camera frames on the camera clock, dropped frames absent), with no
/// files written. Ground truth never goes through next(): a caller that evaluates registers a truth sink and
/// receives every SimEvent (with its truth) before the stripped event is returned.
///
/// Measurement-level mode (SimConfig::render_images = false) skips rendering: each CameraFrame carries no
/// image and `detections` made of the ground-truth corners of every tag fully in view (all 4 corners in front of
/// the camera and inside the image, tag face towards the camera), projected with the camera model, plus seeded
/// Gaussian pixel noise of SimConfig::detection_noise_px — for fast Monte Carlo runs. Dropped frames are absent as
/// in image mode; in an occluded frame (StressConfig::occluded_fraction) one tag in view loses its detection.
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "tagvio/core/states.hpp"
#include "tagvio/core/sensor.hpp"
#include "tagvio/sim/simulator.hpp"

namespace tagvio::sim {

class SimSource : public SensorSource {
 public:
  /// Called with every simulator event (truth included), in order, before next() returns its stripped form.
  using TruthSink = std::function<void(const SimEvent&)>;

  /// Builds the Simulator (throws what Simulator's constructor throws).
  explicit SimSource(SimConfig cfg, TruthSink truth = {});
  explicit SimSource(std::unique_ptr<Simulator> sim, TruthSink truth = {});
  ~SimSource() override;

  const Calibration& calibration() const override;
  std::optional<SensorEvent> next() override;
  std::string describe() const override;
  /// IMU samples + delivered frames.
  long sizeHint() const override;

  void setTruthSink(TruthSink truth) { truth_ = std::move(truth); }
  /// The generator (ground truth accessible: for evaluation code, not for estimators).
  const Simulator& simulator() const { return *sim_; }

 private:
  std::unique_ptr<Simulator> sim_;
  TruthSink truth_;
};

/// A truth sink that gives every IMU sample's ground truth (world frame) to `sink`, for evaluation.
SimSource::TruthSink groundTruthRecorder(std::function<void(const GtState&)> sink);
/// A truth sink that appends every IMU sample's ground truth (world frame) to `out`.
SimSource::TruthSink groundTruthRecorder(std::shared_ptr<std::vector<GtState>> out);

/// The scene's tags as ground-truth tag poses (T_world_tag) for evaluation.
std::vector<TagPose> groundTruthTags(const Simulator& sim);

/// The stripped sensor event of a simulator event; nullopt for a dropped frame.
std::optional<SensorEvent> toSensorEvent(const SimEvent& e);

}  // namespace tagvio::sim
