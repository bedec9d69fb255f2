// camera models: jacobians vs finite differences, distort/undistort round trip over the real EuRoC cam0 image,
// and agreement with OpenCV's own projection functions (the reference implementations of both models).
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <yaml-cpp/yaml.h>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/errors.hpp"

namespace tagvio {
namespace {

std::string sci(double v) {
  std::ostringstream os;
  os.precision(3);
  os << std::scientific << v;
  return os.str();
}

// EuRoC cam0 as recorded in the shared data (never copied into the repo)
CameraModel eurocCam0() {
  const std::string path = std::string(TAGVIO_SHARED_DATA_DIR) + "/euroc_imu_april/cam0_sensor.yaml";
  const YAML::Node y = YAML::LoadFile(path);
  CameraModel cam;
  const auto intr = y["intrinsics"].as<std::vector<double>>();
  const auto res = y["resolution"].as<std::vector<int>>();
  cam.fx = intr[0];
  cam.fy = intr[1];
  cam.cx = intr[2];
  cam.cy = intr[3];
  cam.width = res[0];
  cam.height = res[1];
  cam.model = parseDistortionModel(y["distortion_model"].as<std::string>());
  cam.coeffs = y["distortion_coefficients"].as<std::vector<double>>();
  return cam;
}

// a fisheye-like lens on the same sensor (typical Kalibr equidistant magnitudes)
CameraModel equidistantCam() {
  CameraModel cam;
  cam.fx = 350.0;
  cam.fy = 351.5;
  cam.cx = 375.2;
  cam.cy = 241.1;
  cam.model = DistortionModel::Equidistant;
  cam.coeffs = {-0.0139, 0.0126, -0.0155, 0.0057};
  return cam;
}

CameraModel radtan5Cam() {
  CameraModel cam = eurocCam0();
  cam.coeffs.push_back(0.002);  // k3 (small: a large k3 makes radtan non-invertible in the corners)
  return cam;
}

std::vector<CameraModel> allCams() {
  CameraModel none = eurocCam0();
  none.model = DistortionModel::None;
  none.coeffs.clear();
  return {eurocCam0(), radtan5Cam(), equidistantCam(), none};
}

// seeded points in front of the camera, inside roughly the field of view
std::vector<Vec3> randomPoints(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-0.8, 0.8), z(0.3, 6.0);
  std::vector<Vec3> pts;
  for (int k = 0; k < n; ++k) {
    const double d = z(rng);
    pts.emplace_back(u(rng) * d, 0.6 * u(rng) * d, d);
  }
  pts.emplace_back(0.0, 0.0, 1.0);        // on the optical axis
  pts.emplace_back(1e-7, -2e-7, 1.0);     // next to it (series branch of equidistant)
  return pts;
}

TEST(CameraModel, EurocYamlParses) {
  const CameraModel cam = eurocCam0();
  EXPECT_EQ(cam.model, DistortionModel::RadTan);
  ASSERT_EQ(cam.coeffs.size(), 4u);
  EXPECT_EQ(cam.width, 752);
  EXPECT_EQ(cam.height, 480);
}

TEST(CameraModel, ParseAndToString) {
  EXPECT_EQ(parseDistortionModel("none"), DistortionModel::None);
  EXPECT_EQ(parseDistortionModel("radtan"), DistortionModel::RadTan);
  EXPECT_EQ(parseDistortionModel("radial-tangential"), DistortionModel::RadTan);
  EXPECT_EQ(parseDistortionModel("plumb_bob"), DistortionModel::RadTan);
  EXPECT_EQ(parseDistortionModel("equidistant"), DistortionModel::Equidistant);
  EXPECT_EQ(parseDistortionModel("fisheye"), DistortionModel::Equidistant);
  EXPECT_THROW(parseDistortionModel("omni"), ConfigError);
  EXPECT_THROW(parseDistortionModel(""), ConfigError);
  for (auto m : {DistortionModel::None, DistortionModel::RadTan, DistortionModel::Equidistant})
    EXPECT_EQ(parseDistortionModel(toString(m)), m);
}

TEST(CameraModel, WrongCoefficientCountThrows) {
  CameraModel cam = eurocCam0();
  cam.coeffs = {0.1, 0.2};
  EXPECT_THROW(cam.distort(Vec2(0.1, 0.2)), ConfigError);
  cam.model = DistortionModel::Equidistant;
  cam.coeffs = {0.1, 0.2, 0.0, 0.0, 0.0};
  EXPECT_THROW(cam.project(Vec3(0.1, 0.2, 1.0)), ConfigError);
}

TEST(CameraModel, DistortJacobianMatchesFiniteDifferences) {
  const double h = 1e-6;
  for (const CameraModel& cam : allCams()) {
    for (const Vec3& p : randomPoints(100, 7)) {
      const Vec2 xn = p.head<2>() / p.z();
      Mat2 J, num;
      cam.distort(xn, &J);
      for (int j = 0; j < 2; ++j) {
        const Vec2 e = h * Vec2::Unit(j);
        num.col(j) = (cam.distort(xn + e) - cam.distort(xn - e)) / (2 * h);
      }
      EXPECT_LT((J - num).norm(), 1e-8) << toString(cam.model) << " xn " << xn.transpose();
    }
  }
}

TEST(CameraModel, ProjectJacobianMatchesFiniteDifferences) {
  const double h = 1e-6;
  for (const CameraModel& cam : allCams()) {
    for (const Vec3& p : randomPoints(100, 8)) {
      Eigen::Matrix<double, 2, 3> J, num;
      cam.project(p, &J);
      for (int j = 0; j < 3; ++j) {
        const Vec3 e = h * Vec3::Unit(j);
        num.col(j) = (cam.project(p + e) - cam.project(p - e)) / (2 * h);
      }
      // pixels per metre can reach ~1e3 at 0.3 m: compare relative to the jacobian's size
      EXPECT_LT((J - num).norm(), 1e-7 * std::max(1.0, J.norm())) << toString(cam.model) << " p " << p.transpose();
    }
  }
}

// the Jacobian w.r.t. [fx fy cx cy coeffs...] (the filter's online intrinsics) against central differences
// through setIntrinsics, for every model (radtan with 4 and 5 coefficients, equidistant, none)
TEST(CameraModel, IntrinsicsJacobianMatchesFiniteDifferences) {
  for (const CameraModel& cam : allCams()) {
    const Eigen::VectorXd k0 = cam.intrinsics();
    ASSERT_EQ(k0.size(), 4 + static_cast<int>(cam.coeffs.size()));
    for (const Vec3& p : randomPoints(50, 9)) {
      Eigen::Matrix<double, 2, Eigen::Dynamic> J;
      cam.project(p, nullptr, &J);
      ASSERT_EQ(J.cols(), k0.size());
      for (int j = 0; j < k0.size(); ++j) {
        const double h = j < 4 ? 1e-4 : 1e-7;
        CameraModel a = cam, b = cam;
        a.setIntrinsics(k0 + h * Eigen::VectorXd::Unit(k0.size(), j));
        b.setIntrinsics(k0 - h * Eigen::VectorXd::Unit(k0.size(), j));
        const Vec2 num = (a.project(p) - b.project(p)) / (2 * h);
        EXPECT_LT((J.col(j) - num).norm(), 1e-6 * std::max(1.0, J.col(j).norm()))
            << toString(cam.model) << " intrinsic " << j << " p " << p.transpose();
      }
    }
  }
  CameraModel c;
  EXPECT_THROW(c.setIntrinsics(Eigen::VectorXd::Zero(3)), ConfigError);
}

TEST(CameraModel, RoundTripOverWholeImage) {
  // every pixel of the image: pixel -> undistorted ray -> pixel
  int idx = 0;
  for (const CameraModel& cam : allCams()) {
    double worst = 0.0;
    for (int v = 0; v < cam.height; ++v) {
      for (int u = 0; u < cam.width; ++u) {
        const Vec2 px(u, v);
        const Vec2 back = cam.normalizedToPixel(cam.unprojectNormalized(px));
        worst = std::max(worst, (back - px).norm());
      }
    }
    EXPECT_LT(worst, 1e-9) << toString(cam.model);
    RecordProperty("roundtrip_worst_px_" + std::to_string(idx++) + "_" + toString(cam.model), sci(worst));
  }
}

TEST(CameraModel, UndistortInvertsDistortOverImageRays) {
  // the other direction: undistorted rays through the whole image, distort then undistort
  const CameraModel cam = eurocCam0();
  double worst = 0.0;
  for (int v = 0; v < cam.height; v += 4) {
    for (int u = 0; u < cam.width; u += 4) {
      const Vec2 xn = cam.unprojectNormalized(Vec2(u, v));
      worst = std::max(worst, (cam.undistort(cam.distort(xn)) - xn).norm());
    }
  }
  EXPECT_LT(worst, 1e-12);
}

TEST(CameraModel, RadTanMatchesOpenCvProjectPoints) {
  for (const CameraModel& cam : {eurocCam0(), radtan5Cam()}) {
    const auto pts = randomPoints(500, 9);
    std::vector<cv::Point3d> obj;
    for (const auto& p : pts) obj.emplace_back(p.x(), p.y(), p.z());
    const cv::Matx33d K(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
    std::vector<double> dist = cam.coeffs;
    std::vector<cv::Point2d> img;
    cv::projectPoints(obj, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, dist, img);
    double worst = 0.0;
    for (size_t i = 0; i < pts.size(); ++i) worst = std::max(worst, (cam.project(pts[i]) - Vec2(img[i].x, img[i].y)).norm());
    EXPECT_LT(worst, 1e-9);
    RecordProperty("opencv_radtan_worst_px_" + std::to_string(cam.coeffs.size()), sci(worst));
  }
}

TEST(CameraModel, EquidistantMatchesOpenCvFisheyeProjectPoints) {
  const CameraModel cam = equidistantCam();
  auto pts = randomPoints(500, 10);
  // wide angles too: up to ~80 deg off axis
  pts.emplace_back(5.0, 1.0, 1.0);
  pts.emplace_back(-3.0, -4.0, 1.0);
  std::vector<cv::Point3d> obj;
  for (const auto& p : pts) obj.emplace_back(p.x(), p.y(), p.z());
  const cv::Matx33d K(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  const cv::Vec4d D(cam.coeffs[0], cam.coeffs[1], cam.coeffs[2], cam.coeffs[3]);
  std::vector<cv::Point2d> img;
  cv::fisheye::projectPoints(obj, img, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, D);
  double worst = 0.0;
  for (size_t i = 0; i < pts.size(); ++i) worst = std::max(worst, (cam.project(pts[i]) - Vec2(img[i].x, img[i].y)).norm());
  EXPECT_LT(worst, 1e-9);
  RecordProperty("opencv_fisheye_worst_px", sci(worst));
}

TEST(CameraModel, PinholeNoneIsPlainPerspective) {
  CameraModel cam;
  cam.model = DistortionModel::None;
  const Vec3 p(0.3, -0.2, 2.0);
  const Vec2 px = cam.project(p);
  EXPECT_NEAR(px.x(), cam.fx * 0.15 + cam.cx, 1e-12);
  EXPECT_NEAR(px.y(), cam.fy * -0.1 + cam.cy, 1e-12);
}

TEST(CameraModel, InImageUsesPixelCentreConvention) {
  const CameraModel cam = eurocCam0();
  EXPECT_TRUE(cam.inImage(Vec2(0, 0)));
  EXPECT_TRUE(cam.inImage(Vec2(-0.5, -0.5)));
  EXPECT_FALSE(cam.inImage(Vec2(-0.51, 10)));
  EXPECT_TRUE(cam.inImage(Vec2(751.5, 479.5)));
  EXPECT_FALSE(cam.inImage(Vec2(751.6, 10)));
  EXPECT_FALSE(cam.inImage(Vec2(5, 5), 10.0));
  EXPECT_TRUE(cam.inImage(Vec2(20, 20), 10.0));
}

}  // namespace
}  // namespace tagvio
