#pragma once
/// @file online_metrics.hpp
/// The metrics of evaluation.hpp accumulated while a run goes, in memory that does not grow with its length:
/// `tagvio run` evaluates a simulated hour this way. The numbers are those of evaluate() with Alignment::None
/// (evaluate() itself is built on OnlineMetrics).
#include <cmath>
#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <vector>

#include "tagvio/core/states.hpp"
#include "tagvio/core/tag_map.hpp"
#include "tagvio/eval/evaluation.hpp"

namespace tagvio::eval {

/// Ground truth as a source yields it (world frame, increasing time), consumed from the front: samples before the
/// oldest time still wanted are dropped (dropBefore), the rest are interpolated like interpolate().
class GroundTruthStream {
 public:
  void push(const GtState& s);   ///< throws InputError if not later than the last sample
  bool empty() const { return samples_.empty(); }
  size_t size() const { return samples_.size(); }
  int64_t lastTime() const { return samples_.back().t_ns; }   ///< requires !empty()
  /// Ground truth at t (linear / slerp between the samples around it); nullopt outside the samples held.
  std::optional<GtState> at(int64_t t_ns) const;
  /// Drop the samples that no time >= t_ns needs (keeps the last one at or before t_ns).
  void dropBefore(int64_t t_ns);
  std::vector<GtState> samples() const { return {samples_.begin(), samples_.end()}; }

 private:
  std::deque<GtState> samples_;
};

/// Metrics from (estimate, ground truth in ref) pairs given in time order. Holds running sums; the relative pose
/// error keeps the poses of the last rpe distance travelled only; the per-step rows only with keep_rows.
class OnlineMetrics {
 public:
  explicit OnlineMetrics(const std::vector<double>& rpe_distances = {0.5, 1.0, 2.0}, bool keep_rows = false);
  void add(const EstState& e, const GtState& g_ref);
  Metrics metrics() const;   ///< the trajectory part of Metrics (tags: evaluateTags)

 private:
  struct Open {
    double travelled;
    Pose est, gt;
  };
  struct Rpe {
    double distance;
    std::deque<Open> open;   // starts still waiting for the path to reach their distance
    double sum_p = 0, sum_r = 0;
    long n = 0;
  };
  struct Mean {
    double sum = 0;
    long n = 0;
    void add(double x) {
      if (!std::isfinite(x)) return;
      sum += x;
      ++n;
    }
  };
  bool keep_rows_;
  std::vector<Rpe> rpe_;
  long n_ = 0, n_vel_ = 0, n_rate_ = 0;
  double sp_ = 0, sr_ = 0, sv_ = 0, sw_ = 0, pos_max_ = 0, travelled_ = 0;
  Mean nees_pose_, nees_pos_, nees_rot_, nees_vel_;
  std::optional<Vec3> last_gt_p_;
  std::vector<ErrorRow> rows_;
};

/// A run evaluated as it goes: ground truth in the world frame arrives through truth() as the source yields it,
/// estimates in the reference tag's frame through addEstimate() as the filter makes them. Each estimate is matched
/// once the ground truth has passed its time; samples no estimate can need any more are dropped, so memory stays
/// flat (while no estimate waits, the truth from `horizon_s` before the latest frame on is kept: a frame's estimate
/// is never older).
class LiveEvaluation {
 public:
  LiveEvaluation(std::shared_ptr<GroundTruthStream> truth, std::vector<TagPose> gt_tags_world, double horizon_s = 5.0);
  /// An estimate made in the frame of `reference_tag` (a tag of gt_tags_world, else it is not evaluated).
  void addEstimate(const EstState& e, int reference_tag);
  /// Call after every frame (IMU-clock time t_ns): matches what it can and drops what is no longer needed.
  void advance(int64_t frame_t_ns);
  /// After the run: the trajectory metrics (n = 0 if nothing could be compared).
  Metrics finish();

 private:
  void match();   // every pending estimate the ground truth has passed
  std::shared_ptr<GroundTruthStream> truth_;
  std::vector<TagPose> tags_;
  int64_t horizon_ns_;
  std::deque<std::pair<EstState, Pose>> pending_;   // estimate, T_world_ref of its reference tag
  OnlineMetrics metrics_;
};

}  // namespace tagvio::eval
