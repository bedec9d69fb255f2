#pragma once
// The measurement-level world of the TagEkf tests: an analytic trajectory over three tags, corners projected from the
// ground truth with seeded 0.5 px noise, IMU with seeded noise and bias walks from the Kalibr densities, and a
// closed-loop runner with its statistics.
#include <cmath>
#include <functional>
#include <map>
#include <random>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/filter/tag_ekf.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio::filter_test {

inline constexpr double kG = 9.81007;

inline Calibration viSensor() {
  Calibration c;
  c.camera.model = DistortionModel::RadTan;
  c.camera.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  Eigen::Matrix4d T;
  T << 0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975, 0.999557249008, 0.0149672133247,
      0.025715529948, -0.064676986768, -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949, 0, 0, 0,
      1;
  c.T_imu_cam = Pose::fromMatrix(T);
  c.gravity = kG;
  return c;
}

struct World {
  double wobble = 1.0;  // scale of the rotation wobble [-]
  std::map<int, Pose> T_w_tag;
  std::map<int, double> size;
  Pose T_imu_cam;
  // IMU trajectory: position and rotation analytic; the camera looks down on the tags from about 0.6 m
  Vec3 pos(double t) const {
    return Vec3(0.06 + 0.12 * std::sin(1.3 * t), 0.10 + 0.08 * std::sin(1.7 * t + 0.4), 0.6 + 0.06 * std::sin(1.1 * t));
  }
  Vec3 vel(double t) const {
    return Vec3(0.156 * std::cos(1.3 * t), 0.136 * std::cos(1.7 * t + 0.4), 0.066 * std::cos(1.1 * t));
  }
  Vec3 acc(double t) const {
    return Vec3(-0.2028 * std::sin(1.3 * t), -0.2312 * std::sin(1.7 * t + 0.4), -0.0726 * std::sin(1.1 * t));
  }
  Mat3 rot(double t) const {
    const Mat3 R0 = expSO3(Vec3(M_PI, 0, 0)) * T_imu_cam.R().transpose();
    return R0 * expSO3(wobble * Vec3(0.15 * std::sin(0.9 * t), 0.12 * std::sin(1.4 * t + 1.0), 0.3 * std::sin(0.6 * t)));
  }
  Vec3 rate(double t) const {
    const double h = 1e-5;
    return logSO3(rot(t - h).transpose() * rot(t + h)) / (2 * h);
  }
  Pose T_w_imu(double t) const { return Pose(rot(t), pos(t)); }
};

inline World makeWorld(const Calibration& calib) {
  World w;
  w.T_imu_cam = calib.T_imu_cam;
  // the reference tag is tilted, so gravity in ref is not along -z
  w.T_w_tag[0] = Pose(expQuat(Vec3(0.05, -0.03, 0.4)), Vec3(0.0, 0.0, 0.0));
  w.T_w_tag[5] = Pose(expQuat(Vec3(0.0, 0.0, -0.3)), Vec3(0.25, 0.08, 0.0));
  w.T_w_tag[17] = Pose(expQuat(Vec3(0.5, 0.0, 0.2)), Vec3(-0.12, 0.22, 0.05));
  w.size = {{0, 0.1}, {5, 0.1}, {17, 0.14}};
  return w;
}

inline FilterConfig testConfig() {
  FilterConfig c;
  c.tags.reference_id = 0;
  c.tags.default_size = 0.1;
  c.tags.sizes = {{17, 0.14}};
  c.setWhiteCornerNoise(0.5);
  return c;
}

// noise-free projection of a tag; false if a corner is outside the image or behind the camera
inline bool project(const World& w, const CameraModel& cam, double t, int id, TagDetection* d) {
  const Pose T_cam_tag = (w.T_w_imu(t) * w.T_imu_cam).inverse() * w.T_w_tag.at(id);
  d->id = id;
  for (int i = 0; i < 4; ++i) {
    const Vec3 p = T_cam_tag * tagCornerInTag(i, w.size.at(id));
    if (p.z() < 0.05) return false;
    d->corners_px[i] = cam.project(p);
    if (!cam.inImage(d->corners_px[i], 5.0)) return false;
  }
  return true;
}

struct RunStats {
  double pos_rmse = 0, rot_rmse_deg = 0, vel_rmse = 0;
  double max_tag_pos_err = 0, max_tag_rot_err_deg = 0;
  double max_tag_rot_nees = 0;     // per tag e_rot^T P_rot^-1 e_rot (d = 3)
  double max_tag_pos_nees = 0;     // per tag e_pos^T P_pos^-1 e_pos (d = 3)
  double max_tag_rot_sigma_deg = 0;  // per tag sqrt(trace P_rot)
  double nis_mean = 0;
  long nis_count = 0;
  bool spd_throughout = true;
  FilterCounters counters;
};

using Hook = std::function<void(int frame, double t, TagEkf& ekf, std::vector<TagDetection>& dets)>;

// what a test may change beyond the defaults: the filter's config and calibration (the world keeps the true
// one), and the IMU samples fed to the filter (after the noise, before addImu)
struct Variation {
  std::function<void(FilterConfig&)> config;
  std::function<void(Calibration&)> filter_calibration;
  std::function<void(double t, ImuSample&)> imu;
  std::function<void(double t, const TagEkf&, const World&)> after_frame;
  double wobble = 1.0;  // World::wobble
};

inline RunStats run(double duration, unsigned seed, const Hook& hook, double eval_after = 5.0,
             const std::function<void(TagEkf&, const World&)>& setup = {}, const Variation& var = {}) {
  const Calibration calib = viSensor();
  World w = makeWorld(calib);
  w.wobble = var.wobble;
  FilterConfig cfg = testConfig();
  if (var.config) var.config(cfg);
  Calibration filter_calib = calib;
  if (var.filter_calibration) var.filter_calibration(filter_calib);
  TagEkf ekf(filter_calib, cfg);
  if (setup) setup(ekf, w);
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01;
  auto gauss3 = [&]() { return Vec3(n01(rng), n01(rng), n01(rng)); };
  const ImuNoise& nz = calib.imu;
  const double dt = 1.0 / nz.rate_hz;
  Vec3 ba(0.04, -0.06, 0.03), bg(0.003, -0.002, 0.004);
  const Pose T_ref_w = w.T_w_tag.at(0).inverse();
  RunStats st;
  double se_p = 0, se_r = 0, se_v = 0, nis_sum = 0;
  long n_eval = 0;
  const int steps = static_cast<int>(duration * nz.rate_hz);
  for (int k = 0; k <= steps; ++k) {
    const double t = k * dt;
    // IMU sample with white noise sigma / sqrt(dt) and bias walks sigma_b sqrt(dt)
    ImuSample s;
    s.t_ns = static_cast<int64_t>(std::llround(t * 1e9));
    s.gyro = w.rate(t) + bg + gauss3() * (nz.gyro_noise / std::sqrt(dt));
    s.accel = w.rot(t).transpose() * (w.acc(t) - Vec3(0, 0, -kG)) + ba + gauss3() * (nz.accel_noise / std::sqrt(dt));
    ba += gauss3() * (nz.accel_walk * std::sqrt(dt));
    bg += gauss3() * (nz.gyro_walk * std::sqrt(dt));
    if (var.imu) var.imu(t, s);
    ekf.addImu(s);
    if (k % 10 != 0) continue;
    const int frame = k / 10;
    std::vector<TagDetection> dets;
    for (const auto& [id, T] : w.T_w_tag) {
      TagDetection d;
      if (!project(w, calib.camera, t, id, &d)) continue;
      for (auto& c : d.corners_px) c += 0.5 * Vec2(n01(rng), n01(rng));
      dets.push_back(d);
    }
    if (hook) hook(frame, t, ekf, dets);
    ekf.addFrame(s.t_ns, dets);
    if (!ekf.initialised()) continue;
    if (var.after_frame) var.after_frame(t, ekf, w);
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(ekf.covarianceAtLastFrame(), Eigen::EigenvaluesOnly);
    if (!(es.eigenvalues().minCoeff() > 0.0)) st.spd_throughout = false;
    if (t < eval_after) continue;
    // errors against the ground truth in ref (no alignment: ref is observable)
    const FilterState x = ekf.state();
    const Pose truth = T_ref_w * w.T_w_imu(t);
    se_p += (x.T_ref_imu.p - truth.p).squaredNorm();
    se_r += logSO3(truth.R().transpose() * x.T_ref_imu.R()).squaredNorm();
    se_v += (x.v_ref - T_ref_w.R() * w.vel(t)).squaredNorm();
    ++n_eval;
    for (const auto& u : ekf.lastUpdates()) {
      if (!u.accepted) continue;  // gated outliers are not part of the consistency figure
      nis_sum += u.nis;
      ++st.nis_count;
    }
  }
  st.pos_rmse = std::sqrt(se_p / n_eval);
  st.rot_rmse_deg = std::sqrt(se_r / n_eval) * 180.0 / M_PI;
  st.vel_rmse = std::sqrt(se_v / n_eval);
  st.nis_mean = nis_sum / std::max(1L, st.nis_count);
  for (const auto& [id, T] : w.T_w_tag) {
    const auto est = ekf.tagPose(id);
    if (!est) {
      st.max_tag_pos_err = 1e9;
      continue;
    }
    const Pose truth = T_ref_w * T;
    st.max_tag_pos_err = std::max(st.max_tag_pos_err, (est->p - truth.p).norm());
    const Vec3 e_rot = logSO3(est->R().transpose() * truth.R());
    st.max_tag_rot_err_deg = std::max(st.max_tag_rot_err_deg, e_rot.norm() * 180.0 / M_PI);
    if (const auto P = ekf.tagCovariance(id)) {
      const Mat3 Pr = P->bottomRightCorner<3, 3>();
      st.max_tag_rot_nees = std::max(st.max_tag_rot_nees, e_rot.dot(Pr.llt().solve(e_rot)));
      const Vec3 e_pos = truth.p - est->p;
      st.max_tag_pos_nees = std::max(st.max_tag_pos_nees, e_pos.dot(P->topLeftCorner<3, 3>().llt().solve(e_pos)));
      st.max_tag_rot_sigma_deg = std::max(st.max_tag_rot_sigma_deg, std::sqrt(Pr.trace()) * 180.0 / M_PI);
    }
  }
  st.counters = ekf.counters();
  return st;
}

}  // namespace tagvio::filter_test
