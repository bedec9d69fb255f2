#pragma once
/// @file refine_report.hpp
/// The batch refinement (batch/refine.hpp) as `tagvio refine` and `tagvio validate` use it: options from a run's
/// configuration, and its map and trajectory against what the recording knows (a board, a simulation's truth).
#include <optional>
#include <string>
#include <vector>

#include "run_common.hpp"
#include "tagvio/batch/refine.hpp"
#include "tagvio/eval/real_eval.hpp"
#include "tagvio/pipeline.hpp"

namespace tagvio::cli {

/// The refinement's options for a run configured by `opts` (its corner bias), with progress lines on stderr.
batch::RefineOptions refineOptions(const RunOptions& opts, bool progress);

/// A map and trajectory against a board recording's board (one SE(3) alignment) and its per-frame board PnP.
struct BoardFigures {
  MapAlignment map;
  TrajectoryAgreement trajectory;
};
/// `pnp`: boardPnp of the recording's frames (boardPnpOfRecording).
BoardFigures boardFigures(const TagMap& map, const std::vector<EstState>& trajectory, const CornerCsvSource& board,
                          const std::vector<BoardPnpFrame>& pnp, const Pose& T_imu_cam);
std::vector<BoardPnpFrame> boardPnpOfRecording(const batch::RefineInput& in, const CornerCsvSource& board);

/// Errors against a simulation's ground truth.
struct TruthFigures {
  int tags = 0;
  double tag_pos_rms_m = 0, tag_rot_rms_deg = 0, tag_nees = 0;  ///< tag NEES: mean over tags (6 dof)
  double ate_pos_rms_m = 0, ate_rot_rms_deg = 0;
  std::vector<std::pair<int, double>> nees_per_tag;  ///< (id, NEES) of every tag but the reference
};
std::optional<TruthFigures> truthFigures(const OpenedSource& src, const TagMap& map, const std::vector<EstState>& traj);

/// The refinement's report: its solve, its residuals, and the figures against the filter's.
std::string formatRefineReport(const batch::RefineResult& r, double total_s);

}  // namespace tagvio::cli
