#pragma once
/// @file evaluation.hpp
/// Accuracy and consistency metrics of an estimate against ground truth, in the workspace frame `ref` (the
/// reference tag's frame) with no alignment by default.
///
/// Ground truth comes in the simulator's `world` frame; it is moved into `ref` with the reference tag's true pose:
///   T_ref_imu_gt = T_world_ref^-1 * T_world_imu,   v_ref_gt = R_world_ref^T v_world.
/// Errors follow the right-perturbation convention of geometry.hpp: the error e of an estimate T_est is the
/// tangent vector with T_gt = T_est [+] e, e = T_gt [-] T_est = [p_gt - p_est; Log(R_est^T R_gt)], so that the
/// filter's covariance of T_est is the covariance of e and NEES = e^T P^-1 e.
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "tagvio/core/geometry.hpp"
#include "tagvio/core/states.hpp"
#include "tagvio/core/tag_map.hpp"

namespace tagvio::eval {

enum class Alignment { None, SE3, PositionYaw };
Alignment parseAlignment(const std::string& s);  ///< "none" | "se3" | "posyaw"; throws ConfigError

/// Per-time-step errors (one row per estimate with ground truth inside its time span).
struct ErrorRow {
  int64_t t_ns = 0;
  Vec3 e_p = Vec3::Zero();       ///< position error p_gt - p_est in ref [m]
  Vec3 e_theta = Vec3::Zero();   ///< rotation error Log(R_est^T R_gt) [rad]
  Vec3 e_v = Vec3::Zero();       ///< velocity error in ref [m/s]
  Vec3 e_w = Vec3::Zero();       ///< body-rate error [rad/s]
  double nees_pose = 0, nees_pos = 0, nees_rot = 0, nees_vel = 0;
  Vec3 sigma_p = Vec3::Zero(), sigma_theta = Vec3::Zero(), sigma_v = Vec3::Zero();  ///< 1-sigma from P
};

struct TagPairError {
  int a = -1, b = -1;
  double distance_gt = 0;        ///< |p_a - p_b| true [m]
  double distance_error = 0;     ///< |p_a - p_b| est - true [m]
  double rotation_error_deg = 0; ///< angle of (R_a^T R_b)_est^T (R_a^T R_b)_gt [deg]
};

struct TagError {
  int id = -1;
  Vec6 e = Vec6::Zero();         ///< T_ref_tag_gt [-] T_ref_tag_est
  double nees = 0;               ///< e^T P^-1 e (d = 6)
};

struct Metrics {
  int n = 0;                     ///< rows compared
  double ate_pos_rmse = 0;       ///< [m]
  double ate_rot_rmse_deg = 0;   ///< [deg]
  double vel_rmse = 0;           ///< [m/s]
  double rate_rmse = 0;          ///< [rad/s]
  double pos_max = 0;            ///< [m]
  std::map<double, double> rpe_pos_rmse;      ///< by travelled distance [m] -> RMSE [m]
  std::map<double, double> rpe_rot_rmse_deg;  ///< by travelled distance [m] -> RMSE [deg]
  double mean_nees_pose = 0, mean_nees_pos = 0, mean_nees_rot = 0, mean_nees_vel = 0;
  std::vector<ErrorRow> rows;
  std::vector<TagPairError> tag_pairs;
  std::vector<TagError> tags;
  double tag_distance_rmse = 0, tag_distance_max = 0;          ///< [m]
  double tag_rotation_rmse_deg = 0, tag_rotation_max_deg = 0;  ///< [deg]
};

/// Move ground truth into `ref` using the reference tag's true pose.
std::vector<GtState> toReferenceFrame(const std::vector<GtState>& gt, const Pose& T_world_ref);
GtState toReferenceFrame(GtState gt, const Pose& T_world_ref);

/// Ground truth at time t by linear / slerp interpolation; std::nullopt outside its span.
std::optional<GtState> interpolate(const std::vector<GtState>& gt_sorted, int64_t t_ns);
/// Between two samples a.t_ns < t_ns < b.t_ns (position, velocity, rate and biases linear, rotation slerp).
GtState interpolateBetween(const GtState& a, const GtState& b, int64_t t_ns);

/// Compare estimates with ground truth already in `ref` (see toReferenceFrame).
/// `alignment` other than None first aligns the estimated positions to the true ones (reported errors then use the
/// aligned trajectory, and NEES is NaN: a fitted alignment absorbs part of the error). `rpe_distances` [m] for the
/// relative pose error. Velocity and body-rate RMSE are NaN when the truth has none (a pose-only trajectory).
Metrics evaluate(const std::vector<EstState>& est, const std::vector<GtState>& gt_ref, Alignment alignment = Alignment::None,
                 const std::vector<double>& rpe_distances = {0.5, 1.0, 2.0});

/// Tag-map errors: estimated T_ref_tag against true T_world_tag with the reference tag `ref_id`
/// (T_ref_tag_gt = T_world_ref^-1 T_world_tag); pairs over every two tags both estimated (reference included,
/// at identity). Fills m.tag_pairs, m.tags and the tag summary fields.
void evaluateTags(const std::vector<TagPose>& est_ref, const std::vector<TagPose>& gt_world, int ref_id, Metrics& m);

/// The estimated tags of a map (T_ref_tag, size, covariance) as TagPoses for evaluateTags.
std::vector<TagPose> tagPoses(const TagMap& map);

/// Rigid alignment (rotation + translation, no scale) of point sets: returns T with b ~ T * a (Horn / Umeyama).
Pose alignSE3(const std::vector<Vec3>& a, const std::vector<Vec3>& b);
/// Position + yaw (about ref z) alignment: b ~ T * a with T a rotation about z and a translation.
Pose alignPositionYaw(const std::vector<Vec3>& a, const std::vector<Vec3>& b);

/// Read simulated ground truth from an EuRoC folder: mav0/state_groundtruth_estimate0/data.csv (pose, velocity,
/// biases) and, when present, body_rates.csv (true body rate). Throws InputError naming file and line.
std::vector<GtState> readEurocGroundTruth(const std::string& dataset_dir);
/// Read mav0/tags_groundtruth/data.csv (`#id,family,size,p xyz,q wxyz`, T_world_tag).
std::vector<TagPose> readTagsGroundTruth(const std::string& dataset_dir);

/// Tag-pair errors over time (the paper's figures 4-6): from `tags_over_time.csv` of a run, for every frame and every
/// estimated tag, its distance and relative-rotation error to the reference tag and to every other tag at that
/// frame. Writes `#t_ns,a,b,distance_gt,distance_error,rotation_error_deg` rows to `out_csv`; returns the row count.
/// Throws InputError naming file and line.
long writeTagPairsOverTime(const std::string& tags_over_time_csv, const std::vector<TagPose>& gt_world, int ref_id,
                           const std::string& out_csv);

/// A short human-readable accuracy table (for `tagvio run` and `tagvio eval`).
std::string formatMetrics(const Metrics& m);

/// Write metrics as JSON: summary numbers, RPE per distance, per-tag errors and NEES, tag-pair errors.
/// `extra` is inserted verbatim as further top-level members (e.g. `"alignment": "none"`), may be empty.
/// Throws InputError if the file cannot be written.
void writeMetricsJson(const Metrics& m, const std::string& path, const std::string& extra = "");

/// Write the per-step error table for plots, one row per ErrorRow of m, with the ground truth (in ref) at that
/// time: `#t_s, gt p xyz [m], e_p xyz [m], sigma_p xyz [m], gt rpy xyz [rad], est rpy xyz [rad] (ZYX Euler of
/// R_ref_imu), e_theta xyz [rad], sigma_theta xyz [rad], gt v xyz [m/s], e_v xyz, sigma_v xyz [m/s],
/// gt w xyz [rad/s], e_w xyz [rad/s], nees_pose, nees_pos, nees_rot, nees_vel`. The estimate is gt - e for p, v, w.
void writeErrorTable(const Metrics& m, const std::vector<GtState>& gt_ref, const std::string& path);

/// Write tag errors: `#id,e_px,e_py,e_pz [m],e_rx,e_ry,e_rz [rad],nees` and the pair table
/// `#a,b,distance_gt [m],distance_error [m],rotation_error_deg`.
void writeTagTables(const Metrics& m, const std::string& tags_path, const std::string& pairs_path);

}  // namespace tagvio::eval
