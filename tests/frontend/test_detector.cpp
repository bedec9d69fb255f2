// TagDetector on real images: AprilTag's own reference photos and a raw EuRoC AprilGrid image.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/frontend/detector.hpp"
#include "tagvio/frontend/pnp.hpp"
#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/tag_family.hpp"
#include "tagvio/frontend/tag_sheet.hpp"
#include "aprilgrid_still.hpp"

using tagvio::DetectorConfig;
using tagvio::TagDetection;
using tagvio::TagDetector;
using tagvio::Vec2;

namespace {

const std::string kData = TAGVIO_SHARED_DATA_DIR;

struct Expected {
  int id;
  std::array<Vec2, 4> p;  // AprilTag convention (+0.5 px)
};

// parse AprilTag's reference format `id, (x y), (x y), (x y), (x y)`
std::vector<Expected> readExpected(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path;
  std::vector<Expected> out;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    Expected e{};
    double v[8];
    int n = std::sscanf(line.c_str(), "%d, (%lf %lf), (%lf %lf), (%lf %lf), (%lf %lf)", &e.id, &v[0], &v[1], &v[2],
                        &v[3], &v[4], &v[5], &v[6], &v[7]);
    EXPECT_EQ(n, 9) << path << ": " << line;
    for (int k = 0; k < 4; ++k) e.p[k] = Vec2(v[2 * k], v[2 * k + 1]);
    out.push_back(e);
  }
  return out;
}

DetectorConfig upstreamTestConfig() {
  DetectorConfig c;
  c.family = "tag36h11";
  c.quad_decimate = 1.0;
  c.refine_edges = false;
  c.max_hamming = 2;
  c.min_decision_margin = 0.0;
  return c;
}

double maxCornerError(const TagDetection& d, const Expected& e) {
  double m = 0;
  for (int k = 0; k < 4; ++k) m = std::max(m, (d.corners_px[k] - (e.p[k] - Vec2(0.5, 0.5))).norm());
  return m;
}

}  // namespace

class AprilTagPhotos : public ::testing::TestWithParam<const char*> {};

// every reference detection is found, corners within 0.1 px once AprilTag's +0.5 px is removed.
// the reference was made on images decoded by AprilTag's own JPEG decoder (pjpeg); OpenCV's libjpeg decode differs
// by one grey level on ~2 % of the pixels, which moves a few corners by up to ~0.15 px. so: 0.1 px for at least
// 90 % of the tags, 0.2 px for every tag.
TEST_P(AprilTagPhotos, MatchesUpstreamReferenceCorners) {
  const std::string stem = kData + "/apriltag_photos/" + GetParam();
  cv::Mat gray = cv::imread(stem + ".jpg", cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(gray.empty()) << stem;
  const auto expected = readExpected(stem + ".txt");
  ASSERT_FALSE(expected.empty());

  TagDetector det(upstreamTestConfig());
  const auto found = det.detect(gray);
  EXPECT_EQ(found.size(), expected.size());
  for (size_t i = 1; i < found.size(); ++i) EXPECT_LE(found[i - 1].id, found[i].id) << "not sorted by id";

  int within = 0;
  double worst = 0;
  for (const auto& e : expected) {
    double best = std::numeric_limits<double>::infinity();
    for (const auto& d : found)
      if (d.id == e.id) best = std::min(best, maxCornerError(d, e));
    EXPECT_LT(best, 0.2) << "tag " << e.id << " at (" << e.p[0].transpose() << ") in " << GetParam();
    within += best < 0.1;
    worst = std::max(worst, best);
  }
  EXPECT_GE(within, 0.9 * double(expected.size()));
  std::printf("[ detector ] %s: %zu found / %zu expected, %d within 0.1 px, worst %.4f px\n", GetParam(),
              found.size(), expected.size(), within, worst);
}

INSTANTIATE_TEST_SUITE_P(Upstream, AprilTagPhotos,
                         ::testing::Values("33369213973_9d9bb4cc96_c", "34085369442_304b6bafd9_c",
                                           "34139872896_defdb2f8d9_c"));

// the convention shift is exactly -0.5 px: without it the reference corners would be off by ~0.7 px
TEST(TagDetector, CornersAreShiftedByHalfPixel) {
  const std::string stem = kData + "/apriltag_photos/34139872896_defdb2f8d9_c";
  cv::Mat gray = cv::imread(stem + ".jpg", cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(gray.empty());
  const auto expected = readExpected(stem + ".txt");
  const auto found = TagDetector(upstreamTestConfig()).detect(gray);
  ASSERT_FALSE(found.empty());
  // mean signed offset between detection and reference over all matched corners
  Vec2 sum = Vec2::Zero();
  int n = 0;
  for (const auto& e : expected)
    for (const auto& d : found)
      if (d.id == e.id && maxCornerError(d, e) < 0.1)
        for (int k = 0; k < 4; ++k, ++n) sum += d.corners_px[k] - e.p[k];
  ASSERT_GT(n, 0);
  EXPECT_NEAR(sum.x() / n, -0.5, 0.02);
  EXPECT_NEAR(sum.y() / n, -0.5, 0.02);
}


// The grid's black squares touch the tags' corners; a single AprilTag pass finds 30 of the 36 tags on this real
// image. With the grid passes and the look with the squares apart every tag is found, and every corner sits on one
// board homography.
TEST(TagDetector, AprilGridFamilyFindsTheKalibrBoardOnARealImage) {
  cv::Mat gray = cv::imread(tagvio::test::aprilGridStillImage(), cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(gray.empty());
  DetectorConfig c;
  c.family = "aprilgrid";
  const auto cam0 = tagvio::test::eurocPublishedCam0();  // as `tagvio run` gives it: the re-fits work in undistorted pixels
  const auto found = TagDetector(c).detect(gray, &cam0);
  std::set<int> ids;
  for (const auto& d : found) {
    EXPECT_GE(d.id, 0);
    EXPECT_LE(d.id, 35);
    ids.insert(d.id);
    for (const auto& p : d.corners_px) {
      EXPECT_GE(p.x(), -0.5);
      EXPECT_LE(p.x(), gray.cols - 0.5);
      EXPECT_GE(p.y(), -0.5);
      EXPECT_LE(p.y(), gray.rows - 0.5);
    }
  }
  EXPECT_EQ(ids.size(), found.size()) << "each grid id appears once";
  EXPECT_EQ(found.size(), 36u);
  const tagvio::test::BoardFit fit = tagvio::test::boardFit(found, cam0);
  std::printf("[ detector ] aprilgrid on raw EuRoC image: %zu of 36 tags, board homography rms %.3f px, worst %.3f "
              "px, %d of %zu corners over 0.5 px\n", fit.tags, fit.rms_px, fit.worst_px, fit.over_half_px, fit.corners);
  EXPECT_LT(fit.rms_px, 0.25);    // measured 0.224 (the lens bows these edges by <= 0.1 px)
  EXPECT_LE(fit.over_half_px, 1); // measured 1 of 144 (0.519 px); none with the camera tagvio calibrate finds (RealCamera.*)
  EXPECT_LT(fit.worst_px, 0.6);

  // one pass (grid_spacing 0) finds fewer: the completion is what finds the rest
  DetectorConfig one = c;
  one.grid_spacing = 0.0;
  EXPECT_LE(TagDetector(one).detect(gray).size(), 31u);

  // the stock family cannot see the two-cell border
  DetectorConfig stock;
  stock.family = "tag36h11";
  EXPECT_EQ(TagDetector(stock).detect(gray).size(), 0u);
}

// The corner check passes AprilTag's reference detections on its real photos and drops none of the default
// detector's own there; it catches a corner moved 4-10 px in any of 8 directions on every tag it checks (cells at
// a black border at least 2.5 px thick across each edge: smaller tags, tag36h11 under ~20 px, are not checked).
TEST(TagDetector, CornerCheckPassesRealCornersAndCatchesDisplacedOnes) {
  const double tol = DetectorConfig{}.max_edge_offset_px;
  int tags = 0, checked = 0, rejected_real = 0, displaced = 0, caught = 0, unchecked = 0;
  size_t found_plain = 0, found_checked = 0;
  for (const char* stem : {"33369213973_9d9bb4cc96_c", "34085369442_304b6bafd9_c", "34139872896_defdb2f8d9_c"}) {
    const std::string base = kData + "/apriltag_photos/" + stem;
    cv::Mat gray = cv::imread(base + ".jpg", cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(gray.empty()) << stem;
    DetectorConfig plain;
    plain.max_edge_offset_px = 0.0;
    found_plain += TagDetector(plain).detect(gray).size();
    found_checked += TagDetector().detect(gray).size();
    for (const Expected& e : readExpected(base + ".txt")) {
      ++tags;
      std::array<Vec2, 4> c;
      for (int k = 0; k < 4; ++k) c[k] = e.p[k] - Vec2(0.5, 0.5);
      const auto bad = tagvio::borderEdgeOutliers(gray, c, 8, tol);
      if (!bad) continue;
      ++checked;
      rejected_real += *bad >= 2;
      for (int k = 0; k < 4; ++k)
        for (double dist : {4.0, 6.0, 8.0, 10.0})
          for (int a = 0; a < 8; ++a) {
            std::array<Vec2, 4> moved = c;
            moved[k] += dist * Vec2(std::cos(a * M_PI / 4), std::sin(a * M_PI / 4));
            const auto bm = tagvio::borderEdgeOutliers(gray, moved, 8, tol);
            ++displaced;
            caught += bm && *bm >= 2;
            unchecked += !bm;
          }
    }
  }
  std::printf("[ detector ] corner check: %d of %d reference tags checkable, %d of them rejected; %d of %d displaced "
              "corners caught (%d of the others too small to check once moved); default detections kept %zu of %zu\n",
              checked, tags, rejected_real, caught, displaced, unchecked, found_checked, found_plain);
  EXPECT_EQ(tags, 47);
  EXPECT_GE(checked, 15);
  EXPECT_EQ(rejected_real, 0);
  EXPECT_EQ(caught, displaced - unchecked);  // every displaced quad that can still be checked is caught
  EXPECT_LE(unchecked, displaced / 20);       // measured 74 of 1920: moved inwards, cells under 2.5 px
  EXPECT_EQ(found_checked, found_plain);
}

TEST(TagDetector, RejectsNon8BitImages) {
  TagDetector det;
  EXPECT_THROW(det.detect(cv::Mat(48, 64, CV_8UC3, cv::Scalar(0, 0, 0))), tagvio::InputError);
  EXPECT_THROW(det.detect(cv::Mat(48, 64, CV_16UC1, cv::Scalar(0))), tagvio::InputError);
  EXPECT_THROW(det.detect(cv::Mat(48, 64, CV_32FC1, cv::Scalar(0))), tagvio::InputError);
  EXPECT_THROW(det.detect(cv::Mat()), tagvio::InputError);
  EXPECT_TRUE(det.detect(cv::Mat(48, 64, CV_8UC1, cv::Scalar(128))).empty());
}

TEST(TagDetector, BadConfigThrowsConfigError) {
  DetectorConfig c;
  c.family = "tag99h1";
  EXPECT_THROW(TagDetector{c}, tagvio::ConfigError);
  c = DetectorConfig{};
  c.quad_decimate = 0.5;
  EXPECT_THROW(TagDetector{c}, tagvio::ConfigError);
  c = DetectorConfig{};
  c.threads = 0;
  EXPECT_THROW(TagDetector{c}, tagvio::ConfigError);
  c = DetectorConfig{};
  c.max_hamming = 4;
  EXPECT_THROW(TagDetector{c}, tagvio::ConfigError);
  c = DetectorConfig{};
  c.max_edge_offset_px = -1.0;
  EXPECT_THROW(TagDetector{c}, tagvio::ConfigError);
  c = DetectorConfig{};
  c.grid_spacing = 1.5;
  EXPECT_THROW(TagDetector{c}, tagvio::ConfigError);
  c.grid_spacing = std::nan("");
  EXPECT_THROW(TagDetector{c}, tagvio::ConfigError);
}

// a sub-image view (stride != width) gives the same detections as a compact copy, shifted by the offset
TEST(TagDetector, HandlesRoiStride) {
  cv::Mat gray = cv::imread(kData + "/apriltag_photos/34139872896_defdb2f8d9_c.jpg", cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(gray.empty());
  const cv::Rect roi(100, 200, 500, 300);
  TagDetector det(upstreamTestConfig());
  const auto a = det.detect(gray(roi));
  const auto b = det.detect(gray(roi).clone());
  ASSERT_EQ(a.size(), b.size());
  ASSERT_GT(a.size(), 0u);
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].id, b[i].id);
    EXPECT_LT((a[i].corners_px[0] - b[i].corners_px[0]).norm(), 1e-9);
  }
}

// one detector per thread: concurrent detectors give identical results to a serial run
TEST(TagDetector, OneDetectorPerThreadIsConsistent) {
  cv::Mat gray = cv::imread(kData + "/apriltag_photos/34085369442_304b6bafd9_c.jpg", cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(gray.empty());
  const auto ref = TagDetector(upstreamTestConfig()).detect(gray);
  std::vector<std::vector<TagDetection>> res(2);
  std::vector<std::thread> th;
  for (int t = 0; t < 2; ++t)
    th.emplace_back([&, t] { res[t] = TagDetector(upstreamTestConfig()).detect(gray); });
  for (auto& t : th) t.join();
  for (const auto& r : res) {
    ASSERT_EQ(r.size(), ref.size());
    for (size_t i = 0; i < r.size(); ++i) EXPECT_EQ((r[i].corners_px[2] - ref[i].corners_px[2]).norm(), 0.0);
  }
}

namespace {

// a tag36h11 tag seen under a homography, rendered analytically: every pixel averages 8 x 8 sub-samples of the
// cell pattern (pixel-area integration, no resampling), then an optics blur. Truth: the black border's outer
// corners, i.e. cells (1, 1), (9, 1), (9, 9), (1, 9) mapped through H (cell coordinates -> OpenCV pixels).
struct SyntheticTag {
  cv::Mat gray;
  std::array<Vec2, 4> corners;
};

// With `cam` (of 320 x 240 px), `quad_px` is in undistorted pixels and the image is seen through the camera's
// distortion: each sub-sample is undistorted before the homography; the truth is the quad distorted.
SyntheticTag renderSyntheticTag(const std::array<Vec2, 4>& quad_px, double blur_sigma_px,
                                const std::string& family = "tag36h11", int id = 0,
                                const tagvio::CameraModel* cam = nullptr) {
  const tagvio::TagFamily fam(family);
  const int W = fam.totalWidth(), B = fam.widthAtBorder(), m = (W - B) / 2;
  const cv::Mat cells = fam.render(id, 1);
  // homography from cell coordinates (x right, y down, 0..W) to pixels, fixed by the border's outer corners
  std::vector<cv::Point2f> src{{float(m), float(m)}, {float(m + B), float(m)}, {float(m + B), float(m + B)},
                               {float(m), float(m + B)}};
  std::vector<cv::Point2f> dst;
  for (const auto& q : quad_px) dst.emplace_back(float(q.x()), float(q.y()));
  const cv::Matx33d H = cv::getPerspectiveTransform(src, dst);
  const cv::Matx33d Hi = H.inv();
  SyntheticTag t;
  cv::Mat f(240, 320, CV_64FC1);
  constexpr int S = 8;
  // through a camera, only the pixels near the quad are integrated (the distortion is costly to invert)
  double x0 = 0, x1 = f.cols, y0 = 0, y1 = f.rows;
  if (cam) {
    x0 = y0 = 1e9, x1 = y1 = -1e9;
    for (int s = 0; s <= 20; ++s)
      for (int k = 0; k < 4; ++k) {
        const Vec2 q = quad_px[k] + (s / 20.0) * (quad_px[(k + 1) % 4] - quad_px[k]);
        const Vec2 p = cam->normalizedToPixel(Vec2((q.x() - cam->cx) / cam->fx, (q.y() - cam->cy) / cam->fy));
        x0 = std::min(x0, p.x() - 12), x1 = std::max(x1, p.x() + 12), y0 = std::min(y0, p.y() - 12),
        y1 = std::max(y1, p.y() + 12);
      }
  }
  for (int v = 0; v < f.rows; ++v)
    for (int u = 0; u < f.cols; ++u) {
      if (u < x0 || u > x1 || v < y0 || v > y1) {
        f.at<double>(v, u) = 80;
        continue;
      }
      double acc = 0;
      for (int a = 0; a < S; ++a)
        for (int b = 0; b < S; ++b) {
          Vec2 q(u - 0.5 + (b + 0.5) / S, v - 0.5 + (a + 0.5) / S);
          if (cam) {
            const Vec2 xn = cam->unprojectNormalized(q);
            q = Vec2(cam->fx * xn.x() + cam->cx, cam->fy * xn.y() + cam->cy);
          }
          const cv::Vec3d p = Hi * cv::Vec3d(q.x(), q.y(), 1.0);
          const double x = p[0] / p[2], y = p[1] / p[2];
          double val = 80;  // background outside the quiet zone
          if (x >= 0 && y >= 0 && x < W && y < W) val = cells.at<uint8_t>(int(y), int(x)) > 127 ? 220 : 10;
          acc += val;
        }
      f.at<double>(v, u) = acc / (S * S);
    }
  if (blur_sigma_px > 0) cv::GaussianBlur(f, f, cv::Size(0, 0), blur_sigma_px);
  f.convertTo(t.gray, CV_8UC1);
  for (int k = 0; k < 4; ++k)
    t.corners[k] = cam ? cam->normalizedToPixel(Vec2((quad_px[k].x() - cam->cx) / cam->fx,
                                                     (quad_px[k].y() - cam->cy) / cam->fy))
                       : quad_px[k];
  return t;
}

// max over detected corners of the distance to the nearest true corner
double maxErrorToTruth(const std::vector<TagDetection>& dets, const std::array<Vec2, 4>& truth) {
  double m = 0;
  for (const auto& d : dets)
    for (const auto& c : d.corners_px) {
      double best = 1e9;
      for (const auto& t : truth) best = std::min(best, (c - t).norm());
      m = std::max(m, best);
    }
  return m;
}

}  // namespace

// several families in one detector: each tag is found with its own family, the k-th family's ids offset by
// kFamilyIdStride; the order of the list decides the offsets; bad lists are refused
TEST(TagDetector, SeveralFamiliesAtOnceKeepTheirIdsApart) {
  const std::array<Vec2, 4> quad{Vec2(100.0, 60.0), Vec2(210.0, 62.0), Vec2(212.0, 170.0), Vec2(98.0, 168.0)};
  cv::Mat img;
  cv::hconcat(renderSyntheticTag(quad, 0.6, "tag36h11", 3).gray, renderSyntheticTag(quad, 0.6, "tag25h9", 7).gray, img);
  auto ids = [&](const std::string& family) {
    DetectorConfig c;
    c.family = family;
    std::vector<int> out;
    for (const auto& d : TagDetector(c).detect(img)) out.push_back(d.id);
    return out;
  };
  EXPECT_EQ(ids("tag36h11"), (std::vector<int>{3}));
  EXPECT_EQ(ids("tag25h9"), (std::vector<int>{7}));
  EXPECT_EQ(ids("tag36h11,tag25h9"), (std::vector<int>{3, tagvio::kFamilyIdStride + 7}));
  EXPECT_EQ(ids("tag25h9, tag36h11"), (std::vector<int>{7, tagvio::kFamilyIdStride + 3}));
  for (const char* bad : {"tag36h11,tag36h11", "aprilgrid,tag36h11", "tag36h11,nope", ""}) {
    DetectorConfig c;
    c.family = bad;
    EXPECT_THROW(TagDetector{c}, tagvio::ConfigError) << bad;
  }
}

// the edge re-fit finds the corners of an area-integrated, blurred, perspective tag to a few hundredths of a pixel,
// over sub-pixel placements and blur widths where AprilTag's own corners are off by up to a tenth or more
TEST(TagDetector, SubpixelEdgesRecoverSyntheticCorners) {
  DetectorConfig plain;
  DetectorConfig refined;
  refined.subpixel_edges = true;
  TagDetector det_plain(plain), det_refined(refined);
  double worst_plain = 0, worst_refined = 0;
  int n = 0;
  for (double blur : {0.0, 0.6, 1.0})
    for (int k = 0; k < 6; ++k) {
      const double du = 0.17 * k, dv = 0.29 * k;
      // a tilted, foreshortened quad ~70-90 px across
      // (top-left, top-right, bottom-right, bottom-left, image y down: not mirrored)
      const std::array<Vec2, 4> quad{Vec2(128.6 + du, 77.9 + dv), Vec2(198.4 + du, 80.1 + dv),
                                     Vec2(205.9 + du, 157.2 + dv), Vec2(120.3 + du, 150.7 + dv)};
      const SyntheticTag t = renderSyntheticTag(quad, blur);
      const auto a = det_plain.detect(t.gray), b = det_refined.detect(t.gray);
      ASSERT_EQ(a.size(), 1u) << "blur " << blur << " placement " << k;
      ASSERT_EQ(b.size(), 1u) << "blur " << blur << " placement " << k;
      worst_plain = std::max(worst_plain, maxErrorToTruth(a, t.corners));
      worst_refined = std::max(worst_refined, maxErrorToTruth(b, t.corners));
      ++n;
    }
  std::printf("[ info ] %d synthetic tags: max corner error AprilTag %.4f px, with subpixel_edges %.4f px\n", n,
              worst_plain, worst_refined);
  EXPECT_LT(worst_refined, 0.05);
  EXPECT_LT(worst_refined, 0.5 * worst_plain);
}

// a border edge is straight in undistorted pixels: a tag near the corner of a strongly distorted image (the EuRoC
// lens's k1 = -0.28, here over a 320 x 240 image) bows its edges by tenths of a pixel, and the re-fit given the camera
// undoes it; without the camera the re-fit's straight lines are off by a few tenths at the corners
TEST(TagDetector, SubpixelEdgesUndoTheLensDistortionWhenGivenTheCamera) {
  tagvio::CameraModel cam;
  cam.width = 320, cam.height = 240;
  cam.fx = cam.fy = 200.0, cam.cx = 160.0, cam.cy = 120.0;
  cam.model = tagvio::DistortionModel::RadTan;
  cam.coeffs = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  DetectorConfig refined;
  refined.subpixel_edges = true;
  const TagDetector det(refined);
  double worst_cam = 0, worst_straight = 0;
  for (int k = 0; k < 4; ++k) {
    const double du = 0.23 * k, dv = 0.31 * k;
    // 60-70 px across, its outer corner at a normalised radius of about 0.9 (undistorted pixels)
    const std::array<Vec2, 4> quad{Vec2(8.4 + du, 14.1 + dv), Vec2(76.2 + du, 9.7 + dv), Vec2(81.5 + du, 74.9 + dv),
                                   Vec2(11.3 + du, 79.6 + dv)};
    const SyntheticTag t = renderSyntheticTag(quad, 0.6, "tag36h11", 0, &cam);
    const auto a = det.detect(t.gray, &cam), b = det.detect(t.gray);
    ASSERT_EQ(a.size(), 1u) << "placement " << k;
    ASSERT_EQ(b.size(), 1u) << "placement " << k;
    worst_cam = std::max(worst_cam, maxErrorToTruth(a, t.corners));
    worst_straight = std::max(worst_straight, maxErrorToTruth(b, t.corners));
  }
  std::printf("[ info ] distorted synthetic tags: max corner error with the camera %.4f px, straight edges %.4f px\n",
              worst_cam, worst_straight);
  EXPECT_LT(worst_cam, 0.06);  // measured 0.049
  EXPECT_LT(worst_cam, 0.25 * worst_straight);
  // the image must be the camera's
  EXPECT_THROW(det.detect(cv::Mat(100, 100, CV_8UC1, cv::Scalar(128)), &cam), tagvio::InputError);
}

// An AprilGrid tag's black border is two cells thick, so the corner check can judge it at half the cell size a
// tag36h11 needs: a 20 px tag (2 px cells, the far row of the `aprilgrid` scene) is checked, passes with its true
// corners and is caught with any corner 4 px out along its diagonal (where blur merges a grid square with the
// corner, AprilTag's quad takes in part of the square: 2.6-5 px on the far tags of an orbit render). Counted as a
// one-cell border it is too small to check.
TEST(TagDetector, CornerCheckJudgesSmallAprilGridTagsByTheirTwoCellBorder) {
  const std::array<Vec2, 4> quad{Vec2(150.0, 110.0), Vec2(170.5, 111.0), Vec2(171.0, 130.0), Vec2(149.5, 131.5)};
  const SyntheticTag t = renderSyntheticTag(quad, 0.5, "aprilgrid", 5);
  const double tol = DetectorConfig{}.max_edge_offset_px;
  const tagvio::TagFamily grid("aprilgrid");
  ASSERT_EQ(grid.blackBorderCells(), 2);
  EXPECT_FALSE(tagvio::borderEdgeOutliers(t.gray, t.corners, grid.widthAtBorder(), tol, 1).has_value());
  const auto good = tagvio::borderEdgeOutliers(t.gray, t.corners, grid.widthAtBorder(), tol, grid.blackBorderCells());
  ASSERT_TRUE(good.has_value());
  EXPECT_EQ(*good, 0);
  const Vec2 centre = 0.25 * (t.corners[0] + t.corners[1] + t.corners[2] + t.corners[3]);
  for (int k = 0; k < 4; ++k) {
    std::array<Vec2, 4> moved = t.corners;
    moved[k] += 4.0 * (moved[k] - centre).normalized();
    const auto bad = tagvio::borderEdgeOutliers(t.gray, moved, grid.widthAtBorder(), tol, grid.blackBorderCells());
    ASSERT_TRUE(bad.has_value()) << k;
    EXPECT_GE(*bad, 2) << "corner " << k;
  }
}

// A board turned in the image. The grid's squares touch the tags' corners; turned, the touch joins a square to a
// tag's border on the pixel grid and AprilTag finds no quad. A rendered 6 x 6 board (tags of 35 px, an optics blur
// of 0.6 px) turned by 0, 10, 20, 30 and 45 deg: 35, 35, 35, 36, 36 of its 36 tags (the grid passes alone: 35, 35,
// 30, 10, 32; on a twin render turned alike 36, 21, 5, 13, 3), every corner within 0.4 px of one board homography
// (measured 0.26-0.37 px, the same with or without the look with the squares apart).
TEST(TagDetector, AprilGridTurnedInTheImageIsFound) {
  tagvio::AprilGridOptions o;
  o.size_m = 0.006;
  o.dpi = 600.0;  // 142 px tags, 35 px once the board is averaged down 4 x 4 (edges exact to 1/8 px)
  const tagvio::AprilGridSheet g = tagvio::renderAprilGrid(o);
  cv::Rect board = g.tag_rects[0];
  for (const cv::Rect& r : g.tag_rects) board |= r;
  const int gap = static_cast<int>(std::lround(g.gap_mm * g.px_per_mm)), pad = 240;
  cv::Mat fine(board.height + 2 * pad, board.width + 2 * pad, CV_8UC1, cv::Scalar(110));
  const cv::Rect withGap(board.x - gap, board.y - gap, board.width + 2 * gap, board.height + 2 * gap);
  g.image(withGap).copyTo(fine(cv::Rect(pad - gap, pad - gap, withGap.width, withGap.height)));
  cv::Mat base;
  cv::resize(fine, base, cv::Size(fine.cols / 4, fine.rows / 4), 0, 0, cv::INTER_AREA);
  DetectorConfig c;
  c.family = "aprilgrid";
  tagvio::CameraModel pinhole;
  pinhole.model = tagvio::DistortionModel::None;
  for (double deg : {0.0, 10.0, 20.0, 30.0, 45.0}) {
    const cv::Point2f centre(0.5f * float(base.cols), 0.5f * float(base.rows));
    const cv::Mat R = cv::getRotationMatrix2D(centre, deg, 1.0);
    cv::Mat img;
    cv::warpAffine(base, img, R, base.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(110));
    cv::GaussianBlur(img, img, cv::Size(0, 0), 0.6);
    const std::vector<TagDetection> found = TagDetector(c).detect(img);
    const tagvio::test::BoardFit fit = tagvio::test::boardFit(found, pinhole);
    std::printf("[ detector ] aprilgrid turned by %2.0f deg: %zu of 36 tags, worst corner %.3f px off the board "
                "homography\n", deg, fit.tags, fit.worst_px);
    EXPECT_GE(fit.tags, 35u) << deg << " deg";
    EXPECT_LT(fit.worst_px, 0.4) << deg << " deg";
  }
}
