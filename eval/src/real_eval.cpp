#include "tagvio/eval/real_eval.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

double rmsOf(const std::vector<double>& v) {
  if (v.empty()) return 0;
  double s = 0;
  for (double x : v) s += x * x;
  return std::sqrt(s / static_cast<double>(v.size()));
}

double maxOf(const std::vector<double>& v) { return v.empty() ? 0 : *std::max_element(v.begin(), v.end()); }

bool finitePose(const Pose& T) { return T.p.allFinite() && T.q.coeffs().allFinite(); }

// estimate at time t by interpolation between frame states (sorted); false outside their span
bool stateAt(const std::vector<EstState>& s, int64_t t, Pose* T) {
  auto it = std::lower_bound(s.begin(), s.end(), t, [](const EstState& a, int64_t x) { return a.t_ns < x; });
  if (it == s.end()) return false;
  if (it->t_ns == t) {
    *T = it->T_ref_imu;
    return true;
  }
  if (it == s.begin()) return false;
  const auto& b = *it;
  const auto& a = *(it - 1);
  const double u = static_cast<double>(t - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
  *T = Pose(a.T_ref_imu.q.slerp(u, b.T_ref_imu.q), (1 - u) * a.T_ref_imu.p + u * b.T_ref_imu.p);
  return true;
}

}  // namespace

MapAlignment alignMapToBoard(const TagMap& est, const std::map<int, Pose>& board_tags) {
  std::vector<Vec3> a, b;
  std::vector<const TagMapEntry*> used;
  for (const auto& e : est.tags) {
    auto it = board_tags.find(e.id);
    if (it == board_tags.end()) continue;
    a.push_back(e.T_ref_tag.p);
    b.push_back(it->second.p);
    used.push_back(&e);
  }
  if (used.size() < 3) throw InputError("map alignment: fewer than 3 estimated tags are on the board");
  MapAlignment m;
  m.n_tags = static_cast<int>(used.size());
  m.T_board_ref = eval::alignSE3(a, b);
  std::vector<double> ep, er;
  for (size_t i = 0; i < used.size(); ++i) {
    const Pose T_board_tag_est = m.T_board_ref * used[i]->T_ref_tag;
    const Pose& T_true = board_tags.at(used[i]->id);
    TagAlignmentError t;
    t.id = used[i]->id;
    t.pos_error_m = (T_board_tag_est.p - T_true.p).norm();
    t.rot_error_deg = logQuat(T_true.q.conjugate() * T_board_tag_est.q).norm() * kRadToDeg;
    ep.push_back(t.pos_error_m);
    er.push_back(t.rot_error_deg);
    m.tags.push_back(t);
  }
  // scale diagnostic: centred aligned estimate against centred board
  Vec3 ce = Vec3::Zero(), cb = Vec3::Zero();
  for (size_t i = 0; i < used.size(); ++i) {
    ce += m.T_board_ref * a[i];
    cb += b[i];
  }
  ce /= static_cast<double>(used.size());
  cb /= static_cast<double>(used.size());
  double num = 0, den = 0;
  for (size_t i = 0; i < used.size(); ++i) {
    num += (m.T_board_ref * a[i] - ce).dot(b[i] - cb);
    den += (b[i] - cb).squaredNorm();
  }
  if (den > 0) m.scale = num / den;
  m.pos_rms_m = rmsOf(ep);
  m.pos_max_m = maxOf(ep);
  m.rot_rms_deg = rmsOf(er);
  m.rot_max_deg = maxOf(er);
  return m;
}

NisSummary summariseNis(const std::vector<UpdateRecord>& updates, int64_t t_from_ns) {
  NisSummary s;
  std::vector<double> acc;
  double sum_all = 0;
  for (const auto& u : updates) {
    if (u.t_ns < t_from_ns || !std::isfinite(u.nis)) continue;
    ++s.attempts;
    sum_all += u.nis;
    if (u.accepted) {
      acc.push_back(u.nis);
      s.frac_in_band += (u.nis >= 2.18 && u.nis <= 17.53) ? 1.0 : 0.0;
    } else {
      ++s.gated;
    }
  }
  s.accepted = static_cast<long>(acc.size());
  if (s.attempts > 0) s.mean_all = sum_all / static_cast<double>(s.attempts);
  if (!acc.empty()) {
    double sum = 0;
    for (double x : acc) sum += x;
    s.mean_accepted = sum / static_cast<double>(acc.size());
    s.frac_in_band /= static_cast<double>(acc.size());
    std::nth_element(acc.begin(), acc.begin() + acc.size() / 2, acc.end());
    s.median_accepted = acc[acc.size() / 2];
  }
  return s;
}

std::vector<BoardPnpFrame> boardPnp(const std::vector<RecordedFrame>& frames,
                                    const std::map<int, std::array<Vec3, 4>>& board_corners, const CameraModel& cam,
                                    const BoardPnpOptions& opts) {
  std::vector<BoardPnpFrame> out;
  for (const auto& f : frames) {
    std::vector<Vec3> obj;
    std::vector<Vec2> px;
    int tags = 0;
    for (const auto& d : f.detections) {
      auto it = board_corners.find(d.id);
      if (it == board_corners.end()) continue;
      ++tags;
      for (int i = 0; i < 4; ++i) {
        obj.push_back(it->second[i]);
        px.push_back(d.corners_px[i]);
      }
    }
    if (tags < opts.min_tags) continue;
    const auto sol = solvePointsPnp(obj, px, cam, opts.sigma_px);
    if (!sol || !(sol->reprojection_rms_px <= opts.max_rms_px)) continue;
    BoardPnpFrame b;
    b.t_ns = f.t_ns;
    b.T_board_cam = sol->T_cam_tag.inverse();
    b.n_points = static_cast<int>(obj.size());
    b.rms_px = sol->reprojection_rms_px;
    b.sum_sq_px = sol->reprojection_rms_px * sol->reprojection_rms_px * static_cast<double>(obj.size());
    const double dof = 2.0 * static_cast<double>(obj.size()) - 6.0;
    if (dof > 0) {
      const Mat6 J = jacobianInverse(sol->T_cam_tag);
      const Mat6 C = J * sol->covariance * J.transpose();
      b.cov_p = C.topLeftCorner<3, 3>() * (b.sum_sq_px / dof) / (opts.sigma_px * opts.sigma_px);
    }
    out.push_back(b);
  }
  return out;
}

BoardPitch measureBoardPitch(const std::vector<RecordedFrame>& frames,
                             const std::map<int, std::array<Vec3, 4>>& board_corners, const CameraModel& cam,
                             const BoardPnpOptions& opts, int stride) {
  std::vector<RecordedFrame> some;
  for (size_t i = 0; i < frames.size(); i += static_cast<size_t>(std::max(1, stride))) some.push_back(frames[i]);
  BoardPitch r;
  auto sigmaAt = [&](double k, int* n) {
    std::map<int, std::array<Vec3, 4>> scaled = board_corners;
    for (auto& [id, c] : scaled) {
      const Vec3 centre = 0.25 * (c[0] + c[1] + c[2] + c[3]);
      for (Vec3& x : c) x += (k - 1.0) * centre;
    }
    const auto pnp = boardPnp(some, scaled, cam, opts);
    if (n) *n = static_cast<int>(pnp.size());
    return pnpResidualStats(pnp).sigma_px;
  };
  r.sigma_nominal_px = sigmaAt(1.0, &r.frames);
  if (r.frames == 0) return r;
  // golden-section search: the pooled residual is smooth and single-valleyed in the scale near 1
  const double g = 0.5 * (std::sqrt(5.0) - 1.0);
  double a = 0.95, b = 1.05, c = b - g * (b - a), d = a + g * (b - a);
  double fc = sigmaAt(c, nullptr), fd = sigmaAt(d, nullptr);
  while (b - a > 2e-4) {
    if (fc < fd) {
      b = d, d = c, fd = fc, c = b - g * (b - a), fc = sigmaAt(c, nullptr);
    } else {
      a = c, c = d, fc = fd, d = a + g * (b - a), fd = sigmaAt(d, nullptr);
    }
  }
  r.pitch_scale = 0.5 * (a + b);
  r.sigma_fitted_px = sigmaAt(r.pitch_scale, nullptr);
  return r;
}

PnpResidualStats pnpResidualStats(const std::vector<BoardPnpFrame>& pnp, const std::vector<EstState>& states) {
  PnpResidualStats s;
  double ss = 0, dof = 0, rms = 0;
  // weighted least squares of the frame variance y = sum r^2 / dof on [1, w^2]: normal equations
  Eigen::Matrix2d A = Eigen::Matrix2d::Zero();
  Eigen::Vector2d b = Eigen::Vector2d::Zero();
  for (const auto& f : pnp) {
    ++s.frames;
    s.points += f.n_points;
    const double d = 2.0 * f.n_points - 6.0;
    ss += f.sum_sq_px;
    dof += d;
    rms += f.rms_px;
    auto it = std::lower_bound(states.begin(), states.end(), f.t_ns,
                               [](const EstState& a, int64_t x) { return a.t_ns < x; });
    if (d <= 0 || it == states.end() || it->t_ns != f.t_ns) continue;
    const Eigen::Vector2d x(1.0, it->omega_imu.squaredNorm());
    A += d * x * x.transpose();
    b += d * x * (f.sum_sq_px / d);
    ++s.rate_frames;
  }
  if (dof > 0) s.sigma_px = std::sqrt(ss / dof);
  if (s.frames > 0) {
    s.mean_rms_px = rms / s.frames;
    std::vector<double> r;
    for (const auto& f : pnp) r.push_back(f.rms_px);
    std::sort(r.begin(), r.end());
    auto q = [&](double p) { return r[std::min(r.size() - 1, static_cast<size_t>(p * double(r.size() - 1) + 0.5))]; };
    s.median_rms_px = q(0.5);
    s.p90_rms_px = q(0.9);
    s.max_rms_px = r.back();
  }
  if (s.rate_frames >= 10 && std::abs(A.determinant()) > 1e-12 * A.squaredNorm()) {
    Eigen::Vector2d c = A.ldlt().solve(b);
    if (c(1) < 0) c = Eigen::Vector2d(b(0) / A(0, 0), 0.0);  // no growth with the rate: the mean
    if (c(0) < 0) c = Eigen::Vector2d(0.0, b(1) / A(1, 1));
    s.sigma0_px = std::sqrt(c(0));
    s.per_radps_px = std::sqrt(c(1));
  } else {
    s.rate_frames = 0;
  }
  return s;
}

TrajectoryAgreement compareTrajectory(const std::vector<EstState>& states, const Pose& T_board_ref,
                                      const Pose& T_imu_cam, const std::vector<BoardPnpFrame>& pnp,
                                      int64_t t_from_ns, int64_t time_offset_ns) {
  TrajectoryAgreement a;
  std::vector<double> ep, er, ep_sure;
  for (const auto& f : pnp) {
    if (f.t_ns < t_from_ns) continue;
    Pose T_ref_imu;
    if (!stateAt(states, f.t_ns + time_offset_ns, &T_ref_imu)) continue;
    const Pose T_board_cam = T_board_ref * T_ref_imu * T_imu_cam;
    ep.push_back((T_board_cam.p - f.T_board_cam.p).norm());
    er.push_back(logQuat(f.T_board_cam.q.conjugate() * T_board_cam.q).norm() * kRadToDeg);
    if (std::sqrt(f.cov_p.trace()) <= kSureReferenceSigmaM) ep_sure.push_back(ep.back());
  }
  a.n = static_cast<int>(ep.size());
  a.pos_rms_m = rmsOf(ep);
  a.pos_max_m = maxOf(ep);
  a.rot_rms_deg = rmsOf(er);
  a.n_sure = static_cast<int>(ep_sure.size());
  a.sure_pos_rms_m = rmsOf(ep_sure);
  a.sure_pos_max_m = maxOf(ep_sure);
  return a;
}

std::vector<std::string> RealValidation::misses(const RealTargets& t) const {
  std::vector<std::string> m;
  char buf[200];
  if (diverged()) m.push_back("run diverged: " + failure);
  if (!(map.pos_rms_m <= t.tag_pos_rms_m)) {
    std::snprintf(buf, sizeof buf, "tag-position RMS %.3f mm > %.3f mm", map.pos_rms_m * 1e3, t.tag_pos_rms_m * 1e3);
    m.push_back(buf);
  }
  if (!(map.rot_rms_deg <= t.tag_rot_rms_deg)) {
    std::snprintf(buf, sizeof buf, "tag-rotation RMS %.3f deg > %.3f deg", map.rot_rms_deg, t.tag_rot_rms_deg);
    m.push_back(buf);
  }
  if (!(nis.mean_accepted >= t.nis_min && nis.mean_accepted <= t.nis_max)) {
    std::snprintf(buf, sizeof buf, "mean NIS %.2f outside [%.1f, %.1f]", nis.mean_accepted, t.nis_min, t.nis_max);
    m.push_back(buf);
  }
  if (!(trajectory.n > 0 && trajectory.pos_rms_m <= t.traj_rms_m)) {
    std::snprintf(buf, sizeof buf, "trajectory vs board PnP %.2f mm RMS > %.2f mm (%d frames)",
                  trajectory.pos_rms_m * 1e3, t.traj_rms_m * 1e3, trajectory.n);
    m.push_back(buf);
  }
  return m;
}

RealValidation validateAgainstBoard(const RunResult& run, const std::vector<RecordedFrame>& frames,
                                    const std::map<int, Pose>& board_tags,
                                    const std::map<int, std::array<Vec3, 4>>& board_corners, const Calibration& calib,
                                    const BoardPnpOptions& pnp_opts) {
  RealValidation v;
  v.failure = run.failure;
  v.n_states = static_cast<int>(run.states.size());
  v.frames = static_cast<long>(frames.size());
  v.tags_estimated = static_cast<int>(run.map.tags.size());
  // divergence: NaN anywhere or a pose covariance that is not positive definite
  for (const auto& s : run.states) {
    if (!v.failure.empty()) break;
    if (!finitePose(s.T_ref_imu) || !s.v_ref.allFinite() || !s.P_pose.allFinite()) {
      v.failure = "non-finite state at t = " + std::to_string(s.t_ns) + " ns";
    } else if (Eigen::LLT<Mat6>(s.P_pose).info() != Eigen::Success) {
      v.failure = "pose covariance not positive definite at t = " + std::to_string(s.t_ns) + " ns";
    }
  }
  if (run.states.empty() && v.failure.empty()) v.failure = "the filter never initialised";
  if (!run.states.empty()) {
    v.final_gyro_bias = run.states.back().bg;
    v.final_accel_bias = run.states.back().ba;
  }
  v.nis = summariseNis(run.updates);
  const auto pnp = boardPnp(frames, board_corners, calib.camera, pnp_opts);
  v.residuals = pnpResidualStats(pnp, run.states);
  v.pnp_frames = pnp;
  v.pitch = measureBoardPitch(frames, board_corners, calib.camera, pnp_opts);
  v.reinitialisations = run.counters.reinitialisations;
  if (run.map.tags.size() >= 3) {
    v.map = alignMapToBoard(run.map, board_tags);
    // the filter's camera is its IMU pose composed with its own T_imu_cam: the estimate's when it estimated the
    // extrinsics (its final value), else the calibration's
    const bool estimated = run.final_state && run.final_state->extrinsics_cov.size() > 0;
    v.trajectory = compareTrajectory(run.states, v.map.T_board_ref,
                                     estimated ? run.final_state->T_imu_cam : calib.T_imu_cam, pnp);
  }
  return v;
}

RealValidation runRealValidation(CornerCsvSource& source, const RunOptions& opts, const BoardPnpOptions& pnp_opts,
                                 RunResult* run_out) {
  RecordingSource rec(source);
  RunResult run;
  try {
    run = runEstimator(rec, opts);
  } catch (const RuntimeFailure& e) {
    RealValidation v;
    v.failure = e.what();
    v.frames = static_cast<long>(rec.frames().size());
    return v;
  }
  RealValidation v =
      validateAgainstBoard(run, rec.frames(), source.boardTagPoses(), source.boardCorners(), source.calibration(), pnp_opts);
  if (run_out) *run_out = std::move(run);
  return v;
}

std::string formatRealValidation(const RealValidation& v, const RealTargets& t) {
  std::ostringstream os;
  char buf[256];
  auto line = [&](const char* fmt, auto... args) {
    std::snprintf(buf, sizeof buf, fmt, args...);
    os << buf << "\n";
  };
  line("real-data validation (map unknown at start): %ld frames, %d estimates, %d tags", v.frames, v.n_states,
       v.tags_estimated);
  line("  divergence:          %s", v.diverged() ? v.failure.c_str() : "none");
  line("  map vs board (%d tags, one SE(3) alignment):", v.map.n_tags);
  line("    tag position RMS   %8.3f mm  (max %.3f mm)   target <= %.3f mm", v.map.pos_rms_m * 1e3,
       v.map.pos_max_m * 1e3, t.tag_pos_rms_m * 1e3);
  line("    tag rotation RMS   %8.3f deg (max %.3f deg)  target <= %.3f deg", v.map.rot_rms_deg, v.map.rot_max_deg,
       t.tag_rot_rms_deg);
  line("    map scale / board  %8.5f  (diagnostic)", v.map.scale);
  line("  NIS (8 rows):        mean %.2f over %ld accepted (median %.2f, %.1f %% in [2.18, 17.53]); "
       "%ld gated of %ld, mean of all %.2f   target [%.0f, %.0f]",
       v.nis.mean_accepted, v.nis.accepted, v.nis.median_accepted, 100.0 * v.nis.frac_in_band, v.nis.gated,
       v.nis.attempts, v.nis.mean_all, t.nis_min, t.nis_max);
  line("  camera vs board PnP: %8.3f mm RMS (max %.3f mm), rotation %.3f deg RMS, %d frames   target <= %.1f mm",
       v.trajectory.pos_rms_m * 1e3, v.trajectory.pos_max_m * 1e3, v.trajectory.rot_rms_deg, v.trajectory.n,
       t.traj_rms_m * 1e3);
  line("    where the board PnP is sure (its position sigma <= %.0f mm, %d frames): %.3f mm RMS (max %.3f mm)",
       kSureReferenceSigmaM * 1e3, v.trajectory.n_sure, v.trajectory.sure_pos_rms_m * 1e3,
       v.trajectory.sure_pos_max_m * 1e3);
  line("  board-PnP corner noise: sigma %.3f px per coordinate (pooled, %d frames, %ld corners), per-frame RMS mean "
       "%.3f px, median %.3f, p90 %.3f, max %.3f",
       v.residuals.sigma_px, v.residuals.frames, v.residuals.points, v.residuals.mean_rms_px, v.residuals.median_rms_px,
       v.residuals.p90_rms_px, v.residuals.max_rms_px);
  if (v.pitch.frames > 0)
    line("  board pitch from the images (board PnP alone, %d frames): x%.4f the target's, pooled corner sigma %.3f -> "
         "%.3f px (a print of another spacing, or corners off along the tags' diagonals; diagnostic)",
         v.pitch.frames, v.pitch.pitch_scale, v.pitch.sigma_nominal_px, v.pitch.sigma_fitted_px);
  line("  tag re-initialisations: %ld", v.reinitialisations);
  if (v.residuals.rate_frames > 0)
    line("  board-PnP corner noise vs body rate |w| (motion blur), %d frames: sigma^2 = %.3f^2 + (%.3f |w|)^2 px^2 "
         "(update.sigma_px, update.sigma_px_per_radps)",
         v.residuals.rate_frames, v.residuals.sigma0_px, v.residuals.per_radps_px);
  line("  final biases: gyro [%.5f %.5f %.5f] rad/s, accel [%.4f %.4f %.4f] m/s^2", v.final_gyro_bias.x(),
       v.final_gyro_bias.y(), v.final_gyro_bias.z(), v.final_accel_bias.x(), v.final_accel_bias.y(),
       v.final_accel_bias.z());
  const auto miss = v.misses(t);
  if (miss.empty()) {
    os << "  all targets met\n";
  } else {
    for (const auto& m : miss) os << "  MISSED: " << m << "\n";
  }
  return os.str();
}

}  // namespace tagvio
