// tagvio refine: batch visual-inertial refinement of a whole recording, started from a `tagvio run` output.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include "commands.hpp"
#include "refine_report.hpp"
#include "run_common.hpp"
#include "tagvio/batch/refine.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/core/out_file.hpp"
#include "tagvio/core/progress.hpp"
#include "tagvio/core/tag_map.hpp"
#include "tagvio/io/sources.hpp"
#include "tagvio/pipeline.hpp"

namespace tagvio::cli {
namespace {
namespace fs = std::filesystem;

struct RefineArgs {
  std::string source, init, out, config, calib, imu_calib;
  bool mono = false, intrinsics = false, extrinsics = false, force = false;
  BagTopics topics;
};

// --out: new, empty, or with --force an earlier refinement's files removed; then created
void prepareOut(const std::string& out, bool force) {
  prepareOutDir(out, force, {"tags.yaml", "trajectory.tum", "summary.json"}, "refinement");
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) throw InputError(out, 0, "cannot create the output folder: " + ec.message());
}

void writeTum(const std::vector<EstState>& traj, const std::string& path) {
  OutFile f(path);
  for (const EstState& e : traj) {
    const Pose& T = e.T_ref_imu;
    std::fprintf(f.f, "%.9f %.9f %.9f %.9f %.12f %.12f %.12f %.12f\n", static_cast<double>(e.t_ns) * 1e-9, T.p.x(),
                 T.p.y(), T.p.z(), T.q.x(), T.q.y(), T.q.z(), T.q.w());
  }
  f.close();
}

void jsonResiduals(std::FILE* f, const char* name, const batch::ResidualStats& s, bool comma) {
  std::fprintf(f,
               "  \"%s\": {\"views\": %ld, \"rms_px\": %.6g, \"median_px\": %.6g, \"p90_px\": %.6g, \"max_px\": %.6g, "
               "\"beyond_huber\": %ld}%s\n",
               name, s.views, s.rms_px, s.median_px, s.p90_px, s.max_px, s.downweighted, comma ? "," : "");
}

int refineMain(const RefineArgs& a) {
  const auto t_start = std::chrono::steady_clock::now();
  RunOptions opts;
  if (!a.config.empty()) loadRunConfig(a.config, opts);
  const std::string states_path = a.init + "/states.csv", map_path = a.init + "/tags.yaml";
  if (!fs::is_directory(a.init)) throw InputError(a.init, 0, "--init must be the output folder of `tagvio run`");
  for (const std::string& p : {states_path, map_path})
    if (!fs::exists(p)) throw InputError(p, 0, "missing: --init must be the output folder of `tagvio run`");
  batch::RefineInput in;
  in.initial = readStatesCsv(states_path);
  in.initial_map = loadTagMap(map_path);
  prepareOut(a.out, a.force);

  SourceOptions so;
  so.calibration = commandLineCalibration(a.calib, a.imu_calib, a.source);
  if (a.mono) so.max_cameras = 1;
  OpenedSource src = openSource(a.source, so, a.topics);
  std::cerr << "tagvio refine: " << src.source->describe() << "\n";
  if (!src.gt_tags.empty()) applySceneTags(src.gt_tags, opts, "refine");
  {
    ProgressBar bar(src.source->sizeHint(), "refine: reading");
    batch::RefineInput rec = batch::readRecording(*src.source, opts.detector, [&bar](long n) { bar.update(n); });
    in.calib = rec.calib;
    in.imu = std::move(rec.imu);
    in.frames = std::move(rec.frames);
  }
  batch::RefineOptions ro = refineOptions(opts, true);
  ro.estimate_intrinsics = a.intrinsics;
  ro.estimate_extrinsics = a.extrinsics;
  const batch::RefineResult r = batch::refine(in, ro);
  const double total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();

  saveTagMap(r.map, a.out + "/tags.yaml");
  writeTum(r.trajectory, a.out + "/trajectory.tum");
  std::cout << formatRefineReport(r, total_s);

  // against what the recording knows
  std::optional<BoardFigures> board_ekf, board_ref;
  auto* corners = dynamic_cast<CornerCsvSource*>(src.source.get());
  if (corners && corners->hasBoard()) {
    const auto pnp = boardPnpOfRecording(in, *corners);
    board_ekf = boardFigures(in.initial_map, in.initial, *corners, pnp, in.calib.T_imu_cam);
    board_ref = boardFigures(r.map, r.trajectory, *corners, pnp, r.calib.T_imu_cam);
    std::printf("against the board (%d tags, one SE(3) alignment each; camera vs per-frame board PnP):\n"
                "  tag position RMS    filter %.3f mm, refined %.3f mm (filter / refined %.2f)\n"
                "  tag rotation RMS    filter %.3f deg, refined %.3f deg (filter / refined %.2f)\n"
                "  camera vs board PnP filter %.2f mm RMS (max %.1f), refined %.2f mm RMS (max %.1f), %d frames\n"
                "  map scale / board   filter %.5f, refined %.5f (diagnostic)\n",
                board_ref->map.n_tags, board_ekf->map.pos_rms_m * 1e3, board_ref->map.pos_rms_m * 1e3,
                board_ekf->map.pos_rms_m / board_ref->map.pos_rms_m, board_ekf->map.rot_rms_deg,
                board_ref->map.rot_rms_deg, board_ekf->map.rot_rms_deg / board_ref->map.rot_rms_deg,
                board_ekf->trajectory.pos_rms_m * 1e3, board_ekf->trajectory.pos_max_m * 1e3,
                board_ref->trajectory.pos_rms_m * 1e3, board_ref->trajectory.pos_max_m * 1e3, board_ref->trajectory.n,
                board_ekf->map.scale, board_ref->map.scale);
  }
  const auto truth_ekf = truthFigures(src, in.initial_map, in.initial);
  const auto truth_ref = truthFigures(src, r.map, r.trajectory);
  if (truth_ekf && truth_ref)
    std::printf("against the simulation's truth (%d tags):\n"
                "  tag position RMS    filter %.3f mm, refined %.3f mm (refined / filter %.2f)\n"
                "  tag rotation RMS    filter %.4f deg, refined %.4f deg (refined / filter %.2f)\n"
                "  tag NEES (6 dof)    filter %.2f, refined %.2f (mean over tags)\n"
                "  trajectory RMS      filter %.3f mm / %.4f deg, refined %.3f mm / %.4f deg\n",
                truth_ref->tags, truth_ekf->tag_pos_rms_m * 1e3, truth_ref->tag_pos_rms_m * 1e3,
                truth_ref->tag_pos_rms_m / truth_ekf->tag_pos_rms_m, truth_ekf->tag_rot_rms_deg,
                truth_ref->tag_rot_rms_deg, truth_ref->tag_rot_rms_deg / truth_ekf->tag_rot_rms_deg, truth_ekf->tag_nees,
                truth_ref->tag_nees, truth_ekf->ate_pos_rms_m * 1e3, truth_ekf->ate_rot_rms_deg,
                truth_ref->ate_pos_rms_m * 1e3, truth_ref->ate_rot_rms_deg);

  OutFile f(a.out + "/summary.json");
  std::fprintf(f.f, "{\n  \"source\": \"%s\",\n  \"init\": \"%s\",\n", src.source->describe().c_str(), a.init.c_str());
  std::fprintf(f.f, "  \"keyframes\": %d,\n  \"frames\": %d,\n  \"tags\": %zu,\n  \"tags_not_in_keyframes\": %d,\n",
               r.keyframes, r.frames, r.map.tags.size(), r.tags_fixed);
  std::fprintf(f.f, "  \"sigma_px\": %.6g,\n  \"cost_initial\": %.9g,\n  \"cost_final\": %.9g,\n  \"iterations\": %d,\n",
               r.sigma_px, r.cost_initial, r.cost_final, r.iterations);
  std::fprintf(f.f, "  \"trajectory_cost_initial\": %.9g,\n  \"trajectory_cost_final\": %.9g,\n",
               r.trajectory_cost_initial, r.trajectory_cost_final);
  jsonResiduals(f.f, "residuals_initial", r.initial_residuals, true);
  jsonResiduals(f.f, "residuals_final", r.final_residuals, true);
  jsonResiduals(f.f, "residuals_trajectory", r.trajectory_residuals, true);
  std::fprintf(f.f, "  \"imu_chi2_per_factor\": %.6g,\n  \"sigma_px_per_radps\": %.6g,\n  \"tags_reseeded\": [",
               r.imu_chi2_per_factor, r.sigma_px_per_radps);
  for (size_t i = 0; i < r.tags_reseeded.size(); ++i) std::fprintf(f.f, "%s%d", i ? ", " : "", r.tags_reseeded[i]);
  std::fprintf(f.f, "],\n  \"tags_added\": [");
  for (size_t i = 0; i < r.tags_added.size(); ++i) std::fprintf(f.f, "%s%d", i ? ", " : "", r.tags_added[i]);
  std::fprintf(f.f, "],\n");
  std::fprintf(f.f, "  \"estimate_intrinsics\": %s,\n  \"estimate_extrinsics\": %s,\n", a.intrinsics ? "true" : "false",
               a.extrinsics ? "true" : "false");
  if (a.intrinsics) {
    const Eigen::VectorXd k = r.calib.camera.intrinsics();
    std::fprintf(f.f, "  \"intrinsics\": [");
    for (int i = 0; i < k.size(); ++i) std::fprintf(f.f, "%s%.9g", i ? ", " : "", k(i));
    std::fprintf(f.f, "],\n");
  }
  if (a.extrinsics) {
    const Pose& T = r.calib.T_imu_cam;
    std::fprintf(f.f, "  \"T_imu_cam\": {\"p\": [%.9g, %.9g, %.9g], \"q_wxyz\": [%.12g, %.12g, %.12g, %.12g]},\n",
                 T.p.x(), T.p.y(), T.p.z(), T.q.w(), T.q.x(), T.q.y(), T.q.z());
  }
  if (board_ref)
    std::fprintf(f.f,
                 "  \"board\": {\"tag_pos_rms_m\": %.6g, \"tag_rot_rms_deg\": %.6g, \"trajectory_pnp_rms_m\": %.6g, "
                 "\"trajectory_pnp_max_m\": %.6g, \"filter_tag_pos_rms_m\": %.6g, \"filter_tag_rot_rms_deg\": %.6g, "
                 "\"filter_trajectory_pnp_rms_m\": %.6g},\n",
                 board_ref->map.pos_rms_m, board_ref->map.rot_rms_deg, board_ref->trajectory.pos_rms_m,
                 board_ref->trajectory.pos_max_m, board_ekf->map.pos_rms_m, board_ekf->map.rot_rms_deg,
                 board_ekf->trajectory.pos_rms_m);
  if (truth_ref) {
    std::fprintf(f.f,
                 "  \"truth\": {\"tag_pos_rms_m\": %.6g, \"tag_rot_rms_deg\": %.6g, \"tag_nees\": %.6g, "
                 "\"trajectory_pos_rms_m\": %.6g, \"filter_tag_pos_rms_m\": %.6g, \"filter_tag_rot_rms_deg\": %.6g, "
                 "\"filter_tag_nees\": %.6g, \"filter_trajectory_pos_rms_m\": %.6g, \"tag_nees_per_tag\": {",
                 truth_ref->tag_pos_rms_m, truth_ref->tag_rot_rms_deg, truth_ref->tag_nees, truth_ref->ate_pos_rms_m,
                 truth_ekf->tag_pos_rms_m, truth_ekf->tag_rot_rms_deg, truth_ekf->tag_nees, truth_ekf->ate_pos_rms_m);
    for (size_t i = 0; i < truth_ref->nees_per_tag.size(); ++i)
      std::fprintf(f.f, "%s\"%d\": %.6g", i ? ", " : "", truth_ref->nees_per_tag[i].first, truth_ref->nees_per_tag[i].second);
    std::fprintf(f.f, "}},\n");
  }
  std::fprintf(f.f, "  \"time_s\": {\"keyframes\": %.3f, \"covariance\": %.3f, \"trajectory\": %.3f, \"total\": %.3f}\n}\n",
               r.time_keyframes_s, r.time_covariance_s, r.time_trajectory_s, total_s);
  f.close();
  std::cout << "outputs in " << a.out << " (tags.yaml, trajectory.tum, summary.json); localise in the map with "
            << "`tagvio run SOURCE --map " << a.out << "/tags.yaml`\n";
  return 0;
}

}  // namespace

void addRefineCommand(CLI::App& app, Action& action) {
  auto a = std::make_shared<RefineArgs>();
  auto* sub = app.add_subcommand(
      "refine",
      "Batch visual-inertial refinement of a whole recording (Ceres): keyframes, tag corners, IMU preintegration, "
      "started from a `tagvio run` output; writes the refined map with marginal covariances, the trajectory and "
      "summary.json");
  sub->add_option("source", a->source, "the recording `tagvio run` ran on (same forms as `tagvio run`)")->required();
  sub->add_option("--init", a->init, "output folder of `tagvio run` on it (states.csv, tags.yaml)")->required();
  sub->add_option("--out", a->out, "output folder (tags.yaml, trajectory.tum, summary.json)")->required();
  sub->add_flag("--force", a->force, "write into a non-empty --out, replacing an earlier refinement");
  sub->add_option("--config", a->config,
                  "the YAML config of the run: its detector, corner model and bias, blur term, IMU noise scale and tag "
                  "sizes (config/vi_sensor.yaml)");
  sub->add_option("--calib", a->calib, "Kalibr camchain-imucam.yaml, as for `tagvio run`");
  sub->add_option("--imu", a->imu_calib, "Kalibr imu.yaml, with --calib");
  sub->add_flag("--mono", a->mono, "cam0 only");
  sub->add_option("--image-topic", a->topics.image, "ROS bag: the image topic")->capture_default_str();
  sub->add_option("--imu-topic", a->topics.imu, "ROS bag: the IMU topic")->capture_default_str();
  sub->add_flag("--estimate-intrinsics", a->intrinsics, "also refine every camera's intrinsics and distortion");
  sub->add_flag("--estimate-extrinsics", a->extrinsics, "also refine every camera's T_imu_cam");
  sub->callback([&action, a] { action = [a] { return refineMain(*a); }; });
}

}  // namespace tagvio::cli
