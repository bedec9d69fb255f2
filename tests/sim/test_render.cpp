// Rendering: every tag of every scene is detected with the right id from a near-frontal view, detector corners
// match the analytic projection of the ground-truth corners (pinhole, EuRoC off-centre intrinsics, radtan
// distortion), and the image stress functions do what they document.
//
// Pixel convention: OpenCV's (pixel centres at integers) for CameraModel::project and for TagDetector, which
// removes AprilTag's +0.5 px.
//
// Set TAGVIO_DOC_IMAGES_DIR to write one frame per scene and a blurred frame there (docs/images/).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <random>
#include <string>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "test_paths.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/sim/image_stress.hpp"
#include "tagvio/sim/renderer.hpp"
#include "tagvio/sim/scene.hpp"

using namespace tagvio;
using namespace tagvio::sim;

namespace {

using tagvio::test::scenePath;

// EuRoC cam0 intrinsics (off-centre principal point, fx != fy) and radtan coefficients
CameraModel eurocCamera(bool distorted) {
  CameraModel c;
  c.width = 752;
  c.height = 480;
  c.fx = 458.654;
  c.fy = 457.296;
  c.cx = 367.215;
  c.cy = 248.375;
  if (distorted) {
    c.model = DistortionModel::RadTan;
    c.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  }
  return c;
}

// a camera MuJoCo renders directly: square pixels, centred principal point, no distortion
CameraModel directCamera() {
  CameraModel c;
  c.width = 752;
  c.height = 480;
  c.fx = c.fy = 458.0;
  c.cx = (c.width - 1) / 2.0;
  c.cy = (c.height - 1) / 2.0;
  return c;
}

// camera somewhere like EuRoC's: rotated and offset from the IMU
Pose testExtrinsics() { return Pose(expQuat(Vec3(0.02, -0.03, M_PI / 2)), Vec3(-0.021, -0.064, 0.009)); }

// tagvio camera (x right, y down, z forward) at `eye` looking at `target`, image-up along `up`
Pose lookAt(const Vec3& eye, const Vec3& target, const Vec3& up) {
  const Vec3 z = (target - eye).normalized();
  const Vec3 x = (-up).cross(z).normalized();
  const Vec3 y = z.cross(x);
  Mat3 R;
  R.col(0) = x;
  R.col(1) = y;
  R.col(2) = z;
  return Pose(R, eye);
}

// camera in the tag frame: distance d, tilted by `tilt` towards azimuth `az`, rolled by `roll` [rad],
// looking at a point offset (ox, oy) [m] from the tag centre (so the tag is off the image centre)
Pose viewOfTag(const TagInfo& t, double d, double tilt, double az, double roll, double ox = 0, double oy = 0) {
  const Vec3 eye_tag(d * std::sin(tilt) * std::cos(az), d * std::sin(tilt) * std::sin(az), d * std::cos(tilt));
  const Vec3 up_tag(-std::sin(roll), std::cos(roll), 0.0);
  const Pose T_tag_cam = lookAt(eye_tag, Vec3(ox, oy, 0), up_tag);
  return t.T_world_tag * T_tag_cam;  // T_world_cam
}

double median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

DetectorConfig accurateDetector(const std::string& family) {
  DetectorConfig dc;
  dc.family = family;
  dc.quad_decimate = 1.0;
  dc.refine_edges = true;
  return dc;
}

struct Errors {
  std::vector<double> err;
  int missed = 0;
};

// render the view, detect, compare with the analytic projection; appends corner errors [px]
void checkView(Renderer& r, const TagDetector& det, const Scene& s, const TagInfo& t, const Pose& T_world_cam,
               Errors& out, cv::Mat* image = nullptr, bool quiet_miss = false) {
  const Pose T_world_imu = T_world_cam * s.cameraExtrinsics().inverse();
  std::array<Vec2, 4> gt;
  ASSERT_TRUE(r.projectTag(T_world_imu, t, gt, 2.0)) << "tag " << t.id << " not in view";
  const cv::Mat img = r.render(T_world_imu);
  ASSERT_EQ(img.type(), CV_8UC1);
  ASSERT_EQ(img.cols, r.camera().width);
  ASSERT_EQ(img.rows, r.camera().height);
  if (image) *image = img;
  const auto dets = det.detect(img);
  const TagDetection* found = nullptr;
  for (const auto& d : dets)
    if (d.id == t.id) found = &d;
  if (!found) {
    ++out.missed;
    if (!quiet_miss) ADD_FAILURE() << "tag " << t.family << ":" << t.id << " not detected in " << s.name();
    return;
  }
  for (int i = 0; i < 4; ++i) out.err.push_back((found->corners_px[i] - gt[i]).norm());
}

}  // namespace

// every tag of every scene, a near-frontal view (slightly tilted and rolled so no edge is pixel-aligned),
// EuRoC intrinsics through the remap path
class EveryTag : public ::testing::TestWithParam<std::string> {};

TEST_P(EveryTag, DetectedWithRightIdAndAccurateCorners) {
  Scene s = Scene::fromFile(scenePath(GetParam()));
  s.setCameraExtrinsics(testExtrinsics());
  const CameraModel cam = eurocCamera(false);
  Renderer r(s, cam);
  EXPECT_TRUE(r.usesRemap());
  ASSERT_FALSE(s.tags().empty());
  const TagDetector det(accurateDetector(s.tags().front().family));
  Errors e;
  int k = 0;
  for (const auto& t : s.tags()) {
    // the tag spans ~110 px. On the AprilGrid the black squares touch the tag corners and AprilTag's
    // segmentation sometimes merges them with the border (as on real EuRoC images): try a few views there.
    // the retries come closer to frontal and larger
    const int tries = t.family == "aprilgrid" ? 4 : 1;
    for (int v = 0; v < tries; ++v) {
      const double d = t.size * cam.fx / (110.0 + 25 * v);
      const double tilt = (0.12 + 0.05 * (k % 4)) / (1 + v), az = 0.7 * k + 1.3 * v;
      const double roll = (0.15 + 0.11 * (k % 5)) / (1 + 2 * v);
      const int before = e.missed;
      checkView(r, det, s, t, viewOfTag(t, d, tilt, az, roll), e, nullptr, v + 1 < tries);
      if (e.missed == before) break;
      if (v + 1 < tries) --e.missed;  // only the last view of a tag counts as a miss
    }
    ++k;
  }
  EXPECT_EQ(e.missed, 0);
  ASSERT_FALSE(e.err.empty());
  const double med = median(e.err), mx = *std::max_element(e.err.begin(), e.err.end());
  RecordProperty("median_corner_error_px", std::to_string(med));
  RecordProperty("max_corner_error_px", std::to_string(mx));
  std::printf("[%s] %zu corners: median %.3f px, max %.3f px\n", GetParam().c_str(), e.err.size(), med, mx);
  EXPECT_LE(med, 0.1);
  EXPECT_LE(mx, 0.5);
}

INSTANTIATE_TEST_SUITE_P(AllScenes, EveryTag, ::testing::Values("table", "room", "dense", "aprilgrid"));

// a set of oblique, off-centre views of the table tags, straight MuJoCo pinhole (no remap)
// n views of tag 1 at varied distance, tilt, azimuth, roll and image position: every tag detected, corner errors
// against the projection median <= 0.1 px, max <= 0.5 px
static void checkViewSweep(Renderer& r, const Scene& s, int n, const char* label) {
  const TagDetector det(accurateDetector("tag36h11"));
  Errors e;
  const TagInfo& t = *s.findTag(1);
  for (int k = 0; k < n; ++k) {
    const double d = 0.45 + 0.08 * k, tilt = 0.1 + 0.07 * k, az = 0.9 * k, roll = 0.2 + 0.37 * k;
    checkView(r, det, s, t, viewOfTag(t, d, tilt, az, roll, 0.05 * std::cos(k), 0.04 * std::sin(k)), e);
  }
  EXPECT_EQ(e.missed, 0);
  const double med = median(e.err), mx = *std::max_element(e.err.begin(), e.err.end());
  std::printf("[%s] %zu corners: median %.3f px, max %.3f px\n", label, e.err.size(), med, mx);
  EXPECT_LE(med, 0.1);
  EXPECT_LE(mx, 0.5);
}

TEST(Render, DirectPinholeCornersMatchProjection) {
  Scene s = Scene::fromFile(scenePath("table"));
  s.setCameraExtrinsics(testExtrinsics());
  Renderer r(s, directCamera());
  EXPECT_FALSE(r.usesRemap());
  checkViewSweep(r, s, 8, "direct pinhole");
}

// the optics blur (a Gaussian PSF before the remap) softens edges, keeps the brightness and leaves the corners
// where the projection puts them; an out-of-range sigma is a ConfigError
TEST(Render, OpticsBlurSoftensEdgesKeepsCorners) {
  Scene s = Scene::fromFile(scenePath("table"));
  s.setCameraExtrinsics(testExtrinsics());
  RenderOptions ro;
  ro.optics_blur_px = 0.8;
  Renderer sharp(s, eurocCamera(false));
  Renderer soft(s, eurocCamera(false), ro);
  const TagInfo& t = *s.findTag(1);
  const Pose view = viewOfTag(t, 0.6, 0.3, 0.5, 0.4);
  const cv::Mat a = sharp.render(view), b = soft.render(view);
  auto edgeEnergy = [](const cv::Mat& im) {
    cv::Mat gx;
    cv::Sobel(im, gx, CV_32F, 1, 0);
    return cv::norm(gx, cv::NORM_L2SQR);
  };
  EXPECT_LT(edgeEnergy(b), 0.8 * edgeEnergy(a));
  EXPECT_NEAR(cv::mean(a)[0], cv::mean(b)[0], 0.5);
  checkViewSweep(soft, s, 6, "optics blur 0.8 px");
  RenderOptions bad;
  bad.optics_blur_px = -1;
  EXPECT_THROW(Renderer(s, eurocCamera(false), bad), ConfigError);
}

// the remap path reproduces MuJoCo's own image when the camera needs no remap
TEST(Render, ForcedRemapReproducesDirectImage) {
  Scene s = Scene::fromFile(scenePath("table"));
  const CameraModel cam = directCamera();
  RenderOptions ro;
  ro.force_remap = true;
  Renderer direct(s, cam);
  Renderer remapped(s, cam, ro);
  ASSERT_TRUE(remapped.usesRemap());
  const TagInfo& t = *s.findTag(0);
  const Pose T_world_imu = viewOfTag(t, 0.6, 0.3, 0.5, 0.4);
  const cv::Mat a = direct.render(T_world_imu);
  const cv::Mat b = remapped.render(T_world_imu);
  // sub-pixel resampling blurs a little: compare the images slightly smoothed
  cv::Mat af, bf, diff;
  cv::GaussianBlur(a, af, cv::Size(0, 0), 1.0);
  cv::GaussianBlur(b, bf, cv::Size(0, 0), 1.0);
  cv::absdiff(af, bf, diff);
  const double mean_diff = cv::mean(diff)[0];
  EXPECT_LT(mean_diff, 1.0);
  EXPECT_GT(cv::mean(a)[0], 20.0);  // not a black frame
}

// radtan (EuRoC coefficients): detected corners follow the distorted projection, not the pinhole one
TEST(Render, RadTanDistortedCornersMatchDistortedProjection) {
  Scene s = Scene::fromFile(scenePath("table"));
  s.setCameraExtrinsics(testExtrinsics());
  const CameraModel cam = eurocCamera(true);
  const CameraModel pin = eurocCamera(false);
  Renderer r(s, cam);
  const TagDetector det(accurateDetector("tag36h11"));
  Errors e;
  std::vector<double> pinhole_err;
  const TagInfo& t = *s.findTag(1);
  // the tag away from the centre where distortion is strong (~ 60-85 % of the half image)
  const double offs[][2] = {{0.30, 0.18}, {-0.30, 0.18}, {0.30, -0.18}, {-0.30, -0.18}, {0.34, 0.0}, {0.0, 0.22}};
  int k = 0;
  for (const auto& o : offs) {
    const double d = 1.05;
    const Pose T_world_cam = viewOfTag(t, d, 0.1, 0.8 * k, 0.3 + 0.2 * k, o[0], o[1]);
    checkView(r, det, s, t, T_world_cam, e);
    const Pose T_cam_world = T_world_cam.inverse();
    for (int i = 0; i < 4; ++i) {
      const Vec2 pd = cam.project(T_cam_world * t.corner(i));
      const Vec2 pp = pin.project(T_cam_world * t.corner(i));
      pinhole_err.push_back((pd - pp).norm());
    }
    ++k;
  }
  EXPECT_EQ(e.missed, 0);
  const double med = median(e.err), mx = *std::max_element(e.err.begin(), e.err.end());
  std::printf("[radtan] %zu corners: median %.3f px, max %.3f px (distortion displaces them by median %.1f px)\n",
              e.err.size(), med, mx, median(pinhole_err));
  EXPECT_GT(median(pinhole_err), 3.0);  // the views really are distorted
  EXPECT_LE(med, 0.25);
  EXPECT_LE(mx, 1.0);
}

TEST(Render, ProjectRejectsPointsBehindAndOutside) {
  Scene s = Scene::fromFile(scenePath("table"));
  Renderer r(s, eurocCamera(true));
  Vec2 px;
  const Pose T_world_cam = lookAt(Vec3(0, 0, 1), Vec3(0, 0, 0), Vec3::UnitY());
  EXPECT_TRUE(r.project(T_world_cam, Vec3(0, 0, 0), px));
  EXPECT_NEAR(px.x(), 367.215, 1e-6);
  EXPECT_NEAR(px.y(), 248.375, 1e-6);
  EXPECT_FALSE(r.project(T_world_cam, Vec3(0, 0, 2), px));   // behind
  EXPECT_FALSE(r.project(T_world_cam, Vec3(5, 0, 0), px));   // far outside the view
}

TEST(ImageStress, MotionBlurAveragesSubFramesCentredOnStamp) {
  // sub-frame times: centred on the stamp, equal slices
  std::vector<double> times;
  const cv::Mat out = motionBlur(
      [&](double t) {
        times.push_back(t);
        return cv::Mat(4, 4, CV_8UC1, cv::Scalar(times.size() == 1 ? 10 : 30));
      },
      2.0, 0.01, 4);
  ASSERT_EQ(times.size(), 4u);
  EXPECT_NEAR(times[0], 2.0 - 0.00375, 1e-12);
  EXPECT_NEAR(times[3], 2.0 + 0.00375, 1e-12);
  EXPECT_EQ(out.at<uint8_t>(0, 0), 25);  // (10 + 3 * 30) / 4
  EXPECT_THROW(motionBlur([](double) { return cv::Mat(); }, 0, 0.01, 0), ConfigError);
}

TEST(ImageStress, BlurredRenderLosesEdgeEnergy) {
  Scene s = Scene::fromFile(scenePath("table"));
  Renderer r(s, eurocCamera(false));
  const TagInfo& t = *s.findTag(1);
  const Pose T0 = viewOfTag(t, 0.6, 0.2, 0.3, 0.2);
  // 1.5 m/s sideways during a 10 ms exposure: ~ 11 px of smear at 0.6 m
  auto at = [&](double tt) { return r.render(Pose(T0.q, T0.p + Vec3(1.5 * tt, 0, 0))); };
  const cv::Mat sharp = at(0.0);
  const cv::Mat blurred = motionBlur(at, 0.0, 0.01, 8);
  cv::Mat gs, gb;
  cv::Sobel(sharp, gs, CV_32F, 1, 0);
  cv::Sobel(blurred, gb, CV_32F, 1, 0);
  EXPECT_LT(cv::norm(gb), 0.6 * cv::norm(gs));
  if (const char* dir = std::getenv("TAGVIO_DOC_IMAGES_DIR")) {
    cv::Mat small;
    cv::resize(blurred, small, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
    cv::imwrite(std::string(dir) + "/blurred_table.png", small);
  }
}

TEST(ImageStress, PixelNoiseHasDocumentedVarianceAndIsSeeded) {
  const cv::Mat flat(200, 200, CV_8UC1, cv::Scalar(100));
  PixelNoise pn;
  pn.gain_dn_per_e = 0.08;
  pn.read_noise_dn = 2.0;
  std::mt19937_64 a(7), b(7), c(8);
  const cv::Mat na = addPixelNoise(flat, pn, a);
  const cv::Mat nb = addPixelNoise(flat, pn, b);
  const cv::Mat nc = addPixelNoise(flat, pn, c);
  EXPECT_EQ(cv::norm(na, nb, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(na, nc, cv::NORM_INF), 0.0);
  cv::Scalar mean, sd;
  cv::meanStdDev(na, mean, sd);
  const double expected = std::sqrt(0.08 * 100 + 4.0);  // sqrt(gain S + read^2) = 3.46 DN
  EXPECT_NEAR(mean[0], 100.0, 0.1);
  EXPECT_NEAR(sd[0], expected, 0.05 * expected);
}

TEST(ImageStress, ExposureScaling) {
  const cv::Mat img(2, 2, CV_8UC1, cv::Scalar(100));
  EXPECT_EQ(scaleExposure(img, 0.5).at<uint8_t>(0, 0), 50);
  EXPECT_EQ(scaleExposure(img, 3.0).at<uint8_t>(0, 0), 255);
  EXPECT_EQ(scaleExposure(img, 1.0, 10.0).at<uint8_t>(1, 1), 110);
}

TEST(ImageStress, FullOccluderHidesTagPartialKeepsOthers) {
  Scene s = Scene::fromFile(scenePath("table"));
  Renderer r(s, eurocCamera(false));
  const TagInfo& t = *s.findTag(1);
  const Pose T_world_imu = viewOfTag(t, 0.9, 0.15, 0.3, 0.2);
  const cv::Mat img = r.render(T_world_imu);
  std::array<Vec2, 4> c1;
  ASSERT_TRUE(r.projectTag(T_world_imu, t, c1));
  const TagDetector det(accurateDetector("tag36h11"));
  auto ids = [&](const cv::Mat& im) {
    std::vector<int> v;
    for (const auto& d : det.detect(im)) v.push_back(d.id);
    return v;
  };
  ASSERT_EQ(ids(img), (std::vector<int>{0, 1, 2}));
  std::mt19937_64 rng(3);
  for (int k = 0; k < 4; ++k) {
    cv::Mat occ = img.clone();
    drawOccluder(occ, makeTagOccluder(c1, 1.0, rng));
    EXPECT_EQ(ids(occ), (std::vector<int>{0, 2})) << "draw " << k;
  }
  // occludeTags with probability 1 hits every tag, with 0 none
  cv::Mat all = img.clone();
  OcclusionConfig oc;
  oc.tag_probability = 1.0;
  oc.min_coverage = oc.max_coverage = 1.0;
  EXPECT_EQ(occludeTags(all, {c1}, oc, rng), (std::vector<int>{0}));
  oc.tag_probability = 0.0;
  cv::Mat none = img.clone();
  EXPECT_TRUE(occludeTags(none, {c1}, oc, rng).empty());
  EXPECT_EQ(cv::norm(none, img, cv::NORM_INF), 0.0);
}

TEST(ImageStress, DropFrameFrequency) {
  std::mt19937_64 rng(11);
  int drops = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) drops += dropFrame(0.2, rng);
  // binomial sd = sqrt(n p (1-p)) = 56.6: 4 sigma band
  EXPECT_NEAR(drops, 0.2 * n, 4 * 56.6);
  EXPECT_THROW(dropFrame(1.5, rng), ConfigError);
}

// one frame per scene for the docs (only when TAGVIO_DOC_IMAGES_DIR is set); always checks the frame is lit
TEST(Render, SceneOverviewFramesAreLit) {
  for (const std::string name : {"table", "room", "dense", "aprilgrid"}) {
    Scene s = Scene::fromFile(scenePath(name));
    Renderer r(s, eurocCamera(false));
    const MotionAnchor a = s.anchor(Pose());
    Pose T_world_cam;
    if (name == "room" || name == "dense")
      T_world_cam = lookAt(Vec3(-0.8, -1.5, 1.6), Vec3(0.6, 0.6, 0.9), Vec3::UnitZ());
    else
      T_world_cam = lookAt(a.target + Vec3(0.05, -0.55 * a.distance, 0.85 * a.distance), a.target, Vec3::UnitY());
    const cv::Mat img = r.render(T_world_cam);
    cv::Scalar mean, sd;
    cv::meanStdDev(img, mean, sd);
    EXPECT_GT(mean[0], 40.0) << name;
    EXPECT_LT(mean[0], 220.0) << name;
    EXPECT_GT(sd[0], 10.0) << name;  // something in view, not a flat void
    if (const char* dir = std::getenv("TAGVIO_DOC_IMAGES_DIR")) {
      cv::Mat small;
      cv::resize(img, small, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
      cv::imwrite(std::string(dir) + "/scene_" + name + ".png", small);
    }
  }
}
