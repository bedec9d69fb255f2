#include "refine_report.hpp"

#include <cmath>
#include <cstdio>
#include <iostream>
#include <sstream>

#include "tagvio/eval/evaluation.hpp"

namespace tagvio::cli {

batch::RefineOptions refineOptions(const RunOptions& opts, bool progress) {
  batch::RefineOptions o = batch::refineOptionsFor(opts.filter);
  if (progress) o.progress = [](const std::string& line) { std::cerr << "tagvio " << line << "\n"; };
  return o;
}

std::vector<BoardPnpFrame> boardPnpOfRecording(const batch::RefineInput& in, const CornerCsvSource& board) {
  std::vector<RecordedFrame> frames;
  for (const auto& f : in.frames) {
    RecordedFrame r;
    r.t_ns = f.t_ns;
    for (const auto& d : f.detections)
      if (d.camera == 0) r.detections.push_back(d);
    frames.push_back(std::move(r));
  }
  return boardPnp(frames, board.boardCorners(), in.calib.camera, {});
}

BoardFigures boardFigures(const TagMap& map, const std::vector<EstState>& trajectory, const CornerCsvSource& board,
                          const std::vector<BoardPnpFrame>& pnp, const Pose& T_imu_cam) {
  BoardFigures b;
  b.map = alignMapToBoard(map, board.boardTagPoses());
  b.trajectory = compareTrajectory(trajectory, b.map.T_board_ref, T_imu_cam, pnp);
  return b;
}

std::optional<TruthFigures> truthFigures(const OpenedSource& src, const TagMap& map, const std::vector<EstState>& traj) {
  const TagPose* ref = nullptr;
  for (const auto& t : src.gt_tags)
    if (t.id == map.reference_tag) ref = &t;
  if (!ref || src.truth->empty()) return std::nullopt;
  const auto gt_ref = eval::toReferenceFrame(src.truth->samples(), ref->T);
  eval::Metrics m = eval::evaluate(traj, gt_ref, eval::Alignment::None, {});
  eval::evaluateTags(eval::tagPoses(map), src.gt_tags, map.reference_tag, m);
  TruthFigures f;
  f.ate_pos_rms_m = m.ate_pos_rmse;
  f.ate_rot_rms_deg = m.ate_rot_rmse_deg;
  double p2 = 0, r2 = 0, nees = 0;
  for (const auto& t : m.tags) {
    p2 += t.e.head<3>().squaredNorm();
    r2 += t.e.tail<3>().squaredNorm();
    nees += t.nees;
    f.nees_per_tag.emplace_back(t.id, t.nees);
  }
  f.tags = static_cast<int>(m.tags.size());
  if (f.tags > 0) {
    f.tag_pos_rms_m = std::sqrt(p2 / f.tags);
    f.tag_rot_rms_deg = std::sqrt(r2 / f.tags) * 180.0 / M_PI;
    f.tag_nees = nees / f.tags;
  }
  return f;
}

std::string formatRefineReport(const batch::RefineResult& r, double total_s) {
  char buf[512];
  std::ostringstream os;
  auto line = [&](const char* fmt, auto... args) {
    std::snprintf(buf, sizeof buf, fmt, args...);
    os << buf << "\n";
  };
  line("refine: %d keyframes, %d tags (%d not in any keyframe, kept), %d frames in the trajectory", r.keyframes,
       static_cast<int>(r.map.tags.size()), r.tags_fixed, r.frames);
  if (!r.tags_reseeded.empty()) {
    std::string ids;
    for (int id : r.tags_reseeded) ids += " " + std::to_string(id);
    line("  re-seeded              %zu tag(s) whose start most of their views contradicted:%s", r.tags_reseeded.size(),
         ids.c_str());
  }
  if (!r.tags_added.empty()) {
    std::string ids;
    for (int id : r.tags_added) ids += " " + std::to_string(id);
    line("  added                  %zu tag(s) the initial map lacked:%s", r.tags_added.size(), ids.c_str());
  }
  line("  corner sigma measured  %.3f px per coordinate at rest, + %.3f px per rad/s", r.sigma_px, r.sigma_px_per_radps);
  line("  keyframe solve         cost %.6g -> %.6g, %d iterations (%s)", r.cost_initial, r.cost_final, r.iterations,
       r.termination.c_str());
  auto res = [&](const char* name, const batch::ResidualStats& s) {
    line("  %-22s %ld views: RMS %.3f px per coordinate, corner |r| median %.3f p90 %.3f max %.2f px, %ld beyond "
         "the Huber threshold",
         name, s.views, s.rms_px, s.median_px, s.p90_px, s.max_px, s.downweighted);
  };
  res("residuals before", r.initial_residuals);
  res("residuals after", r.final_residuals);
  res("trajectory residuals", r.trajectory_residuals);
  line("  IMU factors            mean whitened chi2 %.2f per factor (15 rows)", r.imu_chi2_per_factor);
  line("  time                   keyframes %.1f s, covariance %.1f s, trajectory %.1f s, total %.1f s",
       r.time_keyframes_s, r.time_covariance_s, r.time_trajectory_s, total_s);
  return os.str();
}

}  // namespace tagvio::cli
