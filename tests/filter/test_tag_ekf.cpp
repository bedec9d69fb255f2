// TagEkf closed loop at the measurement level (filter_world.hpp): accuracy, consistency, gating, re-initialisation,
// known maps, online extrinsics and the reference-tag policies.
#include "filter_world.hpp"

namespace tagvio {
namespace {

using namespace filter_test;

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

// A tag outvoted by a stretch of bad detections (each corner of tag 5 thrown 3 px in a random direction in every
// frame of 8-10 s) is taken out of the map after update.max_tag_reinitialisations; once its views agree again for
// ekf::kReadmitAgreementS it comes back and ends where it belongs. With the bad views to the end it stays out.
TEST(TagEkf, ATagTakenOutComesBackOnceItsViewsAgreeAgain) {
  for (const double bad_until : {10.0, 1e9}) {
    std::mt19937 rng(21);
    std::uniform_real_distribution<double> angle(0.0, 2.0 * M_PI);
    std::vector<int> taken_out, out_at_end;
    const Hook spoil = [&](int, double t, TagEkf& ekf, std::vector<TagDetection>& dets) {
      taken_out = ekf.disabledTags();
      out_at_end = ekf.tagsOut();
      if (t < 8.0 || t >= bad_until) return;
      for (auto& d : dets)
        if (d.id == 5)
          for (auto& p : d.corners_px) {
            const double a = angle(rng);
            p += 3.0 * Vec2(std::cos(a), std::sin(a));
          }
    };
    const RunStats st = run(16.0, 4, spoil, 5.0);
    std::printf("tag 5 spoilt 8 s to %s: taken out %s, out at the end %s, worst tag error %.2f mm\n",
                bad_until < 100 ? "10 s" : "the end", taken_out.empty() ? "no" : "yes",
                out_at_end.empty() ? "no" : "yes", st.max_tag_pos_err * 1e3);
    ASSERT_EQ(taken_out, std::vector<int>{5});
    if (bad_until < 100) {
      EXPECT_TRUE(out_at_end.empty());
      EXPECT_LT(st.max_tag_pos_err, 3e-3);  // every tag, 5 included, in the map and where it belongs
    } else {
      EXPECT_EQ(out_at_end, std::vector<int>{5});
    }
    EXPECT_TRUE(st.spd_throughout);
  }
}

}  // namespace
}  // namespace tagvio
