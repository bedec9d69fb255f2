// single-tag IPPE PnP and general PnP: exact recovery, covariance consistency (NEES), the planar ambiguity,
// and the real EuRoC AprilGrid detections.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio {
namespace {

constexpr double kPi = 3.14159265358979323846;

// EuRoC cam0 intrinsics and radtan distortion (cam0_sensor.yaml in the shared data)
CameraModel cam0() {
  CameraModel cam;
  cam.model = DistortionModel::RadTan;
  cam.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  return cam;
}

// tag facing the camera (tag z towards the camera, tag y up = camera -y), then rotated about its own axes by w
Pose tagPose(const Vec3& p_cam, const Vec3& w_tag) {
  const Mat3 R0 = Vec3(1, -1, -1).asDiagonal();
  return Pose(Mat3(R0 * expSO3(w_tag)), p_cam);
}

std::array<Vec2, 4> projectTag(const Pose& T_cam_tag, double size, const CameraModel& cam) {
  std::array<Vec2, 4> c;
  for (int i = 0; i < 4; ++i) c[i] = cam.project(T_cam_tag * tagCornerInTag(i, size));
  return c;
}

double rotErr(const Pose& a, const Pose& b) { return boxminus(a.q, b.q).norm(); }

TEST(Pnp, TagCornersFollowTheConvention) {
  const double s = 0.05;
  EXPECT_EQ(tagCornerInTag(0, 0.1), Vec3(-s, -s, 0));
  EXPECT_EQ(tagCornerInTag(1, 0.1), Vec3(s, -s, 0));
  EXPECT_EQ(tagCornerInTag(2, 0.1), Vec3(s, s, 0));
  EXPECT_EQ(tagCornerInTag(3, 0.1), Vec3(-s, s, 0));
  EXPECT_THROW(tagCornerInTag(4, 0.1), ConfigError);
  EXPECT_THROW(tagCornerInTag(-1, 0.1), ConfigError);
}

TEST(Pnp, FrontalTagCornersAppearWhereTheDetectorReportsThem) {
  // corner 0 bottom-left, 1 bottom-right, 2 top-right, 3 top-left in the image (y down)
  const CameraModel cam = cam0();
  const auto c = projectTag(tagPose(Vec3(0, 0, 1), Vec3::Zero()), 0.2, cam);
  EXPECT_LT(c[0].x(), c[1].x());
  EXPECT_GT(c[0].y(), c[3].y());
  EXPECT_GT(c[2].x(), c[3].x());
  EXPECT_LT(c[2].y(), c[1].y());
}

TEST(Pnp, NoiseFreeTagRecoversTruePose) {
  const CameraModel cam = cam0();
  const double size = 0.16;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int tested = 0;
  for (int k = 0; k < 60; ++k) {
    const double z = 0.4 + 2.6 * std::abs(u(rng));
    const Pose T(tagPose(Vec3(0.3 * z * u(rng), 0.2 * z * u(rng), z), Vec3(0.9 * u(rng), 0.9 * u(rng), kPi * u(rng))));
    const auto c = projectTag(T, size, cam);
    bool visible = true;
    for (const auto& px : c) visible = visible && cam.inImage(px, 5.0);
    if (!visible) continue;
    ++tested;
    const auto sols = solveTagPnp(c, size, cam, 1.0);
    ASSERT_FALSE(sols.empty());
    ASSERT_LE(sols.size(), 2u);
    EXPECT_LT((sols[0].T_cam_tag.p - T.p).norm(), 1e-9) << "trial " << k;
    EXPECT_LT(rotErr(sols[0].T_cam_tag, T), 1e-9) << "trial " << k;
    EXPECT_LT(sols[0].reprojection_rms_px, 1e-9);
    if (sols.size() == 2) {
      EXPECT_GE(sols[1].reprojection_rms_px, sols[0].reprojection_rms_px);
    }
  }
  EXPECT_GE(tested, 30);
}

TEST(Pnp, SecondSolutionIsTheMirroredOneForNearFrontalTag) {
  // the planar ambiguity: the second solution's normal is (to first order in the tag's angular size) the true
  // normal mirrored about the line of sight, and it reprojects worse than the true one
  const CameraModel cam = cam0();
  const double size = 0.1;
  struct Case {
    double z, tilt;
  };
  for (const Case cs : {Case{3.0, 0.05}, Case{3.0, 0.12}, Case{3.0, -0.15}, Case{1.5, 0.12}, Case{1.5, 0.2}}) {
    const Pose T = tagPose(Vec3(0.1, -0.05, cs.z), Vec3(cs.tilt, 0.5 * cs.tilt, 0.3));
    const auto sols = solveTagPnp(projectTag(T, size, cam), size, cam, 1.0);
    ASSERT_EQ(sols.size(), 2u) << "z " << cs.z << " tilt " << cs.tilt;
    const Vec3 v = T.p.normalized();
    const Vec3 n = T.R().col(2);
    const Vec3 n_mirror = 2.0 * n.dot(v) * v - n;
    const Vec3 n2 = sols[1].T_cam_tag.R().col(2);
    const double to_mirror = std::acos(std::min(1.0, n2.dot(n_mirror)));
    const double to_true = std::acos(std::min(1.0, n2.dot(n)));
    EXPECT_LT(to_mirror, 0.25 * to_true) << "z " << cs.z << " tilt " << cs.tilt;
    EXPECT_GT(sols[1].reprojection_rms_px, sols[0].reprojection_rms_px + 1e-3);
    EXPECT_LT((sols[1].T_cam_tag.p - T.p).norm(), 0.01);
    EXPECT_LT(rotErr(sols[0].T_cam_tag, T), 1e-9);
  }
}

TEST(Pnp, CloseTiltedTagHasOneMinimumOrAWorseSecond) {
  // close and nearly frontal: the ambiguity disappears and the refined candidates merge into the true pose
  const CameraModel cam = cam0();
  const Pose T = tagPose(Vec3(0.1, -0.05, 0.5), Vec3(0.12, 0.06, 0.3));
  const auto sols = solveTagPnp(projectTag(T, 0.1, cam), 0.1, cam, 1.0);
  ASSERT_EQ(sols.size(), 1u);
  EXPECT_LT(rotErr(sols[0].T_cam_tag, T), 1e-9);
}

TEST(Pnp, CovarianceIsConsistentWithPixelNoise) {
  // 500 seeded trials, sigma = 0.5 px: NEES mean ~ 6 (chi2 with 6 dof) and sample covariance ~ predicted
  const CameraModel cam = cam0();
  const double size = 0.16, sigma = 0.5;
  const Pose T = tagPose(Vec3(0.15, -0.1, 1.0), Vec3(0.6, -0.3, 0.4));
  const auto clean = projectTag(T, size, cam);
  std::mt19937 rng(42);
  std::normal_distribution<double> noise(0.0, sigma);
  const int N = 500;
  double nees_sum = 0.0;
  int flips = 0;
  Mat6 sample = Mat6::Zero(), predicted = Mat6::Zero();
  for (int k = 0; k < N; ++k) {
    auto c = clean;
    for (auto& px : c) px += Vec2(noise(rng), noise(rng));
    const auto sols = solveTagPnp(c, size, cam, sigma);
    ASSERT_FALSE(sols.empty());
    const Vec6 e = boxminus(sols[0].T_cam_tag, T);
    if (e.tail<3>().norm() > 0.2) {
      ++flips;
      continue;
    }
    nees_sum += e.dot(sols[0].covariance.ldlt().solve(e));
    sample += e * e.transpose();
    predicted += sols[0].covariance;
  }
  EXPECT_EQ(flips, 0);
  const int n_ok = N - flips;
  const double nees = nees_sum / n_ok;
  EXPECT_GT(nees, 5.5);
  EXPECT_LT(nees, 6.5);
  sample /= n_ok;
  predicted /= n_ok;
  for (int i = 0; i < 6; ++i) {
    const double ratio = sample(i, i) / predicted(i, i);
    EXPECT_GT(ratio, 0.8) << "axis " << i;
    EXPECT_LT(ratio, 1.25) << "axis " << i;
  }
  RecordProperty("tag_nees_mean", std::to_string(nees));
}

TEST(Pnp, BackFacingOrDegenerateCornersGiveNoTrustedSolution) {
  const CameraModel cam = cam0();
  const double size = 0.1;
  const Pose T = tagPose(Vec3(0.05, 0.02, 0.8), Vec3(0.3, -0.2, 0.5));
  auto c = projectTag(T, size, cam);
  // reversed corner order = the tag seen from behind: every candidate shows the back face
  EXPECT_TRUE(solveTagPnp({c[3], c[2], c[1], c[0]}, size, cam, 1.0).empty());
  // all corners on one pixel: nothing
  EXPECT_TRUE(solveTagPnp({c[0], c[0], c[0], c[0]}, size, cam, 1.0).empty());
  // collinear corners: any answer must at least show a large residual
  for (const auto& s : solveTagPnp({Vec2(100, 100), Vec2(200, 100), Vec2(300, 100), Vec2(400, 100)}, size, cam, 1.0))
    EXPECT_GT(s.reprojection_rms_px, 5.0);
}

TEST(Pnp, InvalidArgumentsThrow) {
  const CameraModel cam = cam0();
  const auto c = projectTag(tagPose(Vec3(0, 0, 1), Vec3(0.1, 0, 0)), 0.1, cam);
  EXPECT_THROW(solveTagPnp(c, 0.0, cam, 1.0), ConfigError);
  EXPECT_THROW(solveTagPnp(c, 0.1, cam, 0.0), ConfigError);
  EXPECT_THROW(solvePointsPnp({Vec3::Zero()}, {}, cam, 1.0), ConfigError);
  EXPECT_FALSE(solvePointsPnp({Vec3::Zero(), Vec3::UnitX(), Vec3::UnitY()},
                              {Vec2(1, 1), Vec2(2, 2), Vec2(3, 1)}, cam, 1.0).has_value());
}

// corners of a 6x6 AprilGrid (0.088 m tags, spacing 0.3): board frame with origin at tag 0's bottom-left corner
std::vector<Vec3> aprilGridCorners() {
  std::vector<Vec3> pts;
  const double size = 0.088, pitch = 0.088 * 1.3;
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 6; ++c)
      for (int i = 0; i < 4; ++i) {
        const Vec3 off = tagCornerInTag(i, size) + Vec3(0.5 * size, 0.5 * size, 0.0);
        pts.push_back(Vec3(c * pitch, r * pitch, 0.0) + off);
      }
  return pts;
}

TEST(Pnp, PointsPnpRecoversGridPoseAndIsConsistent) {
  const CameraModel cam = cam0();
  const auto grid = aprilGridCorners();
  const Pose T = tagPose(Vec3(-0.3, 0.25, 0.9), Vec3(0.4, -0.35, 0.2));
  std::vector<Vec3> obj;
  std::vector<Vec2> px;
  for (const auto& X : grid) {
    const Vec2 u = cam.project(T * X);
    if (!cam.inImage(u, 2.0)) continue;
    obj.push_back(X);
    px.push_back(u);
  }
  ASSERT_GE(obj.size(), 40u);
  const auto sol = solvePointsPnp(obj, px, cam, 1.0);
  ASSERT_TRUE(sol.has_value());
  EXPECT_LT((sol->T_cam_tag.p - T.p).norm(), 1e-9);
  EXPECT_LT(rotErr(sol->T_cam_tag, T), 1e-9);

  // noisy trials
  const double sigma = 0.5;
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, sigma);
  const int N = 200;
  double nees_sum = 0.0;
  for (int k = 0; k < N; ++k) {
    auto noisy = px;
    for (auto& u : noisy) u += Vec2(noise(rng), noise(rng));
    const auto s = solvePointsPnp(obj, noisy, cam, sigma);
    ASSERT_TRUE(s.has_value());
    const Vec6 e = boxminus(s->T_cam_tag, T);
    nees_sum += e.dot(s->covariance.ldlt().solve(e));
  }
  const double nees = nees_sum / N;
  // N = 200, d = 6: 95 % band of the mean is about [5.2, 6.8]
  EXPECT_GT(nees, 5.1);
  EXPECT_LT(nees, 6.9);
  RecordProperty("grid_nees_mean", std::to_string(nees));
}

// ---------------------------------------------------------------------------------------------------------------------
// real data: AprilGrid detections of EuRoC imu_april cam0

struct GridFrame {
  std::vector<Vec3> obj;
  std::vector<Vec2> px;
  std::map<int, std::array<Vec2, 4>> tags;
  std::map<int, int> corner_count;
  std::map<int, Vec3> tag_origin;  // corner 0 of each tag in the board frame
};

GridFrame readGridFrame(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw InputError(path, 0, "cannot open");
  GridFrame g;
  std::string line;
  std::getline(f, line);
  while (std::getline(f, line)) {
    std::stringstream ss(line);
    std::vector<double> v;
    std::string tok;
    while (std::getline(ss, tok, ',')) v.push_back(std::stod(tok));
    if (v.size() != 12) continue;
    const int id = static_cast<int>(v[10]), ci = static_cast<int>(v[11]);
    g.obj.emplace_back(v[7], v[8], v[9]);
    g.px.emplace_back(v[5], v[6]);
    g.tags[id][ci] = Vec2(v[5], v[6]);
    g.corner_count[id]++;
    if (ci == 0) g.tag_origin[id] = Vec3(v[7], v[8], v[9]);
  }
  return g;
}

TEST(Pnp, RealAprilGridFrameFitsAndAgreesWithPerTagPnp) {
  const std::string dir = std::string(TAGVIO_SHARED_DATA_DIR) + "/euroc_imu_april/cam0";
  std::vector<std::string> files;
  for (const auto& e : std::filesystem::directory_iterator(dir)) files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  ASSERT_GT(files.size(), 500u);
  const CameraModel cam = cam0();
  const double size = 0.088;
  int frames = 0, tags_checked = 0, flips = 0;
  double worst_rms = 0.0, worst_dp = 0.0, sum_dp = 0.0;
  for (size_t k = 100; k < files.size() && frames < 10; k += 97) {
    const GridFrame g = readGridFrame(files[k]);
    if (g.obj.size() < 40) continue;
    ++frames;
    const auto board = solvePointsPnp(g.obj, g.px, cam, 1.0);
    ASSERT_TRUE(board.has_value()) << files[k];
    worst_rms = std::max(worst_rms, board->reprojection_rms_px);
    // each complete tag alone: one of its IPPE solutions has the board's attitude, and the best one sits where the
    // board pose puts the tag (the real planar ambiguity does make the wrong one best on a few tags)
    for (const auto& [id, corners] : g.tags) {
      if (g.corner_count.at(id) != 4) continue;
      // sigma 0.5 px: about the board fit's rms; the attitude test is a chi2(3) gate (99.999 % at 25)
      const auto sols = solveTagPnp(corners, size, cam, 0.5);
      ASSERT_FALSE(sols.empty());
      double best_rot = 1e9, best_maha = 1e9;
      for (const auto& s : sols) {
        const double r = rotErr(s.T_cam_tag, board->T_cam_tag);
        if (r < best_rot) {
          best_rot = r;
          const Vec3 e = boxminus(board->T_cam_tag.q, s.T_cam_tag.q);
          best_maha = e.dot(s.covariance.bottomRightCorner<3, 3>().ldlt().solve(e));
        }
      }
      EXPECT_LT(best_maha, 25.0) << files[k] << " tag " << id;
      if (rotErr(sols[0].T_cam_tag, board->T_cam_tag) > best_rot + 1e-9) ++flips;
      const Vec3 centre_board = g.tag_origin.at(id) + Vec3(0.5 * size, 0.5 * size, 0.0);
      const Vec3 centre_cam = board->T_cam_tag * centre_board;
      const double dp = (sols[0].T_cam_tag.p - centre_cam).norm() / centre_cam.norm();
      worst_dp = std::max(worst_dp, dp);
      sum_dp += dp;
      ++tags_checked;
    }
  }
  EXPECT_GE(frames, 5);
  EXPECT_GE(tags_checked, 100);
  EXPECT_LT(worst_rms, 1.0);                   // whole-board fit on real corners [px] (measured 0.29..0.47)
  EXPECT_LT(sum_dp / tags_checked, 0.02);      // single-tag position vs board, relative to range (measured ~1 %)
  EXPECT_LT(worst_dp, 0.07);                   // (measured 5 %)
  EXPECT_LT(flips, tags_checked / 20);         // best-rms solution has the wrong attitude (measured 8 of 334)
  RecordProperty("real_board_worst_rms_px", std::to_string(worst_rms));
  RecordProperty("real_tag_mean_rel_pos", std::to_string(sum_dp / tags_checked));
  RecordProperty("real_tag_flips", std::to_string(flips) + " of " + std::to_string(tags_checked));
  RecordProperty("real_tag_worst_rel_pos", std::to_string(worst_dp));
}

}  // namespace
}  // namespace tagvio
