// TagEkf closed loop at the measurement level: an analytic trajectory over three tags, corners projected from the
// ground truth with seeded 0.5 px noise, IMU with seeded noise and bias walks from the Kalibr densities.
#include <cmath>
#include <functional>
#include <random>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "tagvio/errors.hpp"
#include "tagvio/filter.hpp"
#include "tagvio/pnp.hpp"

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
    return R0 * expSO3(Vec3(0.15 * std::sin(0.9 * t), 0.12 * std::sin(1.4 * t + 1.0), 0.3 * std::sin(0.6 * t)));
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
  c.reference_tag_id = 0;
  c.default_tag_size = 0.1;
  c.tag_sizes = {{17, 0.14}};
  c.sigma_px = 0.5;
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
  double nis_mean = 0;
  long nis_count = 0;
  bool spd_throughout = true;
  FilterCounters counters;
};

using Hook = std::function<void(int frame, double t, TagEkf& ekf, std::vector<TagDetection>& dets)>;

RunStats run(double duration, unsigned seed, const Hook& hook, double eval_after = 5.0,
             const std::function<void(TagEkf&, const World&)>& setup = {}) {
  const Calibration calib = viSensor();
  const World w = makeWorld(calib);
  TagEkf ekf(calib, testConfig());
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
    st.max_tag_rot_err_deg =
        std::max(st.max_tag_rot_err_deg, logSO3(truth.R().transpose() * est->R()).norm() * 180.0 / M_PI);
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
  EXPECT_TRUE(st.spd_throughout);
  EXPECT_LT(st.pos_rmse, 5e-3);
  EXPECT_LT(st.rot_rmse_deg, 0.3);
  EXPECT_LT(st.vel_rmse, 0.02);
  EXPECT_LT(st.max_tag_pos_err, 1e-3);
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

}  // namespace
}  // namespace tagvio
