#include "tagvio/eval/pnp_baseline.hpp"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

double sizeOf(int id, const PnpBaselineOptions& o) {
  auto it = o.tag_sizes.find(id);
  const double s = it == o.tag_sizes.end() ? o.default_tag_size : it->second;
  if (!(s > 0)) throw ConfigError("pnp baseline: tag " + std::to_string(id) + " has a non-positive size");
  return s;
}

// chordal mean of rotations: the rotation nearest (Frobenius) to the mean matrix
Quat chordalMean(const std::vector<Quat>& qs) {
  Mat3 M = Mat3::Zero();
  for (const auto& q : qs) M += q.toRotationMatrix();
  Eigen::JacobiSVD<Mat3> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 D = Mat3::Identity();
  D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1.0 : 1.0;
  return Quat(svd.matrixU() * D * svd.matrixV().transpose()).normalized();
}

}  // namespace

std::optional<SensorEvent> RecordingSource::next() {
  auto e = inner_.next();
  if (e) {
    if (const auto* f = std::get_if<CameraFrame>(&*e)) {
      RecordedFrame r;
      r.t_ns = eventTimeNs(*e, inner_.calibration());
      if (f->detections) r.detections = *f->detections;
      frames_.push_back(std::move(r));
    }
  }
  return e;
}

std::optional<PnpBaselinePose> pnpImuPose(const RecordedFrame& frame, const std::map<int, Pose>& T_ref_tag,
                                          const Calibration& calib, const PnpBaselineOptions& opts) {
  if (!(opts.sigma_px > 0)) throw ConfigError("pnp baseline: sigma_px must be > 0");
  const Pose T_cam_imu = calib.T_imu_cam.inverse();
  // the known tags in view
  std::vector<const TagDetection*> known;
  for (const auto& d : frame.detections)
    if (T_ref_tag.count(d.id)) known.push_back(&d);
  if (known.empty() || static_cast<int>(known.size()) < opts.min_tags) return std::nullopt;

  PnpBaselinePose out;
  out.t_ns = frame.t_ns;
  out.n_tags = static_cast<int>(known.size());

  // one tag (4 coplanar points) or the per-tag variant: IPPE per tag, best solution, composed with the true pose
  if (known.size() == 1 || opts.mode == PnpBaselineMode::PerTagMean) {
    std::vector<Vec3> ps;
    std::vector<Quat> qs;
    double rms_sum = 0;
    for (const auto* d : known) {
      const auto sols = solveTagPnp(d->corners_px, sizeOf(d->id, opts), calib.camera, opts.sigma_px);
      if (sols.empty() || sols.front().reprojection_rms_px > opts.max_rms_px) continue;
      const Pose T_ref_imu = T_ref_tag.at(d->id) * sols.front().T_cam_tag.inverse() * T_cam_imu;
      ps.push_back(T_ref_imu.p);
      qs.push_back(T_ref_imu.q);
      rms_sum += sols.front().reprojection_rms_px;
    }
    if (ps.empty() || static_cast<int>(ps.size()) < opts.min_tags) return std::nullopt;
    Vec3 pm = Vec3::Zero();
    for (const auto& p : ps) pm += p;
    out.T_ref_imu = Pose(chordalMean(qs), pm / static_cast<double>(ps.size()));
    out.n_tags = static_cast<int>(ps.size());
    out.rms_px = rms_sum / static_cast<double>(ps.size());
    return out;
  }

  // all corners of all known tags at once, placed in ref
  std::vector<Vec3> obj;
  std::vector<Vec2> px;
  for (const auto* d : known) {
    const Pose& T = T_ref_tag.at(d->id);
    const double s = sizeOf(d->id, opts);
    for (int i = 0; i < 4; ++i) {
      obj.push_back(T * tagCornerInTag(i, s));
      px.push_back(d->corners_px[i]);
    }
  }
  const auto sol = solvePointsPnp(obj, px, calib.camera, opts.sigma_px);
  if (!sol || !(sol->reprojection_rms_px <= opts.max_rms_px)) return std::nullopt;
  out.T_ref_imu = sol->T_cam_tag.inverse() * T_cam_imu;
  out.rms_px = sol->reprojection_rms_px;
  return out;
}

std::vector<PnpBaselinePose> pnpBaselineTrajectory(const std::vector<RecordedFrame>& frames,
                                                   const std::map<int, Pose>& T_ref_tag, const Calibration& calib,
                                                   const PnpBaselineOptions& opts) {
  std::vector<PnpBaselinePose> out;
  out.reserve(frames.size());
  for (const auto& f : frames)
    if (auto p = pnpImuPose(f, T_ref_tag, calib, opts)) out.push_back(*p);
  return out;
}

PnpComparison comparePnpWithFilter(const std::vector<PnpBaselinePose>& pnp, const std::vector<EstState>& filter,
                                   const std::vector<GtState>& gt_ref, int64_t t_from_ns, double max_gap_s) {
  PnpComparison c;
  double s_pp = 0, s_pr = 0, s_fd = 0, s_fp = 0, s_fr = 0, s_fv = 0;
  // filter states by time (frame times are shared by the PnP poses)
  std::map<int64_t, const EstState*> by_t;
  for (const auto& s : filter) by_t[s.t_ns] = &s;
  const auto max_gap_ns = static_cast<int64_t>(max_gap_s * 1e9);

  for (size_t k = 0; k < pnp.size(); ++k) {
    const auto& P = pnp[k];
    if (P.t_ns < t_from_ns) continue;
    const auto gt = eval::interpolate(gt_ref, P.t_ns);
    if (!gt) continue;
    // PnP pose
    s_pp += (gt->T_world_imu.p - P.T_ref_imu.p).squaredNorm();
    s_pr += logQuat(P.T_ref_imu.q.conjugate() * gt->T_world_imu.q).squaredNorm();
    ++c.n_pnp;
    // central finite difference with both neighbours close
    if (k > 0 && k + 1 < pnp.size() && P.t_ns - pnp[k - 1].t_ns <= max_gap_ns &&
        pnp[k + 1].t_ns - P.t_ns <= max_gap_ns) {
      const double dt = (pnp[k + 1].t_ns - pnp[k - 1].t_ns) * 1e-9;
      const Vec3 v = (pnp[k + 1].T_ref_imu.p - pnp[k - 1].T_ref_imu.p) / dt;
      s_fd += (gt->v_world - v).squaredNorm();
      ++c.n_fd;
    }
    // the filter at the same frame
    auto it = by_t.find(P.t_ns);
    if (it != by_t.end()) {
      const auto& s = *it->second;
      s_fp += (gt->T_world_imu.p - s.T_ref_imu.p).squaredNorm();
      s_fr += logQuat(s.T_ref_imu.q.conjugate() * gt->T_world_imu.q).squaredNorm();
      s_fv += (gt->v_world - s.v_ref).squaredNorm();
      ++c.n_filter;
    }
  }
  if (c.n_pnp == 0 || c.n_fd == 0 || c.n_filter == 0)
    throw InputError("pnp baseline: no frame with PnP pose, finite difference and filter state inside the ground truth");
  c.pnp_pos_rmse = std::sqrt(s_pp / c.n_pnp);
  c.pnp_rot_rmse_deg = std::sqrt(s_pr / c.n_pnp) * kRadToDeg;
  c.pnp_fd_vel_rmse = std::sqrt(s_fd / c.n_fd);
  c.filter_pos_rmse = std::sqrt(s_fp / c.n_filter);
  c.filter_rot_rmse_deg = std::sqrt(s_fr / c.n_filter) * kRadToDeg;
  c.filter_vel_rmse = std::sqrt(s_fv / c.n_filter);
  return c;
}

}  // namespace tagvio
