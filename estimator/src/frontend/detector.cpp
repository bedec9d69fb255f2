#include "tagvio/frontend/detector.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <tuple>
#include <vector>

#include <opencv2/imgproc.hpp>

extern "C" {
#include <apriltag/apriltag.h>
#include <apriltag/common/image_types.h>
#include <apriltag/common/zarray.h>
}

#include "tagvio/core/errors.hpp"
#include "tagvio/frontend/tag_family.hpp"

namespace tagvio {
namespace {

// owning handles for the two C objects a detection run touches
struct DetectorDeleter {
  void operator()(apriltag_detector_t* td) const { apriltag_detector_destroy(td); }
};
struct DetectionsDeleter {
  void operator()(zarray_t* za) const { apriltag_detections_destroy(za); }
};
using DetectorPtr = std::unique_ptr<apriltag_detector_t, DetectorDeleter>;
using DetectionsPtr = std::unique_ptr<zarray_t, DetectionsDeleter>;

}  // namespace

std::vector<std::string> detectorFamilies(const DetectorConfig& cfg) {
  std::vector<std::string> out;
  std::string cur;
  for (char ch : cfg.family + ",") {
    if (ch == ',') {
      if (!cur.empty()) out.push_back(cur);
      cur.clear();
    } else if (ch != ' ') {
      cur += ch;
    }
  }
  return out;
}

void validateDetectorConfig(const DetectorConfig& cfg) {
  const std::vector<std::string> fams = detectorFamilies(cfg);
  if (fams.empty()) throw ConfigError("detector family is empty");
  for (size_t i = 0; i < fams.size(); ++i) {
    TagFamily check(fams[i]);  // throws for an unknown family
    for (size_t j = 0; j < i; ++j)
      if (fams[j] == fams[i]) throw ConfigError("detector family " + fams[i] + " is listed twice");
  }
  if (fams.size() > 1 && std::count(fams.begin(), fams.end(), "aprilgrid"))
    throw ConfigError("detector family aprilgrid cannot be combined with other families (its grid completion "
                      "assumes one board)");
  if (!(cfg.quad_decimate >= 1.0) || !std::isfinite(cfg.quad_decimate))
    throw ConfigError("detector quad_decimate must be >= 1 (got " + std::to_string(cfg.quad_decimate) + ")");
  if (!(cfg.quad_sigma >= 0.0) || !std::isfinite(cfg.quad_sigma))
    throw ConfigError("detector quad_sigma must be >= 0 (got " + std::to_string(cfg.quad_sigma) + ")");
  if (cfg.threads < 1) throw ConfigError("detector threads must be >= 1 (got " + std::to_string(cfg.threads) + ")");
  if (cfg.max_hamming < 0 || cfg.max_hamming > 3)
    throw ConfigError("detector max_hamming must be in 0..3 (got " + std::to_string(cfg.max_hamming) + ")");
  if (!std::isfinite(cfg.min_decision_margin)) throw ConfigError("detector min_decision_margin must be finite");
  if (!(cfg.max_edge_offset_px >= 0.0) || !std::isfinite(cfg.max_edge_offset_px))
    throw ConfigError("detector max_edge_offset_px must be >= 0 (got " + std::to_string(cfg.max_edge_offset_px) + ")");
  if (!(cfg.grid_spacing >= 0.0 && cfg.grid_spacing <= 1.0))
    throw ConfigError("detector grid_spacing must be in [0, 1] (got " + std::to_string(cfg.grid_spacing) + ")");
}

namespace {

// An AprilGrid's black squares sit in the gaps between the tags, each touching four tag corners. Where blur merges
// a square with a tag's border, AprilTag's segmentation sees no quad. Paint a found tag, half the gap around it and
// the squares at its corners with the gap's white level, so that the next pass sees its neighbours' borders clean.
// Tag coordinates: the border's outer corners at (+-1, +-1), so the gap is 2 spacing wide.
// A tag's plane in its own coordinates (the border's outer corners at (+-1, +-1)) mapped to the image.
struct TagPlane {
  cv::Matx33d H;
  explicit TagPlane(const std::array<Vec2, 4>& c) {
    const std::vector<cv::Point2f> unit{{-1.f, -1.f}, {1.f, -1.f}, {1.f, 1.f}, {-1.f, 1.f}};
    std::vector<cv::Point2f> px;
    for (const auto& p : c) px.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
    H = cv::getPerspectiveTransform(unit, px);
  }
  Vec2 operator()(double x, double y) const {
    const cv::Vec3d q = H * cv::Vec3d(x, y, 1.0);
    return Vec2(q[0] / q[2], q[1] / q[2]);
  }
};

// mean intensity at tag-plane points, false if one is outside the image
bool meanAt(const cv::Mat& gray, const TagPlane& at, const std::vector<Vec2>& pts, double& mean) {
  double s = 0;
  for (const Vec2& t : pts) {
    const Vec2 p = at(t.x(), t.y());
    const int u = static_cast<int>(std::lround(p.x())), v = static_cast<int>(std::lround(p.y()));
    if (u < 0 || v < 0 || u >= gray.cols || v >= gray.rows) return false;
    s += gray.at<uint8_t>(v, u);
  }
  mean = s / double(pts.size());
  return true;
}

// Whether a grid neighbour of a found tag looks missing: its place (one tag pitch away in the found tag's plane)
// is in the image, no found tag is there, and its border ring is dark like a tag's border rather than bright like
// the gap. Only then is another pass worth its cost.
bool missingNeighbour(const cv::Mat& gray, const std::array<Vec2, 4>& c, double spacing,
                      const std::vector<Vec2>& centres) {
  const TagPlane at(c);
  const double pitch = 2.0 + 2.0 * spacing, mid = 1.0 + spacing;
  double white = 0, black = 0;
  if (!meanAt(gray, at, {Vec2(mid, 0), Vec2(-mid, 0), Vec2(0, mid), Vec2(0, -mid)}, white) ||
      !meanAt(gray, at, {Vec2(0.9, 0), Vec2(-0.9, 0), Vec2(0, 0.9), Vec2(0, -0.9)}, black))
    return false;
  const double edge = (at(1, 0) - at(-1, 0)).norm();
  for (const Vec2& n : {Vec2(pitch, 0), Vec2(-pitch, 0), Vec2(0, pitch), Vec2(0, -pitch)}) {
    const Vec2 q = at(n.x(), n.y());
    if (std::any_of(centres.begin(), centres.end(), [&](const Vec2& x) { return (x - q).norm() < 0.5 * edge; }))
      continue;
    double ring = 0;
    if (meanAt(gray, at, {n + Vec2(0.9, 0), n + Vec2(-0.9, 0), n + Vec2(0, 0.9), n + Vec2(0, -0.9)}, ring) &&
        ring < 0.5 * (white + black))
      return true;
  }
  return false;
}

void eraseGridTag(cv::Mat& work, const cv::Mat& gray, const std::array<Vec2, 4>& c, double spacing) {
  const TagPlane at(c);
  const double gap = 2.0 * spacing;
  // white level: the median of the gap's middle beside the four edges
  std::vector<int> white;
  const double mid = 1.0 + 0.5 * gap;
  for (const Vec2& t : {Vec2(mid, 0), Vec2(-mid, 0), Vec2(0, mid), Vec2(0, -mid)}) {
    const Vec2 p = at(t.x(), t.y());
    const int u = static_cast<int>(std::lround(p.x())), v = static_cast<int>(std::lround(p.y()));
    if (u >= 0 && v >= 0 && u < gray.cols && v < gray.rows) white.push_back(gray.at<uint8_t>(v, u));
  }
  if (white.empty()) return;
  std::nth_element(white.begin(), white.begin() + long(white.size() / 2), white.end());
  const cv::Scalar level(white[white.size() / 2]);
  auto fill = [&](const std::array<Vec2, 4>& quad) {
    std::array<cv::Point, 4> pts;
    for (size_t i = 0; i < 4; ++i) {
      const Vec2 p = at(quad[i].x(), quad[i].y());
      pts[i] = cv::Point(static_cast<int>(std::lround(p.x() * 16)), static_cast<int>(std::lround(p.y() * 16)));
    }
    cv::fillConvexPoly(work, pts.data(), 4, level, cv::LINE_8, 4);
  };
  const double e = 1.0 + 0.5 * gap, s = 1.0 + gap + 0.1;  // the squares a little beyond their far corner
  fill({Vec2(-e, -e), Vec2(e, -e), Vec2(e, e), Vec2(-e, e)});
  for (const double sx : {-1.0, 1.0})
    for (const double sy : {-1.0, 1.0}) fill({Vec2(sx, sy), Vec2(sx * s, sy), Vec2(sx * s, sy * s), Vec2(sx, sy * s)});
}

// An AprilGrid's squares touch its tags' corners. Seen turned in the image, a touch joins a square to a tag's border
// on the pixel grid and AprilTag's segmentation finds no quad there (a rendered board turned by 20 deg: 5 of its 36
// tags found, 45 deg: 3). At twice the size with every dark area thinned by one pixel (half a pixel of the original),
// the squares come apart from the tags while the data cells stay readable (the same boards: 34 and 36).
cv::Mat junctionsApart(const cv::Mat& gray) {
  cv::Mat big;
  cv::resize(gray, big, cv::Size(), 2.0, 2.0, cv::INTER_CUBIC);
  cv::dilate(big, big, cv::Mat::ones(3, 3, CV_8U));
  return big;
}

// the most passes over one AprilGrid image (each finds the tags next to the ones found before)
constexpr int kMaxGridPasses = 4;
// AprilGrid: a detection is dropped when a corner lies further than this from where the lines through its edges'
// steps meet [px]. Where blur merges a grid square with a far tag's corner, AprilTag's quad takes in part of the
// square and that corner moves out along the diagonal by 0.3-5 px; the steps (15-85 % of each edge) never see a
// square. On the `aprilgrid` orbit render this keeps 97 % of the detections and takes the corners over 1 px off
// truth from 1.5 % to 0.05 %; 0.6 would drop 6 % of the handheld render's good detections (the steps' own
// corners are only good to ~0.2 px).
constexpr double kGridCornerAgreementPx = 0.8;

}  // namespace

struct TagDetector::Impl {
  DetectorConfig cfg;
  // the families must outlive the detector that references them: declared first, destroyed last
  std::vector<TagFamily> families;
  DetectorPtr td;
  // undistorted pixels of the cameras seen so far (one per camera of a rig)
  std::vector<std::unique_ptr<UndistortedPixels>> undistorted;

  const UndistortedPixels* undistortedFor(const CameraModel* cam) {
    if (!cam || cam->model == DistortionModel::None) return nullptr;
    for (const auto& u : undistorted) {
      const CameraModel& c = u->camera();
      if (c.model == cam->model && c.width == cam->width && c.height == cam->height && c.fx == cam->fx &&
          c.fy == cam->fy && c.cx == cam->cx && c.cy == cam->cy && c.coeffs == cam->coeffs)
        return u.get();
    }
    undistorted.push_back(std::make_unique<UndistortedPixels>(*cam));
    return undistorted.back().get();
  }

  static std::vector<TagFamily> makeFamilies(const DetectorConfig& c) {
    validateDetectorConfig(c);
    std::vector<TagFamily> f;
    for (const auto& name : detectorFamilies(c)) f.emplace_back(name);
    return f;
  }

  explicit Impl(const DetectorConfig& c) : cfg(c), families(makeFamilies(c)) {
    td.reset(apriltag_detector_create());
    if (!td) throw RuntimeFailure("apriltag_detector_create failed");
    // bits_corrected sets the size of the decode table; never correct more than the filter keeps
    for (const TagFamily& f : families) apriltag_detector_add_family_bits(td.get(), f.raw(), cfg.max_hamming);
    td->quad_decimate = static_cast<float>(cfg.quad_decimate);
    td->quad_sigma = static_cast<float>(cfg.quad_sigma);
    td->refine_edges = cfg.refine_edges;
    td->nthreads = cfg.threads;
  }

  ~Impl() {
    // detach the family before the detector goes, so destruction order cannot matter
    if (td) apriltag_detector_clear_families(td.get());
  }

  // one AprilTag pass at quad_decimate `decimate`: detections that pass the hamming and margin limits, in tagvio's
  // pixel convention
  std::vector<TagDetection> pass(const cv::Mat& gray, double decimate) const {
    td->quad_decimate = static_cast<float>(decimate);
    // wrap the cv::Mat without copying (AprilTag reads buf with the given stride and never writes)
    image_u8_t im{gray.cols, gray.rows, static_cast<int32_t>(gray.step[0]), const_cast<uint8_t*>(gray.ptr<uint8_t>(0))};
    DetectionsPtr dets(apriltag_detector_detect(td.get(), &im));
    if (!dets) throw RuntimeFailure("apriltag_detector_detect returned null");
    std::vector<TagDetection> out;
    out.reserve(static_cast<size_t>(zarray_size(dets.get())));
    for (int i = 0; i < zarray_size(dets.get()); ++i) {
      apriltag_detection_t* d = nullptr;
      zarray_get(dets.get(), i, &d);
      if (d->hamming > cfg.max_hamming) continue;
      if (d->decision_margin < cfg.min_decision_margin) continue;
      TagDetection t;
      t.id = d->id;
      for (size_t k = 1; k < families.size(); ++k)
        if (d->family == families[k].raw()) t.id += static_cast<int>(k) * kFamilyIdStride;
      t.hamming = d->hamming;
      t.decision_margin = d->decision_margin;
      // AprilTag puts pixel centres at +0.5; tagvio (OpenCV) at integers
      for (int k = 0; k < 4; ++k) t.corners_px[k] = Vec2(d->p[k][0] - 0.5, d->p[k][1] - 0.5);
      out.push_back(t);
    }
    return out;
  }
};

TagDetector::TagDetector(const DetectorConfig& cfg) : impl_(std::make_unique<Impl>(cfg)) {}
TagDetector::~TagDetector() = default;
TagDetector::TagDetector(TagDetector&&) noexcept = default;
TagDetector& TagDetector::operator=(TagDetector&&) noexcept = default;

const DetectorConfig& TagDetector::config() const { return impl_->cfg; }

std::vector<TagDetection> TagDetector::detect(const cv::Mat& gray, const CameraModel* camera) const {
  if (gray.empty()) throw InputError("TagDetector::detect: empty image");
  if (gray.type() != CV_8UC1)
    throw InputError("TagDetector::detect: expected an 8-bit single-channel image (CV_8UC1), got type " +
                     std::to_string(gray.type()) + " with " + std::to_string(gray.channels()) + " channel(s)");
  if (camera && (gray.cols != camera->width || gray.rows != camera->height))
    throw InputError("TagDetector::detect: image of " + std::to_string(gray.cols) + " x " + std::to_string(gray.rows) +
                     " px, but its camera calibration is " + std::to_string(camera->width) + " x " +
                     std::to_string(camera->height) + " px");
  const auto& fams = impl_->families;
  const bool grid = fams.front().name() == "aprilgrid" && impl_->cfg.grid_spacing > 0.0;
  // the re-fits' table, made only when a re-fit runs
  const UndistortedPixels* und = impl_->cfg.subpixel_edges || grid ? impl_->undistortedFor(camera) : nullptr;
  const DetectorConfig& cfg = impl_->cfg;
  // a detection's family from its id (kFamilyIdStride), and the cells across its border
  auto familyOf = [&](const TagDetection& t) -> const TagFamily& {
    return fams[fams.size() > 1 ? std::min(fams.size() - 1, static_cast<size_t>(t.id / kFamilyIdStride)) : 0];
  };
  auto borderOf = [&](const TagDetection& t) { return familyOf(t).widthAtBorder(); };
  const int border = fams.front().widthAtBorder();

  std::vector<TagDetection> out = impl_->pass(gray, cfg.quad_decimate);
  if (cfg.subpixel_edges)
    for (auto& t : out) refineTagCorners(gray, t.corners_px, borderOf(t), 1.5, und);

  // AprilGrid: erase what was found and look again; a tag found on the painted image takes its corners from its
  // edges in the original (the paint touches its corners, not the middle of its edges): the blurred-step fit, or
  // where that fails the edge steps (checked below like every other)
  // whether a found tag has a neighbour place with no tag found and a dark border ring there
  auto neighbourMissing = [&]() {
    std::vector<Vec2> centres;
    for (const auto& t : out)
      centres.push_back(0.25 * (t.corners_px[0] + t.corners_px[1] + t.corners_px[2] + t.corners_px[3]));
    return std::any_of(out.begin(), out.end(), [&](const TagDetection& t) {
      return missingNeighbour(gray, t.corners_px, cfg.grid_spacing, centres);
    });
  };
  if (grid && !out.empty()) {
    std::set<int> found;
    for (const auto& t : out) found.insert(t.id);
    cv::Mat work = gray.clone();
    std::vector<TagDetection> fresh = out;
    for (int p = 1; p < kMaxGridPasses && !fresh.empty(); ++p) {
      if (!neighbourMissing()) break;
      for (const auto& t : fresh) eraseGridTag(work, gray, t.corners_px, cfg.grid_spacing);
      fresh.clear();
      for (auto& t : impl_->pass(work, cfg.quad_decimate)) {
        if (found.count(t.id)) continue;
        if (!refineTagCorners(gray, t.corners_px, border, 3.0, und)) {
          const EdgeCorners e = cornersFromEdges(gray, t.corners_px, border, und, fams.front().blackBorderCells());
          if (e.found) t.corners_px = e.corners;
        }
        found.insert(t.id);
        fresh.push_back(t);
      }
      out.insert(out.end(), fresh.begin(), fresh.end());
    }
  }

  // AprilGrid with a tag still missing beside a found one, or none found: look once more with the grid's squares
  // apart from the tags (junctionsApart), at twice the size and twice the decimation. The thinning moves a tag's
  // border inward, so such a tag takes its corners from its edges in the original, or is not kept.
  if (grid && (out.empty() || neighbourMissing())) {
    std::set<int> found;
    for (const auto& t : out) found.insert(t.id);
    for (auto& t : impl_->pass(junctionsApart(gray), 2.0 * cfg.quad_decimate)) {
      if (found.count(t.id)) continue;
      // pixel centres of the twice-sized image at 2 x + 0.5
      for (Vec2& c : t.corners_px) c = 0.5 * (c + Vec2(0.5, 0.5)) - Vec2(0.5, 0.5);
      if (!refineTagCorners(gray, t.corners_px, border, 3.0, und)) {
        const EdgeCorners e = cornersFromEdges(gray, t.corners_px, border, und, fams.front().blackBorderCells());
        if (!e.found) continue;
        t.corners_px = e.corners;
      }
      found.insert(t.id);
      out.push_back(t);
    }
  }

  // corner outlier check: a quad whose edges leave the border's edges in the image never leaves the detector
  if (cfg.max_edge_offset_px > 0.0)
    out.erase(std::remove_if(out.begin(), out.end(),
                             [&](const TagDetection& t) {
                               const TagFamily& fam = familyOf(t);
                               const auto bad = borderEdgeOutliers(gray, t.corners_px, fam.widthAtBorder(),
                                                                   cfg.max_edge_offset_px, fam.blackBorderCells());
                               if (bad && *bad >= 2) return true;
                               if (fam.name() != "aprilgrid") return false;
                               // a corner pulled a little into a grid square: the edges' lines meet elsewhere
                               const EdgeCorners e = cornersFromEdges(gray, t.corners_px, fam.widthAtBorder(), und,
                                                                      fam.blackBorderCells());
                               if (!e.found) return false;
                               for (size_t k = 0; k < 4; ++k)
                                 if ((e.corners[k] - t.corners_px[k]).norm() > kGridCornerAgreementPx) return true;
                               return false;
                             }),
              out.end());

  // sort by id; ties (repeated ids) by the corner position so the order is deterministic
  std::sort(out.begin(), out.end(), [](const TagDetection& a, const TagDetection& b) {
    return std::make_tuple(a.id, a.corners_px[0].x(), a.corners_px[0].y()) <
           std::make_tuple(b.id, b.corners_px[0].x(), b.corners_px[0].y());
  });
  return out;
}

void moveCornersOutward(TagDetection& d, double bias_px) {
  if (bias_px == 0.0) return;
  const Vec2 c = 0.25 * (d.corners_px[0] + d.corners_px[1] + d.corners_px[2] + d.corners_px[3]);
  for (auto& p : d.corners_px) {
    const double r = (p - c).norm();
    if (r > 0.0) p += (bias_px / r) * (p - c);
  }
}

}  // namespace tagvio
