// trajectories: exact derivatives against finite differences, motion envelopes of the presets, TUM spline fit
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <unistd.h>

#include "tagvio/core/errors.hpp"
#include "tagvio/sim/trajectory.hpp"

namespace tagvio::sim {
namespace {

// rotation vector of R (Eigen's angle-axis, accurate near identity)
Vec3 logR(const Mat3& R) {
  const Eigen::AngleAxisd aa{Quat(R)};
  return aa.angle() * aa.axis();
}

// the EuRoC cam0 extrinsic, rounded (camera in the IMU frame)
Pose eurocImuCam() {
  Mat3 R;
  R << 0.0148655429818, -0.999880929698, 0.00414029679422, 0.999557249008, 0.0149672133247, 0.025715529948,
      -0.0257744366974, 0.00375618835797, 0.999660727178;
  return Pose(R, Vec3(-0.0216401454975, -0.064676986768, 0.00981073058949));
}

MotionAnchor tableAnchor() {
  MotionAnchor a;
  a.target = Vec3(0.2, -0.1, 0.0);
  a.distance = 1.0;
  a.spread = 0.3;
  a.T_imu_cam = eurocImuCam();
  a.normal = Vec3::UnitZ();
  return a;
}

MotionAnchor wallAnchor() {
  MotionAnchor a = tableAnchor();
  a.target = Vec3(2.0, 0.5, 1.2);
  a.normal = Vec3(-1.0, 0.2, 0.0);  // wall facing -x, slightly turned
  a.distance = 1.8;
  a.spread = 0.45;
  return a;
}

// a tight layout seen close up, like Scene::anchor() gives for a small table (spread / distance ~ 0.44)
MotionAnchor closeAnchor() {
  MotionAnchor a = tableAnchor();
  a.distance = 0.8;
  a.spread = 0.35;
  return a;
}

// largest deviation of the exact derivatives from central differences over a trajectory
struct DerivativeErrors {
  double v = 0, a = 0, a2 = 0, w = 0, alpha = 0, ortho = 0;
};

DerivativeErrors derivativeErrors(const Trajectory& traj, int n_times) {
  DerivativeErrors e;
  const double h = 1e-4, h2 = 1e-3;
  for (int i = 0; i < n_times; ++i) {
    const double t = 2 * h2 + (traj.duration() - 4 * h2) * (i + 0.5) / n_times;
    const TrajectorySample s = traj.sample(t);
    const TrajectorySample sp = traj.sample(t + h), sm = traj.sample(t - h);
    const TrajectorySample sp2 = traj.sample(t + h2), sm2 = traj.sample(t - h2);
    const Vec3 v_fd = (sp.T_world_imu.p - sm.T_world_imu.p) / (2 * h);
    const Vec3 a_fd = (sp.v_world - sm.v_world) / (2 * h);
    const Vec3 a2_fd = (sp2.T_world_imu.p - 2 * s.T_world_imu.p + sm2.T_world_imu.p) / (h2 * h2);
    const Vec3 w_fd = logR(sm.T_world_imu.R().transpose() * sp.T_world_imu.R()) / (2 * h);
    const Vec3 al_fd = (sp.omega_imu - sm.omega_imu) / (2 * h);
    e.v = std::max(e.v, (v_fd - s.v_world).norm());
    e.a = std::max(e.a, (a_fd - s.a_world).norm());
    e.a2 = std::max(e.a2, (a2_fd - s.a_world).norm());
    e.w = std::max(e.w, (w_fd - s.omega_imu).norm());
    e.alpha = std::max(e.alpha, (al_fd - s.alpha_imu).norm());
    e.ortho = std::max(e.ortho, std::abs(s.T_world_imu.q.norm() - 1.0));
  }
  return e;
}

class PresetTest : public ::testing::TestWithParam<std::string> {};

TEST_P(PresetTest, DerivativesMatchCentralDifferences) {
  for (const MotionAnchor& anchor : {tableAnchor(), wallAnchor(), closeAnchor()}) {
    const auto traj = makePresetTrajectory(GetParam(), anchor, 60.0);
    ASSERT_EQ(traj->name(), GetParam());
    ASSERT_DOUBLE_EQ(traj->duration(), 60.0);
    const DerivativeErrors e = derivativeErrors(*traj, 400);
    std::printf("[%s] max |fd - exact|: v %.2e m/s, a %.2e (2nd diff of p %.2e) m/s^2, w %.2e rad/s, "
                "alpha %.2e rad/s^2\n", GetParam().c_str(), e.v, e.a, e.a2, e.w, e.alpha);
    // truncation ~h^2 |d3|/6 ~ 1e-7 relative and round-off ~1e-12 for h = 1e-4
    EXPECT_LT(e.v, 1e-6);
    EXPECT_LT(e.a, 1e-5);
    EXPECT_LT(e.a2, 1e-4);
    EXPECT_LT(e.w, 1e-6);
    EXPECT_LT(e.alpha, 1e-5);
    EXPECT_LT(e.ortho, 1e-12);
  }
}

// peak angular rate and acceleration over a run sampled at 200 Hz
struct Peaks {
  double w = 0, a = 0, v = 0, alpha = 0;
};
Peaks peaks(const Trajectory& traj) {
  Peaks p;
  for (double t = 0; t <= traj.duration(); t += 0.005) {
    const TrajectorySample s = traj.sample(t);
    p.w = std::max(p.w, s.omega_imu.norm());
    p.a = std::max(p.a, s.a_world.norm());
    p.v = std::max(p.v, s.v_world.norm());
    p.alpha = std::max(p.alpha, s.alpha_imu.norm());
  }
  return p;
}

TEST(Trajectory, FastPeaksAreLikeRcarsDataset1) {
  for (const MotionAnchor& anchor : {tableAnchor(), wallAnchor(), closeAnchor()}) {
    const Peaks p = peaks(*makePresetTrajectory("fast", anchor, 60.0));
    std::printf("[fast] peaks: |w| %.2f rad/s, |a| %.2f m/s^2, |v| %.2f m/s, |alpha| %.1f rad/s^2\n", p.w, p.a,
                p.v, p.alpha);
    EXPECT_GE(p.w, 2.0);
    EXPECT_LE(p.w, 3.0);
    EXPECT_GE(p.a, 7.0);
    EXPECT_LE(p.a, 13.0);
  }
}

TEST(Trajectory, HandheldPeaksAreGentle) {
  for (const MotionAnchor& anchor : {tableAnchor(), wallAnchor(), closeAnchor()}) {
    const Peaks p = peaks(*makePresetTrajectory("handheld", anchor, 60.0));
    std::printf("[handheld] peaks: |w| %.2f rad/s, |a| %.2f m/s^2, |v| %.2f m/s, |alpha| %.1f rad/s^2\n", p.w,
                p.a, p.v, p.alpha);
    EXPECT_GE(p.w, 0.5);
    EXPECT_LE(p.w, 1.0);
    EXPECT_GE(p.a, 1.0);
    EXPECT_LE(p.a, 2.0);
  }
}

// the camera looks at the target: optical axis angle, pixel of the target in a 752x480 pinhole, distance
struct ViewStats {
  double max_axis_deg = 0, min_dist = 1e9, max_dist = 0;
  bool target_in_image = true;
};
ViewStats viewStats(const Trajectory& traj, const MotionAnchor& anchor) {
  ViewStats v;
  const double f = 457.0, cx = 375.5, cy = 239.5, margin = 60.0;
  for (double t = 0; t <= traj.duration(); t += 0.01) {
    const TrajectorySample s = traj.sample(t);
    const Mat3 R_world_cam = s.T_world_imu.R() * anchor.T_imu_cam.R();
    const Vec3 p_world_cam = s.T_world_imu.R() * anchor.T_imu_cam.p + s.T_world_imu.p;
    const Vec3 to_target = anchor.target - p_world_cam;
    const Vec3 axis = R_world_cam.col(2);
    v.max_axis_deg = std::max(v.max_axis_deg, std::acos(std::clamp(axis.dot(to_target.normalized()), -1.0, 1.0)) *
                                                  180.0 / M_PI);
    v.min_dist = std::min(v.min_dist, to_target.norm());
    v.max_dist = std::max(v.max_dist, to_target.norm());
    const Vec3 pc = R_world_cam.transpose() * to_target;
    const double u = cx + f * pc.x() / pc.z(), w = cy + f * pc.y() / pc.z();
    if (!(pc.z() > 0 && u > margin && u < 752 - margin && w > margin && w < 480 - margin))
      v.target_in_image = false;
  }
  return v;
}

TEST_P(PresetTest, CameraKeepsTheTargetInView) {
  for (const MotionAnchor& anchor : {tableAnchor(), wallAnchor(), closeAnchor()}) {
    const auto traj = makePresetTrajectory(GetParam(), anchor, 60.0);
    const ViewStats v = viewStats(*traj, anchor);
    std::printf("[%s] optical axis to target <= %.2f deg, distance [%.3f, %.3f] m (nominal %.2f)\n",
                GetParam().c_str(), v.max_axis_deg, v.min_dist, v.max_dist, anchor.distance);
    EXPECT_LT(v.max_axis_deg, 10.0);  // design goal; the 752x480, fy 457 view has a half-fov of 27.7 deg vertically
    EXPECT_TRUE(v.target_in_image) << "target within 60 px of the image border";
    EXPECT_GT(v.min_dist, 0.75 * anchor.distance);
    EXPECT_LT(v.max_dist, 1.25 * anchor.distance);
  }
}

INSTANTIATE_TEST_SUITE_P(AllPresets, PresetTest, ::testing::ValuesIn(presetTrajectoryNames()));

TEST(Trajectory, HandheldOpticalAxisWithin25DegFor60s) {
  const MotionAnchor anchor = tableAnchor();
  const ViewStats v = viewStats(*makePresetTrajectory("handheld", anchor, 60.0), anchor);
  EXPECT_LT(v.max_axis_deg, 25.0);
}

TEST(Trajectory, OrbitCirclesTheTarget) {
  const MotionAnchor anchor = tableAnchor();
  const auto traj = makePresetTrajectory("orbit", anchor, 40.0);
  // the horizontal bearing of the camera turns by more than a full circle in 40 s
  double turned = 0, prev = 0;
  for (double t = 0; t <= 40.0; t += 0.05) {
    const TrajectorySample s = traj->sample(t);
    const Vec3 c = s.T_world_imu * anchor.T_imu_cam.p - anchor.target;
    const double bearing = std::atan2(c.y(), c.x());
    if (t > 0) turned += std::remainder(bearing - prev, 2 * M_PI);
    prev = bearing;
    EXPECT_GT(c.z(), 0.4 * anchor.distance);  // above the table
  }
  EXPECT_GT(std::abs(turned), 2 * M_PI);
}

TEST(Trajectory, RejectsUnknownPresetAndOutOfRangeTimes) {
  EXPECT_THROW(makePresetTrajectory("warp", tableAnchor(), 10.0), ConfigError);
  EXPECT_THROW(makePresetTrajectory("handheld", tableAnchor(), 0.0), ConfigError);
  const auto traj = makePresetTrajectory("handheld", tableAnchor(), 10.0);
  EXPECT_NO_THROW(traj->sample(0.0));
  EXPECT_NO_THROW(traj->sample(10.0));
  EXPECT_THROW(traj->sample(-0.001), ConfigError);
  EXPECT_THROW(traj->sample(10.001), ConfigError);
  MotionAnchor bad = tableAnchor();
  bad.normal = Vec3::Zero();
  EXPECT_THROW(makePresetTrajectory("orbit", bad, 10.0), ConfigError);
  bad = tableAnchor();
  bad.distance = -1.0;
  EXPECT_THROW(makePresetTrajectory("handheld", bad, 10.0), ConfigError);
}

// ---- TUM files

class TempFile {
 public:
  explicit TempFile(const std::string& name)
      : path_((std::filesystem::temp_directory_path() / ("tagvio_motion_" + std::to_string(::getpid()) + "_" + name))
                  .string()) {}
  ~TempFile() { std::filesystem::remove(path_); }
  const std::string& path() const { return path_; }
  void write(const std::string& text) const { std::ofstream(path_) << text; }

 private:
  std::string path_;
};

// waypoints from the smooth "handheld" motion at 10 Hz, with a time offset like real stamps
std::string tumFromPreset(const Trajectory& src, double rate, double t_offset) {
  std::string out = "# timestamp tx ty tz qx qy qz qw\n";
  char buf[512];
  for (int k = 0; k * (1.0 / rate) <= src.duration() + 1e-12; ++k) {
    const TrajectorySample s = src.sample(k / rate);
    const Quat& q = s.T_world_imu.q;
    std::snprintf(buf, sizeof(buf), "%.9f %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", t_offset + k / rate,
                  s.T_world_imu.p.x(), s.T_world_imu.p.y(), s.T_world_imu.p.z(), q.x(), q.y(), q.z(), q.w());
    out += buf;
  }
  return out;
}

TEST(TumTrajectory, PassesThroughWaypointsAndFollowsTheMotion) {
  const auto src = makePresetTrajectory("handheld", tableAnchor(), 10.0);
  const double rate = 10.0, t_offset = 1000.0;
  TempFile f("fit.txt");
  f.write(tumFromPreset(*src, rate, t_offset));
  const auto tum = loadTumTrajectory(f.path());
  EXPECT_NEAR(tum->duration(), 10.0, 1e-9);
  double wp_p = 0, wp_r = 0, mid_p = 0, mid_r = 0;
  for (int k = 0; k <= 100; ++k) {
    const double t = k / rate;
    const TrajectorySample a = tum->sample(std::min(t, tum->duration())), b = src->sample(t);
    wp_p = std::max(wp_p, (a.T_world_imu.p - b.T_world_imu.p).norm());
    wp_r = std::max(wp_r, logR(b.T_world_imu.R().transpose() * a.T_world_imu.R()).norm());
    // between waypoints, away from the natural ends
    if (k >= 10 && k < 90) {
      const TrajectorySample am = tum->sample(t + 0.5 / rate), bm = src->sample(t + 0.5 / rate);
      mid_p = std::max(mid_p, (am.T_world_imu.p - bm.T_world_imu.p).norm());
      mid_r = std::max(mid_r, logR(bm.T_world_imu.R().transpose() * am.T_world_imu.R()).norm());
    }
  }
  std::printf("[tum] at waypoints: %.2e m, %.2e rad; mid-segment vs source: %.2e m, %.2e rad\n", wp_p, wp_r, mid_p,
              mid_r);
  EXPECT_LT(wp_p, 1e-9);
  EXPECT_LT(wp_r, 1e-8);
  // a 10 Hz quintic fit of a ~1 Hz motion is accurate to well below a millimetre
  EXPECT_LT(mid_p, 1e-4);
  EXPECT_LT(mid_r, 1e-4);
}

TEST(TumTrajectory, DerivativesMatchCentralDifferences) {
  const auto src = makePresetTrajectory("fast", wallAnchor(), 10.0);
  TempFile f("fd.txt");
  f.write(tumFromPreset(*src, 20.0, 0.0));
  const auto tum = loadTumTrajectory(f.path());
  const DerivativeErrors e = derivativeErrors(*tum, 333);
  std::printf("[tum] max |fd - exact|: v %.2e, a %.2e (%.2e), w %.2e, alpha %.2e\n", e.v, e.a, e.a2, e.w, e.alpha);
  EXPECT_LT(e.v, 1e-6);
  EXPECT_LT(e.a, 1e-4);
  EXPECT_LT(e.a2, 1e-3);
  EXPECT_LT(e.w, 1e-6);
  EXPECT_LT(e.alpha, 1e-4);
}

TEST(TumTrajectory, ThirdDerivativesAreContinuousAcrossKnots) {
  const auto src = makePresetTrajectory("fast", tableAnchor(), 5.0);
  const double rate = 20.0;
  TempFile f("c3.txt");
  f.write(tumFromPreset(*src, rate, 0.0));
  const auto tum = loadTumTrajectory(f.path());
  // one-sided differences of acceleration (jerk) and angular acceleration on both sides of every knot; for a C3
  // curve they differ by ~h |4th derivative|, a jump of the third derivative would show up at its full size
  const double h = 1e-6, hs = 2e-4;
  double jerk_jump = 0, jerk_peak = 0, snap_peak = 0, snap_jump = 0;
  double alpha_dot_jump = 0, alpha_dot_peak = 0, alpha_dd_peak = 0;
  for (int k = 1; k < 5 * rate; ++k) {
    const double t = k / rate;
    const TrajectorySample c = tum->sample(t), l = tum->sample(t - h), r = tum->sample(t + h);
    const Vec3 jl = (c.a_world - l.a_world) / h, jr = (r.a_world - c.a_world) / h;
    const Vec3 al = (c.alpha_imu - l.alpha_imu) / h, ar = (r.alpha_imu - c.alpha_imu) / h;
    jerk_jump = std::max(jerk_jump, (jl - jr).norm());
    alpha_dot_jump = std::max(alpha_dot_jump, (al - ar).norm());
    jerk_peak = std::max(jerk_peak, jl.norm());
    alpha_dot_peak = std::max(alpha_dot_peak, al.norm());
    // fourth derivatives from second differences on either side (the spline is C4: they agree too)
    const TrajectorySample l2 = tum->sample(t - 2 * hs), l1 = tum->sample(t - hs), r1 = tum->sample(t + hs),
                           r2 = tum->sample(t + 2 * hs);
    const Vec3 sl = (c.a_world - 2 * l1.a_world + l2.a_world) / (hs * hs);
    const Vec3 sr = (r2.a_world - 2 * r1.a_world + c.a_world) / (hs * hs);
    const Vec3 ql = (c.alpha_imu - 2 * l1.alpha_imu + l2.alpha_imu) / (hs * hs);
    snap_jump = std::max(snap_jump, (sl - sr).norm());
    snap_peak = std::max(snap_peak, std::max(sl.norm(), sr.norm()));
    alpha_dd_peak = std::max(alpha_dd_peak, ql.norm());
  }
  std::printf("[tum] across knots: jerk jump %.2e (peak %.1f m/s^3, snap %.0f m/s^4), d(alpha)/dt jump %.2e "
              "(peak %.1f rad/s^3, next %.0f rad/s^4), snap jump %.2e\n",
              jerk_jump, jerk_peak, snap_peak, alpha_dot_jump, alpha_dot_peak, alpha_dd_peak, snap_jump);
  // bound: 2 h |4th derivative| (truncation, with a factor 2 margin) + round-off 1e-16 |a| / h
  EXPECT_LT(jerk_jump, 2 * h * snap_peak + 1e-6);
  EXPECT_LT(alpha_dot_jump, 2 * h * alpha_dd_peak + 1e-6);
  // the C4 check is looser (second differences over 2e-4 s see the 5th derivative): 2 % of the peak
  EXPECT_LT(snap_jump, 0.02 * snap_peak);
}

TEST(TumTrajectory, MalformedFilesNameFileAndLine) {
  const std::string good = "0.0 0 0 0 0 0 0 1\n0.1 0.1 0 0 0 0 0 1\n";
  struct Case {
    std::string text, line;
  };
  const Case cases[] = {
      {good + "0.2 0.2 0 0 0 0 1\n", ":3:"},                                  // 7 fields
      {good + "0.2 0.2 0 nan 0 0 0 1\n", ":3:"},                              // NaN
      {"# header\n" + good + "0.1 0.2 0 0 0 0 0 1\n", ":4:"},                 // repeated time
      {"0.0 0 0 0 0 0 0 1\n-0.1 0.1 0 0 0 0 0 1\n", ":2:"},                   // decreasing time
      {good + "0.2 0.2 0 0x 0 0 0 1\n", ":3:"},                               // junk token
      {good + "0.2 0.2 0 0 0 0 0 0\n", ":3:"},                                // zero quaternion
      {good + "0.2 0.2 0 0 1 0 0 0\n", ":3:"},                                // 180 deg jump
  };
  for (const Case& c : cases) {
    TempFile f("bad.txt");
    f.write(c.text);
    try {
      loadTumTrajectory(f.path());
      ADD_FAILURE() << "no error for:\n" << c.text;
    } catch (const InputError& e) {
      EXPECT_THAT(e.what(), ::testing::HasSubstr(f.path() + c.line)) << e.what();
    }
  }
  TempFile one("one.txt");
  one.write("0.0 0 0 0 0 0 0 1\n");
  EXPECT_THROW(loadTumTrajectory(one.path()), InputError);
  EXPECT_THROW(loadTumTrajectory("/nonexistent/tagvio/traj.txt"), InputError);
}

}  // namespace
}  // namespace tagvio::sim

namespace tagvio::sim {
namespace {

// a Monte Carlo run started S seconds into the motion sees exactly that part of it
TEST(Trajectory, OffsetTrajectoryIsTheShiftedPartOfTheMotion) {
  auto full = makePresetTrajectory("handheld", tableAnchor(), 30.0);
  OffsetTrajectory shifted(makePresetTrajectory("handheld", tableAnchor(), 30.0), 12.5);
  EXPECT_NEAR(shifted.duration(), 17.5, 1e-12);
  for (double t : {0.0, 0.37, 5.0, 17.5}) {
    const TrajectorySample a = shifted.sample(t), b = full->sample(t + 12.5);
    EXPECT_LT((a.T_world_imu.p - b.T_world_imu.p).norm(), 1e-12) << t;
    EXPECT_LT((a.omega_imu - b.omega_imu).norm(), 1e-12) << t;
    EXPECT_LT((a.a_world - b.a_world).norm(), 1e-12) << t;
  }
  // and it is a different geometry from the unshifted start
  EXPECT_GT((shifted.sample(0.0).T_world_imu.p - full->sample(0.0).T_world_imu.p).norm(), 0.05);
  EXPECT_THROW(shifted.sample(17.6), ConfigError);
  EXPECT_THROW(OffsetTrajectory(makePresetTrajectory("handheld", tableAnchor(), 10.0), 10.0), ConfigError);
  EXPECT_THROW(OffsetTrajectory(makePresetTrajectory("handheld", tableAnchor(), 10.0), -1.0), ConfigError);
}

}  // namespace
}  // namespace tagvio::sim
