// exact IMU against MuJoCo's own accelerometer/gyro sensors, noise statistics, determinism, sample clocks
#include <gtest/gtest.h>

#include <mujoco/mujoco.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "tagvio/core/errors.hpp"
#include "tagvio/sim/imu_model.hpp"
#include "tagvio/sim/mujoco_handles.hpp"
#include "tagvio/sim/trajectory.hpp"

namespace tagvio::sim {
namespace {

constexpr double kGravity = 9.81007;

Pose eurocImuCam() {
  Mat3 R;
  R << 0.0148655429818, -0.999880929698, 0.00414029679422, 0.999557249008, 0.0149672133247, 0.025715529948,
      -0.0257744366974, 0.00375618835797, 0.999660727178;
  return Pose(R, Vec3(-0.0216401454975, -0.064676986768, 0.00981073058949));
}

std::vector<MotionAnchor> anchors() {
  MotionAnchor table;
  table.target = Vec3(0.2, -0.1, 0.0);
  table.T_imu_cam = eurocImuCam();
  MotionAnchor wall = table;
  wall.target = Vec3(2.0, 0.5, 1.2);
  wall.normal = Vec3(-1.0, 0.2, 0.0);
  wall.distance = 1.8;
  wall.spread = 0.45;
  return {table, wall};
}

// ---- exact IMU

TEST(ExactImu, AtRestReadsGravityUp) {
  TrajectorySample s;
  ImuMeasurement m = exactImu(s, kGravity);
  EXPECT_NEAR((m.accel - Vec3(0, 0, kGravity)).norm(), 0.0, 1e-12);
  EXPECT_NEAR(m.gyro.norm(), 0.0, 1e-15);
  // imu rolled +90 deg about x: world up (z) is imu -y... R_world_imu maps imu y to world z, so up = imu +y
  s.T_world_imu = Pose(Quat(Eigen::AngleAxisd(M_PI / 2, Vec3::UnitX())), Vec3(1, 2, 3));
  s.a_world = Vec3(0.5, 0, 0);
  s.omega_imu = Vec3(0.1, -0.2, 0.3);
  m = exactImu(s, kGravity);
  EXPECT_NEAR((m.accel - Vec3(0.5, kGravity, 0)).norm(), 0.0, 1e-12);
  EXPECT_EQ(m.gyro, s.omega_imu);
}

// a free body carrying a site with accelerometer and gyro; the site (the IMU) is offset and rotated from the body
// origin in the second model so MuJoCo's lever-arm terms are exercised too
std::string imuModelXml(const std::string& site_pos, const std::string& site_quat) {
  char buf[2048];
  std::snprintf(buf, sizeof(buf), R"(
<mujoco model="imu_check">
  <option gravity="0 0 -%.17g" timestep="0.005"/>
  <worldbody>
    <body name="rig" pos="0 0 1">
      <freejoint name="free"/>
      <geom type="sphere" size="0.05" mass="0.5" contype="0" conaffinity="0"/>
      <site name="imu" pos="%s" quat="%s"/>
    </body>
  </worldbody>
  <sensor>
    <accelerometer name="acc" site="imu"/>
    <gyro name="gyr" site="imu"/>
  </sensor>
</mujoco>)",
                kGravity, site_pos.c_str(), site_quat.c_str());
  return buf;
}

struct MujocoImuComparison {
  double accel = 0, gyro = 0;
  int samples = 0;
};

// prescribe the trajectory on the free joint, let MuJoCo's mj_inverse compute its sensors
MujocoImuComparison compareWithMujoco(const Pose& T_body_site) {
  char p[256], q[256];
  std::snprintf(p, sizeof(p), "%.17g %.17g %.17g", T_body_site.p.x(), T_body_site.p.y(), T_body_site.p.z());
  std::snprintf(q, sizeof(q), "%.17g %.17g %.17g %.17g", T_body_site.q.w(), T_body_site.q.x(), T_body_site.q.y(),
                T_body_site.q.z());
  ModelPtr model = loadModelString(imuModelXml(p, q), "imu_check");
  DataPtr data = makeData(model.get());
  mjModel* m = model.get();
  mjData* d = data.get();
  EXPECT_EQ(m->nq, 7);
  EXPECT_EQ(m->nv, 6);
  EXPECT_EQ(m->nsensordata, 6);
  const int acc_adr = m->sensor_adr[mj_name2id(m, mjOBJ_SENSOR, "acc")];
  const int gyr_adr = m->sensor_adr[mj_name2id(m, mjOBJ_SENSOR, "gyr")];

  // the site as MuJoCo compiled it (it may renormalise the quaternion)
  const int sid = mj_name2id(m, mjOBJ_SITE, "imu");
  const Vec3 r(m->site_pos[3 * sid], m->site_pos[3 * sid + 1], m->site_pos[3 * sid + 2]);   // imu origin in body
  const Quat q_body_imu(m->site_quat[4 * sid], m->site_quat[4 * sid + 1], m->site_quat[4 * sid + 2],
                        m->site_quat[4 * sid + 3]);
  const Mat3 R_body_imu = q_body_imu.toRotationMatrix();

  MujocoImuComparison out;
  for (const MotionAnchor& anchor : anchors()) {
    for (const std::string& name : presetTrajectoryNames()) {
      const auto traj = makePresetTrajectory(name, anchor, 30.0);
      for (int i = 0; i < 150; ++i) {
        const TrajectorySample s = traj->sample(30.0 * (i + 0.5) / 150);
        // body motion from the imu motion: T_world_body = T_world_imu * T_imu_body
        const Mat3 R_wi = s.T_world_imu.R();
        const Mat3 R_wb = R_wi * R_body_imu.transpose();
        const Vec3 r_w = R_wb * r;  // body origin -> imu origin, in world
        const Vec3 w_w = R_wi * s.omega_imu, al_w = R_wi * s.alpha_imu;
        const Vec3 p_b = s.T_world_imu.p - r_w;
        const Vec3 v_b = s.v_world - w_w.cross(r_w);
        const Vec3 a_b = s.a_world - al_w.cross(r_w) - w_w.cross(w_w.cross(r_w));
        const Quat q_wb(R_wb);
        // free joint: qpos = [p, quat wxyz]; qvel/qacc = [linear in world, angular in body]
        const Vec3 w_b = R_wb.transpose() * w_w, al_b = R_wb.transpose() * al_w;
        const double qpos[7] = {p_b.x(), p_b.y(), p_b.z(), q_wb.w(), q_wb.x(), q_wb.y(), q_wb.z()};
        const double qvel[6] = {v_b.x(), v_b.y(), v_b.z(), w_b.x(), w_b.y(), w_b.z()};
        const double qacc[6] = {a_b.x(), a_b.y(), a_b.z(), al_b.x(), al_b.y(), al_b.z()};
        for (int k = 0; k < 7; ++k) d->qpos[k] = qpos[k];
        for (int k = 0; k < 6; ++k) {
          d->qvel[k] = qvel[k];
          d->qacc[k] = qacc[k];
        }
        mj_inverse(m, d);
        const Vec3 acc_mj(d->sensordata[acc_adr], d->sensordata[acc_adr + 1], d->sensordata[acc_adr + 2]);
        const Vec3 gyr_mj(d->sensordata[gyr_adr], d->sensordata[gyr_adr + 1], d->sensordata[gyr_adr + 2]);
        const ImuMeasurement ours = exactImu(s, kGravity);
        out.accel = std::max(out.accel, (acc_mj - ours.accel).norm());
        out.gyro = std::max(out.gyro, (gyr_mj - ours.gyro).norm());
        ++out.samples;
      }
    }
  }
  return out;
}

TEST(ExactImu, AgreesWithMujocoSensorsSiteAtBodyOrigin) {
  const MujocoImuComparison c = compareWithMujoco(Pose());
  std::printf("[mujoco, site at body origin] %d samples: max |accel diff| %.2e m/s^2, |gyro diff| %.2e rad/s\n",
              c.samples, c.accel, c.gyro);
  EXPECT_EQ(c.samples, 900);
  EXPECT_LT(c.accel, 1e-6);
  EXPECT_LT(c.gyro, 1e-6);
}

TEST(ExactImu, AgreesWithMujocoSensorsOffsetRotatedSite) {
  // imu 12 cm off the body origin and rotated: MuJoCo adds the lever-arm terms itself
  const Pose T_body_site(Quat(Eigen::AngleAxisd(0.7, Vec3(1, -2, 0.5).normalized())), Vec3(0.08, -0.05, 0.07));
  const MujocoImuComparison c = compareWithMujoco(T_body_site);
  std::printf("[mujoco, offset site] %d samples: max |accel diff| %.2e m/s^2, |gyro diff| %.2e rad/s\n", c.samples,
              c.accel, c.gyro);
  EXPECT_LT(c.accel, 1e-6);
  EXPECT_LT(c.gyro, 1e-6);
}

// ---- noise

ImuNoise eurocNoise() { return ImuNoise{}; }  // the defaults are the ADIS16448 numbers of ANCHORS section 3

TEST(ImuNoise, DiscreteSigmasAreTheAnchorsNumbers) {
  const ImuNoiseGenerator g(eurocNoise(), 1, 2);
  EXPECT_DOUBLE_EQ(g.dt(), 0.005);
  // ANCHORS section 3: gyro 2.400e-3 rad/s, accel 2.828e-2 m/s^2 per sample at 200 Hz
  EXPECT_NEAR(g.gyroSigmaDiscrete(), 2.400e-3, 0.001e-3);
  EXPECT_NEAR(g.accelSigmaDiscrete(), 2.828e-2, 0.001e-2);
  EXPECT_NEAR(g.gyroWalkStepDiscrete(), 1.9393e-5 * std::sqrt(0.005), 1e-12);
  EXPECT_NEAR(g.accelWalkStepDiscrete(), 3.0e-3 * std::sqrt(0.005), 1e-12);
}

TEST(ImuNoise, WhiteNoiseStdIsSigmaOverSqrtDt) {
  ImuNoise n = eurocNoise();
  n.gyro_walk = 0;
  n.accel_walk = 0;
  ImuNoiseGenerator g(n, 11, 12);
  const int N = 100000;
  Vec3 sg = Vec3::Zero(), sa = Vec3::Zero(), sg2 = Vec3::Zero(), sa2 = Vec3::Zero();
  const ImuMeasurement exact{Vec3(0.1, -0.2, 0.3), Vec3(0, 0, kGravity)};
  for (int k = 0; k < N; ++k) {
    const ImuMeasurement m = g.next(exact);
    const Vec3 eg = m.gyro - exact.gyro, ea = m.accel - exact.accel;
    sg += eg;
    sa += ea;
    sg2 += eg.cwiseAbs2();
    sa2 += ea.cwiseAbs2();
  }
  const double want_g = 1.6968e-4 / std::sqrt(0.005), want_a = 2.0e-3 / std::sqrt(0.005);
  for (int i = 0; i < 3; ++i) {
    const double mg = sg[i] / N, ma = sa[i] / N;
    const double sdg = std::sqrt(sg2[i] / N - mg * mg), sda = std::sqrt(sa2[i] / N - ma * ma);
    std::printf("[noise] axis %d: gyro sd %.4e (want %.4e), accel sd %.4e (want %.4e)\n", i, sdg, want_g, sda, want_a);
    // sd of the sample sd is sigma / sqrt(2N) = 0.22 %: 3 % is > 10 of those; the mean within 5 sd / sqrt(N)
    EXPECT_NEAR(sdg / want_g, 1.0, 0.03);
    EXPECT_NEAR(sda / want_a, 1.0, 0.03);
    EXPECT_LT(std::abs(mg), 5 * want_g / std::sqrt(N));
    EXPECT_LT(std::abs(ma), 5 * want_a / std::sqrt(N));
  }
  // the biases stay at zero with no walk
  EXPECT_EQ(g.gyroBias(), Vec3::Zero());
  EXPECT_EQ(g.accelBias(), Vec3::Zero());
}

TEST(ImuNoise, BiasRandomWalkVarianceGrowsAsSigmaSquaredT) {
  ImuNoise n = eurocNoise();
  n.gyro_noise = 0;
  n.accel_noise = 0;
  const int walks = 2000, steps = 2000;
  const std::vector<int> checks = {100, 500, 1000, 1999};  // sample index k has seen k steps: t = k dt
  std::vector<double> vg(checks.size(), 0.0), va(checks.size(), 0.0);
  double cov_g = 0.0;  // covariance of b(t_500) and b(t_1999), pooled over axes
  for (int w = 0; w < walks; ++w) {
    ImuNoiseGenerator g(n, 1000 + 2 * static_cast<uint64_t>(w), 1001 + 2 * static_cast<uint64_t>(w));
    size_t c = 0;
    Vec3 b500 = Vec3::Zero();
    for (int k = 0; k < steps; ++k) {
      const ImuMeasurement m = g.next(ImuMeasurement{});
      EXPECT_EQ(m.gyro, g.gyroBias());
      if (c < checks.size() && k == checks[c]) {
        vg[c] += g.gyroBias().squaredNorm();
        va[c] += g.accelBias().squaredNorm();
        if (k == 500) b500 = g.gyroBias();
        if (k == 1999) cov_g += b500.dot(g.gyroBias());
        ++c;
      }
    }
    if (::testing::Test::HasFailure()) return;
  }
  const double dt = 0.005;
  for (size_t c = 0; c < checks.size(); ++c) {
    const double t = checks[c] * dt;
    const double rg = vg[c] / (3.0 * walks) / (1.9393e-5 * 1.9393e-5 * t);
    const double ra = va[c] / (3.0 * walks) / (3.0e-3 * 3.0e-3 * t);
    std::printf("[walk] t = %.3f s: var / (sigma_b^2 t): gyro %.4f, accel %.4f\n", t, rg, ra);
    // 6000 squared N(0, s^2 t) values: chi2_6000 / 6000 has sd sqrt(2 / 6000) = 1.83 %; 8 % is 4.4 sd
    EXPECT_NEAR(rg, 1.0, 0.08);
    EXPECT_NEAR(ra, 1.0, 0.08);
  }
  // independent increments: cov(b(t1), b(t2)) = sigma_b^2 min(t1, t2); the estimate's sd is ~sqrt(1 + 4) / sqrt(6000)
  const double rc = cov_g / (3.0 * walks) / (1.9393e-5 * 1.9393e-5 * 500 * dt);
  std::printf("[walk] cov(b(2.5 s), b(9.995 s)) / (sigma_b^2 2.5 s) = %.4f\n", rc);
  EXPECT_NEAR(rc, 1.0, 0.15);
}

TEST(ImuNoise, InitialBiasesFixedAndDrawn) {
  ImuNoise quiet;
  quiet.gyro_noise = quiet.gyro_walk = quiet.accel_noise = quiet.accel_walk = 0;
  ImuBiasInit fixed;
  fixed.gyro = Vec3(0.01, -0.02, 0.03);
  fixed.accel = Vec3(-0.1, 0.2, 0.05);
  ImuNoiseGenerator g(quiet, 1, 2, fixed);
  EXPECT_EQ(g.gyroBias(), fixed.gyro);
  const ImuMeasurement m = g.next(ImuMeasurement{Vec3::Zero(), Vec3(0, 0, kGravity)});
  EXPECT_EQ(m.gyro, fixed.gyro);
  EXPECT_EQ(m.accel, Vec3(0, 0, kGravity) + fixed.accel);

  // drawn biases: sd over many generators, and the draw does not disturb the noise streams
  ImuBiasInit drawn;
  drawn.gyro_sigma = 0.005;
  drawn.accel_sigma = 0.08;
  double sg = 0, sa = 0;
  const int N = 4000;
  for (int i = 0; i < N; ++i) {
    drawn.seed = 77 + static_cast<uint64_t>(i);
    const ImuNoiseGenerator gi(quiet, 1, 2, drawn);
    sg += gi.gyroBias().squaredNorm();
    sa += gi.accelBias().squaredNorm();
  }
  const double rg = std::sqrt(sg / (3.0 * N)) / drawn.gyro_sigma, ra = std::sqrt(sa / (3.0 * N)) / drawn.accel_sigma;
  std::printf("[bias init] drawn sd / sigma: gyro %.4f, accel %.4f\n", rg, ra);
  // sd of the estimated sd ~ 1 / sqrt(2 * 12000) = 0.65 %: 4 % is > 6 of those
  EXPECT_NEAR(rg, 1.0, 0.04);
  EXPECT_NEAR(ra, 1.0, 0.04);

  ImuNoise loud = eurocNoise();
  drawn.seed = 5;
  ImuNoiseGenerator a(loud, 1, 2, drawn), b(loud, 1, 2, ImuBiasInit{});
  const ImuMeasurement ma = a.next(ImuMeasurement{}), mb = b.next(ImuMeasurement{});
  // same white noise on top of different biases (up to the rounding of adding and removing the bias)
  EXPECT_LT(((ma.gyro - a.gyroBias()) - (mb.gyro - b.gyroBias())).norm(), 1e-15);
  EXPECT_LT(((ma.accel - a.accelBias()) - (mb.accel - b.accelBias())).norm(), 1e-14);
  EXPECT_GT((a.gyroBias() - b.gyroBias()).norm(), 0.0);
}

TEST(ImuNoise, SameSeedsBitIdenticalDifferentSeedsDifferent) {
  const ImuNoise n = eurocNoise();
  ImuBiasInit init;
  init.gyro_sigma = 0.01;
  init.accel_sigma = 0.1;
  init.seed = 9;
  ImuNoiseGenerator a(n, 42, 43, init), b(n, 42, 43, init), c(n, 42, 44, init), d(n, 41, 43, init);
  int same_ab = 0, gyro_ac = 0, accel_ac = 0, gyro_ad = 0, accel_ad = 0;
  const int N = 2000;
  for (int k = 0; k < N; ++k) {
    const ImuMeasurement exact{Vec3(0.3, 0.2, 0.1) * k * 1e-3, Vec3(0, 0, kGravity)};
    const ImuMeasurement ma = a.next(exact), mb = b.next(exact), mc = c.next(exact), md = d.next(exact);
    same_ab += (ma.gyro == mb.gyro && ma.accel == mb.accel && a.gyroBias() == b.gyroBias() &&
                a.accelBias() == b.accelBias());
    gyro_ac += (ma.gyro == mc.gyro);
    accel_ac += (ma.accel == mc.accel);
    gyro_ad += (ma.gyro == md.gyro);
    accel_ad += (ma.accel == md.accel);
  }
  EXPECT_EQ(same_ab, N);   // bit-identical
  EXPECT_EQ(gyro_ac, N);   // the accel seed does not touch the gyro stream
  EXPECT_EQ(accel_ac, 0);  // ... but changes every accel sample
  EXPECT_EQ(accel_ad, N);
  EXPECT_EQ(gyro_ad, 0);
}

TEST(ImuNoise, RejectsBadConfig) {
  ImuNoise n;
  n.rate_hz = 0;
  EXPECT_THROW(ImuNoiseGenerator(n, 1, 2), ConfigError);
  n = ImuNoise{};
  n.gyro_noise = -1;
  EXPECT_THROW(ImuNoiseGenerator(n, 1, 2), ConfigError);
}

// ---- clocks

TEST(SampleTimes, TenSecondsGive2000ImuRowsAnd200AlignedFrames) {
  const std::vector<int64_t> imu = sampleTimesNs(200.0, 10.0);
  const std::vector<int64_t> cam = sampleTimesNs(20.0, 10.0);
  ASSERT_EQ(imu.size(), 2000u);
  ASSERT_EQ(cam.size(), 200u);
  EXPECT_EQ(imu.front(), 0);
  EXPECT_EQ(imu.back(), 9995000000LL);
  for (size_t k = 1; k < imu.size(); ++k) ASSERT_EQ(imu[k] - imu[k - 1], 5000000LL);
  for (size_t j = 0; j < cam.size(); ++j) ASSERT_EQ(cam[j], imu[10 * j]) << j;
}

TEST(SampleTimes, NonIntegerPeriodsAndEdges) {
  const std::vector<int64_t> t30 = sampleTimesNs(30.0, 1.0);
  ASSERT_EQ(t30.size(), 30u);
  EXPECT_EQ(t30[1], 33333333);
  EXPECT_EQ(t30[2], 66666667);
  EXPECT_EQ(t30[29], 966666667);
  EXPECT_EQ(sampleTimesNs(200.0, 10.001).size(), 2001u);
  EXPECT_EQ(sampleTimesNs(200.0, 0.0).size(), 0u);
  EXPECT_THROW(sampleTimesNs(0.0, 1.0), ConfigError);
  EXPECT_THROW(sampleTimesNs(200.0, -1.0), ConfigError);
  EXPECT_THROW(sampleTimesNs(std::nan(""), 1.0), ConfigError);
}

}  // namespace
}  // namespace tagvio::sim
