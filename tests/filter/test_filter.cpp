// TagEkf closed loop at the measurement level: an analytic trajectory over three tags, corners projected from the
// ground truth with seeded 0.5 px noise, IMU with seeded noise and bias walks from the Kalibr densities.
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

namespace tagvio {
namespace {

constexpr double kG = 9.81007;

Calibration viSensor() {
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

World makeWorld(const Calibration& calib) {
  World w;
  w.T_imu_cam = calib.T_imu_cam;
  // the reference tag is tilted, so gravity in ref is not along -z
  w.T_w_tag[0] = Pose(expQuat(Vec3(0.05, -0.03, 0.4)), Vec3(0.0, 0.0, 0.0));
  w.T_w_tag[5] = Pose(expQuat(Vec3(0.0, 0.0, -0.3)), Vec3(0.25, 0.08, 0.0));
  w.T_w_tag[17] = Pose(expQuat(Vec3(0.5, 0.0, 0.2)), Vec3(-0.12, 0.22, 0.05));
  w.size = {{0, 0.1}, {5, 0.1}, {17, 0.14}};
  return w;
}

FilterConfig testConfig() {
  FilterConfig c;
  c.tags.reference_id = 0;
  c.tags.default_size = 0.1;
  c.tags.sizes = {{17, 0.14}};
  c.update.sigma_px = 0.5;
  return c;
}

// noise-free projection of a tag; false if a corner is outside the image or behind the camera
bool project(const World& w, const CameraModel& cam, double t, int id, TagDetection* d) {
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

RunStats run(double duration, unsigned seed, const Hook& hook, double eval_after = 5.0,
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

TEST(TagEkf, ClosedLoopAccuracyConsistencyAndOutlierGating) {
  bool outlier_gated = false;
  int outlier_frame = -1;
  const Hook hook = [&](int frame, double, TagEkf& ekf, std::vector<TagDetection>& dets) {
    // the update records of the frame after the corrupted one are not yet overwritten at this point
    if (outlier_frame >= 0 && frame == outlier_frame + 1) {
      for (const auto& u : ekf.lastUpdates())
        if (u.tag_id == 5 && !u.accepted) outlier_gated = true;
    }
    if (frame >= 200 && outlier_frame < 0) {
      for (auto& d : dets) {
        if (d.id != 5) continue;
        d.corners_px[1] += Vec2(12.0, -9.0);  // one corner 15 px off
        outlier_frame = frame;
      }
    }
  };
  const RunStats st = run(20.0, 1, hook);
  std::printf("closed loop: pos RMSE %.2f mm, rot RMSE %.3f deg, vel RMSE %.2f mm/s, tags max %.3f mm / %.3f deg, "
              "NIS mean %.2f over %ld, gated %ld, reinit %ld\n",
              st.pos_rmse * 1e3, st.rot_rmse_deg, st.vel_rmse * 1e3, st.max_tag_pos_err * 1e3,
              st.max_tag_rot_err_deg, st.nis_mean, st.nis_count, st.counters.outliers_gated,
              st.counters.reinitialisations);
  std::printf("closed loop tags: max rotation sigma %.3f deg, max rotation NEES %.2f (d=3)\n", st.max_tag_rot_sigma_deg,
              st.max_tag_rot_nees);
  EXPECT_TRUE(st.spd_throughout);
  EXPECT_LT(st.pos_rmse, 5e-3);
  EXPECT_LT(st.rot_rmse_deg, 0.3);
  EXPECT_LT(st.vel_rmse, 0.02);
  EXPECT_LT(st.max_tag_pos_err, 1e-3);
  // 10 and 14 cm tags at ~0.6 m with 0.5 px noise: the tilt about the tag's in-plane axes is weakly observed, the
  // filter's own sigma after 20 s is ~0.15 deg (sqrt trace), so 0.1 deg is out of reach here; the error must be
  // covered by the covariance (chi2_3(0.999) = 16.27) and stay near that sigma
  EXPECT_LT(st.max_tag_rot_nees, 16.27);
  EXPECT_LT(st.max_tag_rot_sigma_deg, 0.2);
  EXPECT_LT(st.max_tag_rot_err_deg, 0.2);
  // 8-row NIS: mean 8 when consistent; over ~1000 updates its standard error is ~0.13
  EXPECT_GT(st.nis_mean, 6.5);
  EXPECT_LT(st.nis_mean, 9.5);
  ASSERT_GE(outlier_frame, 0);
  EXPECT_TRUE(outlier_gated);
  EXPECT_GE(st.counters.outliers_gated, 1);
  EXPECT_EQ(st.counters.reinitialisations, 0);
  EXPECT_EQ(st.counters.tags_initialised, 2);  // the reference tag is not in the state
}

// a tag initialised at the wrong IPPE solution (with an overconfident covariance) is gated, then re-initialised
TEST(TagEkf, FlippedPnpInitialisationRecoversByReinitialisation) {
  const Calibration calib = viSensor();
  const World w = makeWorld(calib);
  double flip_deg = 0.0;
  bool injected = false;
  const Hook hook = [&](int frame, double t, TagEkf& ekf, std::vector<TagDetection>&) {
    if (injected || frame < 40 || !ekf.initialised()) return;
    TagDetection d;
    if (!project(w, calib.camera, t, 17, &d)) return;
    const auto sols = solveTagPnp(d.corners_px, 0.14, calib.camera, 0.5);
    if (sols.size() < 2) return;
    const Pose truth = (w.T_w_imu(t) * w.T_imu_cam).inverse() * w.T_w_tag.at(17);
    // the solution farther from the truth is the flipped one
    auto err = [&](const PnpSolution& s) { return logSO3(truth.R().transpose() * s.T_cam_tag.R()).norm(); };
    const PnpSolution& flipped = err(sols[0]) > err(sols[1]) ? sols[0] : sols[1];
    flip_deg = err(flipped) * 180.0 / M_PI;
    const Pose T_ref_tag = ekf.state().T_ref_imu * calib.T_imu_cam * flipped.T_cam_tag;
    Mat6 cov = Mat6::Zero();
    cov.diagonal() << 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6;
    ekf.setTagPrior(17, T_ref_tag, cov);
    injected = true;
  };
  const RunStats st = run(20.0, 2, hook, 10.0);
  std::printf("flipped init (%.1f deg off): reinit %ld, gated %ld, pos RMSE %.2f mm, tags max %.3f mm, NIS %.2f\n", flip_deg,
              st.counters.reinitialisations, st.counters.outliers_gated, st.pos_rmse * 1e3,
              st.max_tag_pos_err * 1e3, st.nis_mean);
  ASSERT_TRUE(injected);
  EXPECT_GT(flip_deg, 3.0);  // the scenario really is a flip
  EXPECT_GE(st.counters.reinitialisations, 1);
  EXPECT_GE(st.counters.outliers_gated, 3);
  EXPECT_TRUE(st.spd_throughout);
  EXPECT_LT(st.pos_rmse, 5e-3);
  EXPECT_LT(st.max_tag_pos_err, 1e-3);
}

// a known map, fixed or with its covariance: localisation in ref from the first frame
TEST(TagEkf, LocalisesAgainstKnownMapFixedAndWithCovariance) {
  for (const MapPriorMode mode : {MapPriorMode::Fixed, MapPriorMode::WithCovariance}) {
    const auto setup = [mode](TagEkf& ekf, const World& w) {
      TagMap m;
      m.reference_tag = 0;
      const Pose T_ref_w = w.T_w_tag.at(0).inverse();
      for (const auto& [id, T] : w.T_w_tag) {
        TagMapEntry e;
        e.id = id;
        e.size = w.size.at(id);
        e.T_ref_tag = T_ref_w * T;
        e.covariance = (id == 0 ? 0.0 : 1e-8) * Mat6::Identity();  // 0.1 mm, 0.006 deg
        m.tags.push_back(e);
      }
      ekf.loadMap(m, mode);
    };
    const RunStats st = run(10.0, 3, {}, 3.0, setup);
    std::printf("map %s: pos RMSE %.2f mm, rot RMSE %.3f deg, tags max %.3f mm\n",
                mode == MapPriorMode::Fixed ? "fixed" : "with covariance", st.pos_rmse * 1e3, st.rot_rmse_deg,
                st.max_tag_pos_err * 1e3);
    EXPECT_TRUE(st.spd_throughout);
    EXPECT_LT(st.pos_rmse, 3e-3);
    EXPECT_LT(st.rot_rmse_deg, 0.2);
    EXPECT_LT(st.max_tag_pos_err, 5e-4);
    EXPECT_EQ(st.counters.tags_initialised, 0);  // nothing new: every tag came from the map
    EXPECT_EQ(st.counters.reinitialisations, 0);
  }
}

// before start-up: frames are skipped, priors need an initialised filter
TEST(TagEkf, NoFramesBeforeImuAndStateAccessors) {
  const Calibration calib = viSensor();
  TagEkf ekf(calib, testConfig());
  EXPECT_FALSE(ekf.initialised());
  ekf.addFrame(0, {});
  EXPECT_FALSE(ekf.initialised());
  EXPECT_EQ(ekf.counters().frames_skipped, 1);
  EXPECT_THROW(ekf.setTagPrior(3, Pose(), Mat6::Identity()), ConfigError);
  EXPECT_FALSE(ekf.tagPose(0).has_value());
}


// ---------------------------------------------------------------------------------------------------------------
// tag initialisation and start-up: the filter's covariance after augmentation equals the one from numerical
// Jacobians of the whole chain (IMU pose, extrinsics, corner pixels -> PnP -> composed pose)

// best PnP solution for corners, nearest to `near` if given
Pose pnpNear(const TagDetection& d, double size, const CameraModel& cam, const Pose* near) {
  const auto sols = solveTagPnp(d.corners_px, size, cam, 1.0);
  EXPECT_FALSE(sols.empty());
  if (!near) return sols.front().T_cam_tag;
  size_t best = 0;
  for (size_t i = 1; i < sols.size(); ++i)
    if (boxminus(sols[i].T_cam_tag, *near).norm() < boxminus(sols[best].T_cam_tag, *near).norm()) best = i;
  return sols[best].T_cam_tag;
}

// numerical Jacobian of g(corners) (8 pixel coordinates) in the tangent of the result
template <class F>
Eigen::Matrix<double, 6, 8> cornerJacobian(const TagDetection& d, const F& g) {
  const double h = 1e-4;
  const Pose g0 = g(d);
  Eigen::Matrix<double, 6, 8> J;
  for (int k = 0; k < 8; ++k) {
    TagDetection a = d, b = d;
    a.corners_px[k / 2][k % 2] += h;
    b.corners_px[k / 2][k % 2] -= h;
    J.col(k) = (boxminus(g(a), g0) - boxminus(g(b), g0)) / (2 * h);
  }
  return J;
}

// numerical Jacobian of g(T) in the tangents of T and of the result
template <class F>
Mat6 poseJacobian(const Pose& T, const F& g) {
  const double h = 1e-6;
  const Pose g0 = g(T);
  Mat6 J;
  for (int k = 0; k < 6; ++k) {
    const Vec6 e = Vec6::Unit(k) * h;
    J.col(k) = (boxminus(g(boxplus(T, e)), g0) - boxminus(g(boxplus(T, Vec6(-e))), g0)) / (2 * h);
  }
  return J;
}

double relErr(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a - b).norm() / b.norm(); }

// feed noise-free IMU of the analytic world for [t0, t1] at 200 Hz, and frames of the listed tags every 10 samples
void feedWorld(TagEkf& ekf, const World& w, const CameraModel& cam, double t0, double t1, const std::vector<int>& ids) {
  const double dt = 0.005;
  for (int k = 0; t0 + k * dt <= t1 + 1e-12; ++k) {
    const double t = t0 + k * dt;
    ImuSample s;
    s.t_ns = static_cast<int64_t>(std::llround(t * 1e9));
    s.gyro = w.rate(t);
    s.accel = w.rot(t).transpose() * (w.acc(t) - Vec3(0, 0, -kG));
    ekf.addImu(s);
    if (k % 10 != 0) continue;
    std::vector<TagDetection> dets;
    for (int id : ids) {
      TagDetection d;
      if (project(w, cam, t, id, &d)) dets.push_back(d);
    }
    ekf.addFrame(s.t_ns, dets);
  }
}

TEST(TagEkf, StartUpCovarianceMatchesNumericalChain) {
  const Calibration calib = viSensor();
  const World w = makeWorld(calib);
  FilterConfig cfg = testConfig();
  cfg.extrinsics.estimate = true;
  cfg.extrinsics.sigma_pos = 0.004;
  cfg.extrinsics.sigma_rot = 0.006;
  TagEkf ekf(calib, cfg);
  // IMU only for the gravity window, then the first frame sees the reference tag: start-up
  feedWorld(ekf, w, calib.camera, 0.0, 0.3, {});
  ASSERT_FALSE(ekf.initialised());
  const double t = 0.3;
  TagDetection d0;
  ASSERT_TRUE(project(w, calib.camera, t, 0, &d0));
  ekf.addFrame(static_cast<int64_t>(std::llround(t * 1e9)), {d0});
  ASSERT_TRUE(ekf.initialised());
  ASSERT_EQ(ekf.stateDim(), ekf::kImuDim + 6);
  const Eigen::MatrixXd& P = ekf.covarianceAtLastFrame();
  const int e = ekf::kImuDim;

  // T_ref_imu = T_ref_tag0 (identity) * PnP(corners)^-1 * T_imu_cam^-1
  const Pose E = calib.T_imu_cam;
  const Pose C0 = pnpNear(d0, 0.1, calib.camera, nullptr);
  const auto J_z = cornerJacobian(d0, [&](const TagDetection& d) {
    return Pose(pnpNear(d, 0.1, calib.camera, &C0).inverse() * E.inverse());
  });
  const Mat6 J_E = poseJacobian(E, [&](const Pose& Ex) { return Pose(C0.inverse() * Ex.inverse()); });
  Mat6 P_E = Mat6::Zero();
  P_E.diagonal() << 1.6e-5, 1.6e-5, 1.6e-5, 3.6e-5, 3.6e-5, 3.6e-5;
  const double s2 = cfg.update.sigma_px * cfg.update.sigma_px;
  const Mat6 P_xx = s2 * J_z * J_z.transpose() + J_E * P_E * J_E.transpose();
  const Mat6 P_xe = J_E * P_E;
  const double e_xx = relErr(P.topLeftCorner<6, 6>(), P_xx), e_xe = relErr(P.block<6, 6>(0, e), P_xe);
  std::printf("start-up chain: relative error pose block %.2e, pose-extrinsics block %.2e\n", e_xx, e_xe);
  EXPECT_LT(e_xx, 1e-4);
  EXPECT_LT(e_xe, 1e-4);
  EXPECT_LT(relErr(P.block<6, 6>(e, e), P_E), 1e-12);
  // the pose really came from this chain
  EXPECT_LT(boxminus(ekf.state().T_ref_imu, Pose(C0.inverse() * E.inverse())).norm(), 1e-9);
}

TEST(TagEkf, NewTagAugmentationMatchesNumericalChain) {
  const Calibration calib = viSensor();
  const World w = makeWorld(calib);
  FilterConfig cfg = testConfig();
  cfg.extrinsics.estimate = true;
  TagEkf ekf(calib, cfg);
  // the first frame after 3 s that sees tag 17
  double t = 3.0;
  TagDetection d;
  while (t < 20.0 && !project(w, calib.camera, t, 17, &d)) t += 0.05;
  ASSERT_LT(t, 20.0);
  // converge on tags 0 and 5 until then; then augment the state with tag 17 from that view's PnP
  feedWorld(ekf, w, calib.camera, 0.0, t, {0, 5});
  ASSERT_TRUE(ekf.initialised());
  ASSERT_EQ(ekf.tagIds().size(), 1u);
  ekf::EkfState s = ekf.ekfState();
  const Eigen::MatrixXd P0 = s.P;
  const int n0 = static_cast<int>(P0.rows());
  const Pose X = s.x.imu.T_ref_imu, E = s.x.T_imu_cam();
  const Pose C0 = pnpNear(d, 0.14, calib.camera, nullptr);
  Mat6 Sigma = Mat6::Zero();
  for (const auto& sol : solveTagPnp(d.corners_px, 0.14, calib.camera, cfg.update.sigma_px))
    if (boxminus(sol.T_cam_tag, C0).norm() < 1e-12) Sigma = sol.covariance;
  ekf::augmentTag(s, 17, C0, Sigma, calib.camera, 0.14, ekf::CornerNoiseModel({}, cfg.update.sigma_px));
  ASSERT_EQ(s.x.tagIds().size(), 2u);
  ASSERT_EQ(s.x.tagIds()[1], 17);
  const Eigen::MatrixXd& P1 = s.P;
  const int o = ekf::kImuDim + 6;  // slot of the new tag, before the extrinsics
  ASSERT_EQ(s.x.tagIndex(17), o);
  const int e0 = n0 - 6;           // extrinsics before / after
  const int e1 = n0;
  ASSERT_EQ(s.x.extrinsicsIndex(), e1);

  // T_ref_tag = T_ref_imu * T_imu_cam * PnP(corners), all Jacobians numerical
  const Mat6 J_X = poseJacobian(X, [&](const Pose& Xx) { return Pose(Xx * E * C0); });
  const Mat6 J_E = poseJacobian(E, [&](const Pose& Ex) { return Pose(X * Ex * C0); });
  const auto J_z = cornerJacobian(d, [&](const TagDetection& dd) {
    return Pose(X * E * pnpNear(dd, 0.14, calib.camera, &C0));
  });
  // J over the whole old state: IMU pose and extrinsics columns
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(6, n0);
  J.leftCols<6>() = J_X;
  J.middleCols<6>(e0) = J_E;
  const Eigen::MatrixXd P_tt = J * P0 * J.transpose() + cfg.update.sigma_px * cfg.update.sigma_px * J_z * J_z.transpose();
  const Eigen::MatrixXd P_tx = J * P0;
  // new layout: [old IMU + tags (o cols) | new tag | extrinsics]
  Eigen::MatrixXd P_tx_filter(6, n0);
  P_tx_filter << P1.block(o, 0, 6, o), P1.block(o, e1, 6, 6);
  const double e_tt = relErr(P1.block<6, 6>(o, o), P_tt), e_tx = relErr(P_tx_filter, P_tx);
  std::printf("new-tag chain: relative error tag block %.2e, cross block %.2e\n", e_tt, e_tx);
  EXPECT_LT(e_tt, 1e-4);
  EXPECT_LT(e_tx, 1e-4);
  // the old blocks are untouched
  EXPECT_LT(relErr(P1.topLeftCorner(o, o), P0.topLeftCorner(o, o)), 1e-14);
  EXPECT_LT(relErr(P1.bottomRightCorner(6, 6), P0.bottomRightCorner(6, 6)), 1e-14);
  EXPECT_LT(boxminus(s.x.tag(17), Pose(X * E * C0)).norm(), 1e-9);
}

// the same augmentation under the Gauss-Markov corner model: the view's corners carry the tag's own offsets and
// the shared ones, so the new block is correlated with both through the PnP's numerical corner Jacobian J_z
// (corner error Q c + Q_s g + n: tag error -J_z (Q c + Q_s g) - J_z n), and its white part is the model's
TEST(TagEkf, NewTagAugmentationWithCornerOffsetsMatchesNumericalChain) {
  const Calibration calib = viSensor();
  const World w = makeWorld(calib);
  FilterConfig cfg = testConfig();
  double t = 3.0;
  TagDetection d;
  while (t < 20.0 && !project(w, calib.camera, t, 17, &d)) t += 0.05;
  ASSERT_LT(t, 20.0);
  TagEkf ekf(calib, cfg);
  feedWorld(ekf, w, calib.camera, 0.0, t, {0, 5});
  ASSERT_TRUE(ekf.initialised());
  ekf::CornerNoiseOptions opt;
  opt.model = ekf::CornerNoiseOptions::Model::GaussMarkov;
  opt.white_px = {{0.05, 0.06, 0.07}};
  opt.tag_sigma_px = {{0.03, 0.02, 0.025, 0.01}};
  opt.tag_time_s = {{0.4, 0.3, 0.3, 0.2}};
  opt.shared_sigma_px = {{0.01, 0.02, 0.015}};
  opt.shared_time_s = {{0.4, 0.4, 0.4}};
  const ekf::CornerNoiseModel model(opt, 1.0);
  ekf::EkfState s = ekf.ekfState();
  s.addSharedOffsets(Vec3(0.01, 0.02, 0.015));
  Vec6 sig;
  for (int j = 0; j < 6; ++j) sig(j) = model.tagSigma(j);
  s.addTagOffsets(17, sig);
  // correlate the offsets with the pose, as updates do
  const int g = s.x.sharedOffsetIndex(), oc = s.x.tagOffsetIndex(17);
  s.P(0, g + 1) = s.P(g + 1, 0) = 0.3 * std::sqrt(s.P(0, 0) * s.P(g + 1, g + 1));
  s.P(4, oc + 2) = s.P(oc + 2, 4) = -0.2 * std::sqrt(s.P(4, 4) * s.P(oc + 2, oc + 2));
  const Eigen::MatrixXd P0 = s.P;
  const int n0 = static_cast<int>(P0.rows());
  const Pose X = s.x.imu.T_ref_imu, E = s.x.T_imu_cam();
  const Pose C0 = pnpNear(d, 0.14, calib.camera, nullptr);
  ekf::augmentTag(s, 17, C0, Mat6::Identity(), calib.camera, 0.14, model);
  const int o = s.x.tagIndex(17);
  ASSERT_EQ(o, ekf::kImuDim + 6);

  Vec8 z;
  Mat8x6 J;
  ASSERT_TRUE(predictCorners(calib.camera, Pose(), Pose(), C0, 0.14, &z, nullptr, &J));
  const Eigen::Matrix<double, 8, 6> Q = cornerModeBasis(z, J);
  const Mat6 J_X = poseJacobian(X, [&](const Pose& Xx) { return Pose(Xx * E * C0); });
  const auto J_z = cornerJacobian(d, [&](const TagDetection& dd) {
    return Pose(X * E * pnpNear(dd, 0.14, calib.camera, &C0));
  });
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(6, n0);
  A.leftCols<6>() = J_X;
  A.middleCols<3>(g) = -J_z * Q.leftCols<3>();
  A.middleCols<6>(oc) = -J_z * Q;
  const Eigen::MatrixXd P_tt = A * P0 * A.transpose() + J_z * model.whiteCovariance(Q) * J_z.transpose();
  const Eigen::MatrixXd P_tx = A * P0;
  // new layout: [IMU + tag 5 (o cols) | new tag | shared offsets | tag offsets]
  Eigen::MatrixXd P_tx_filter(6, n0);
  P_tx_filter << s.P.block(o, 0, 6, o), s.P.block(o, o + 6, 6, n0 - o);
  const double e_tt = relErr(s.P.block<6, 6>(o, o), P_tt), e_tx = relErr(P_tx_filter, P_tx);
  std::printf("new-tag chain with corner offsets: relative error tag block %.2e, cross block %.2e\n", e_tt, e_tx);
  EXPECT_LT(e_tt, 1e-4);
  EXPECT_LT(e_tx, 1e-4);
  // the basis is a full orthonormal one here, so the offset columns of A are not trivially zero
  EXPECT_LT((Q.transpose() * Q - Mat6::Identity()).norm(), 1e-9);
}

// start with a camera-IMU calibration off by 5 mm and 0.5 deg; online extrinsics converge to the true one
TEST(TagEkf, OnlineExtrinsicsConvergeFromPerturbedCalibration) {
  const Vec6 offset = (Vec6() << 0.004, -0.003, 0.002, 0.006, -0.004, 0.005).finished();
  Variation var;
  var.config = [](FilterConfig& c) {
    c.extrinsics.estimate = true;
    c.extrinsics.sigma_pos = 0.01;
    c.extrinsics.sigma_rot = 0.01;
  };
  var.filter_calibration = [&](Calibration& c) { c.T_imu_cam = boxplus(c.T_imu_cam, offset); };
  Vec6 err = Vec6::Zero();
  Mat6 cov = Mat6::Zero();
  var.after_frame = [&](double, const TagEkf& ekf, const World& w) {
    err = boxminus(w.T_imu_cam, ekf.state().T_imu_cam);
    const Eigen::MatrixXd& P = ekf.covarianceAtLastFrame();
    cov = P.bottomRightCorner<6, 6>();
  };
  // rotation excites the lever arm: twice the default wobble (up to 0.6 rad about the optical axis)
  var.wobble = 2.0;
  const RunStats st = run(30.0, 5, {}, 5.0, {}, var);
  const double ep = err.head<3>().norm(), er = err.tail<3>().norm() * 180 / M_PI;
  const double nees = err.dot(cov.llt().solve(err));
  std::printf("online extrinsics: start %.1f mm / %.2f deg off, end %.2f mm / %.4f deg (sigma %.2f mm / %.4f deg), "
              "NEES %.2f (d=6), pos RMSE %.2f mm\n",
              offset.head<3>().norm() * 1e3, offset.tail<3>().norm() * 180 / M_PI, ep * 1e3, er,
              std::sqrt(cov.topLeftCorner<3, 3>().trace()) * 1e3,
              std::sqrt(cov.bottomRightCorner<3, 3>().trace()) * 180 / M_PI, nees, st.pos_rmse * 1e3);
  // the rotation is well observed and converges; the lever arm only shows through omega^2 r and alpha x r
  // (~0.5 mm/s^2 here, at the accelerometer noise floor), so its translation is weakly observable: require
  // consistency and a shrinking covariance, not millimetres
  const double sig_t = std::sqrt(cov.topLeftCorner<3, 3>().trace());
  EXPECT_TRUE(st.spd_throughout);
  EXPECT_LT(er, 0.15);                          // from 0.50 deg (3 sigma of the final covariance ~0.16 deg)
  EXPECT_LT(nees, 22.5);                        // chi2_6(0.999): the reported covariance covers the error
  EXPECT_LT(sig_t, 0.5 * std::sqrt(3) * 0.01);  // translation sigma at most half its initial 17 mm
  EXPECT_LT(ep, 3.0 * sig_t);
  EXPECT_LT(st.pos_rmse, 1e-2);  // the IMU position absorbs the remaining lever-arm error
}

// an IMU glitch (0.1 s of 15 m/s^2 extra specific force) throws the pose off by decimetres: the reference tag is
// gated three times, the IMU pose is re-seeded from its PnP, and the filter converges again
TEST(TagEkf, ReferenceTagRejectedThriceReseedsImuPose) {
  Variation var;
  var.imu = [](double t, ImuSample& s) {
    if (t >= 8.0 && t < 8.1) s.accel += Vec3(15.0, 0.0, 0.0);
  };
  int ref_reinit = 0;
  double reseed_t = -1, err_before = 0, err_after = 0, sigma_after = 0;
  var.after_frame = [&](double t, const TagEkf& ekf, const World& w) {
    const Pose truth = w.T_w_tag.at(0).inverse() * w.T_w_imu(t);
    const double e = (ekf.state().T_ref_imu.p - truth.p).norm();
    for (const auto& u : ekf.lastUpdates()) {
      if (u.tag_id == 0 && u.reinitialised) {
        ++ref_reinit;
        reseed_t = t;
        err_after = e;
        sigma_after = std::sqrt(ekf.poseCovariance().topLeftCorner<3, 3>().trace());
      }
      if (u.tag_id == 0 && !u.accepted && ref_reinit == 0) err_before = std::max(err_before, e);
    }
  };
  const RunStats st = run(20.0, 6, {}, 12.0, {}, var);
  std::printf("re-seed: ref tag re-seeded %d x at t = %.2f s, error %.1f cm before, %.2f mm right after (sigma "
              "%.2f mm); RMSE from 12 s %.2f mm, tags max %.3f mm, reinit total %ld\n",
              ref_reinit, reseed_t, err_before * 1e2, err_after * 1e3, sigma_after * 1e3, st.pos_rmse * 1e3,
              st.max_tag_pos_err * 1e3, st.counters.reinitialisations);
  EXPECT_EQ(ref_reinit, 1);
  EXPECT_GT(reseed_t, 8.0);
  EXPECT_LT(reseed_t, 8.5);  // three frames after the glitch reaches the gate
  EXPECT_GT(err_before, 0.02);  // the glitch really lost the pose
  // PnP of one 10 cm tag at 0.6 m: its tilt error times the distance moves the camera by centimetres; the
  // re-seeded covariance must cover that
  EXPECT_LT(err_after, 3.0 * sigma_after);
  EXPECT_LT(sigma_after, 0.05);
  EXPECT_TRUE(st.spd_throughout);
  EXPECT_LT(st.pos_rmse, 5e-3);
  EXPECT_LT(st.max_tag_pos_err, 1e-3);  // the estimated tags survived the glitch
}

// motion blur shrinks a quad: the reference tag's detections shrunk by 3 px for 1 s while the other tags of the
// same frames are fine. The reference is gated again and again, but the other tags confirm the pose, so the pose is
// never re-seeded from the shrunk views (which would throw it centimetres off) and stays within millimetres
TEST(TagEkf, BadReferenceDetectionsWhileOtherTagsAgreeKeepThePose) {
  long ref_gated = 0;
  double worst = 0;
  int reseeds = 0;
  const Hook shrink = [&](int, double t, TagEkf&, std::vector<TagDetection>& dets) {
    if (t < 10.0 || t >= 11.0) return;
    for (auto& d : dets) {
      if (d.id != 0) continue;
      Vec2 c = Vec2::Zero();
      for (const auto& p : d.corners_px) c += 0.25 * p;
      for (auto& p : d.corners_px) p -= 3.0 * (p - c).normalized();
    }
  };
  Variation var;
  var.after_frame = [&](double t, const TagEkf& ekf, const World& w) {
    if (t < 10.0 || t >= 11.5) return;
    const Pose truth = w.T_w_tag.at(0).inverse() * w.T_w_imu(t);
    worst = std::max(worst, (ekf.state().T_ref_imu.p - truth.p).norm());
    for (const auto& u : ekf.lastUpdates())
      if (u.tag_id == 0) {
        ref_gated += u.accepted ? 0 : 1;
        reseeds += u.reinitialised ? 1 : 0;
      }
  };
  const RunStats st = run(14.0, 8, shrink, 5.0, {}, var);
  std::printf("shrunk reference views: %ld gated, %d re-seeds, worst position error 10-11.5 s %.2f mm, RMSE %.2f mm\n",
              ref_gated, reseeds, worst * 1e3, st.pos_rmse * 1e3);
  EXPECT_GE(ref_gated, 10);  // the shrunk views really fail the gate
  EXPECT_EQ(reseeds, 0);
  EXPECT_LT(worst, 5e-3);
  EXPECT_TRUE(st.spd_throughout);
}

}  // namespace
}  // namespace tagvio
