#include "tagvio/detector.hpp"

#include <algorithm>
#include <cmath>
#include <tuple>
#include <vector>

#include <Eigen/Eigenvalues>

extern "C" {
#include <apriltag/apriltag.h>
#include <apriltag/common/image_types.h>
#include <apriltag/common/zarray.h>
}

#include "tagvio/errors.hpp"
#include "tagvio/tag_family.hpp"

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

void validate(const DetectorConfig& cfg) {
  if (!(cfg.quad_decimate >= 1.0) || !std::isfinite(cfg.quad_decimate))
    throw ConfigError("detector quad_decimate must be >= 1 (got " + std::to_string(cfg.quad_decimate) + ")");
  if (!(cfg.quad_sigma >= 0.0) || !std::isfinite(cfg.quad_sigma))
    throw ConfigError("detector quad_sigma must be >= 0 (got " + std::to_string(cfg.quad_sigma) + ")");
  if (cfg.threads < 1) throw ConfigError("detector threads must be >= 1 (got " + std::to_string(cfg.threads) + ")");
  if (cfg.max_hamming < 0 || cfg.max_hamming > 3)
    throw ConfigError("detector max_hamming must be in 0..3 (got " + std::to_string(cfg.max_hamming) + ")");
  if (!std::isfinite(cfg.min_decision_margin)) throw ConfigError("detector min_decision_margin must be finite");
}

// bilinear intensity at (x, y), pixel centres at integers; false outside the image
bool sampleBilinear(const cv::Mat& g, double x, double y, double& v) {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= g.cols || y0 + 1 >= g.rows) return false;
  const double fx = x - x0, fy = y - y0;
  const uint8_t* r0 = g.ptr<uint8_t>(y0) + x0;
  const uint8_t* r1 = g.ptr<uint8_t>(y0 + 1) + x0;
  v = (1 - fy) * ((1 - fx) * r0[0] + fx * r0[1]) + fy * ((1 - fx) * r1[0] + fx * r1[1]);
  return true;
}

// signed offset along n (outward) of the dark-to-bright mid-level crossing of the profile centred at p; false when
// the profile leaves the image, has too little contrast or no crossing
bool edgeCrossing(const cv::Mat& g, const Vec2& p, const Vec2& n, double R, double& t_edge) {
  constexpr double kStep = 0.25;
  const int K = static_cast<int>(std::ceil(R / kStep));
  std::vector<double> I(static_cast<size_t>(2 * K + 1));
  for (int i = -K; i <= K; ++i) {
    const Vec2 q = p + (i * kStep) * n;
    if (!sampleBilinear(g, q.x(), q.y(), I[static_cast<size_t>(i + K)])) return false;
  }
  // plateaus: the outer 40 % of each side
  const int np = std::max(1, static_cast<int>(std::lround(0.4 * K)));
  double dark = 0, bright = 0;
  for (int i = 0; i < np; ++i) {
    dark += I[static_cast<size_t>(i)];
    bright += I[static_cast<size_t>(2 * K - i)];
  }
  dark /= np;
  bright /= np;
  if (bright - dark < 10.0) return false;
  const double mid = 0.5 * (dark + bright);
  // the crossing nearest the centre
  double best = 1e9;
  for (int i = 0; i < 2 * K; ++i) {
    const double a = I[static_cast<size_t>(i)] - mid, b = I[static_cast<size_t>(i + 1)] - mid;
    if (a < 0 && b >= 0) {
      const double t = (i - K + a / (a - b)) * kStep;
      if (std::abs(t) < std::abs(best)) best = t;
    }
  }
  if (std::abs(best) > R) return false;
  t_edge = best;
  return true;
}

}  // namespace

bool refineTagCorners(const cv::Mat& gray, std::array<Vec2, 4>& corners, int border_cells, double max_shift_px) {
  if (gray.empty() || gray.type() != CV_8UC1 || border_cells < 1) return false;
  const Vec2 centre = 0.25 * (corners[0] + corners[1] + corners[2] + corners[3]);
  // one line per edge k (corner k to corner k+1): point and unit direction
  std::array<Vec2, 4> lp, ld;
  for (int k = 0; k < 4; ++k) {
    const Vec2 A = corners[static_cast<size_t>(k)], B = corners[static_cast<size_t>((k + 1) % 4)];
    const double L = (B - A).norm();
    if (!(L > 8.0)) return false;
    const Vec2 d = (B - A) / L;
    Vec2 n(-d.y(), d.x());
    if (n.dot(0.5 * (A + B) - centre) < 0) n = -n;  // outward: inside is the black border, outside the white margin
    const double cell = L / border_cells;
    const double R = std::clamp(0.45 * cell, 1.5, 6.0);
    std::vector<Vec2> pts;
    for (double s = 0.12 * L; s <= 0.88 * L; s += 1.0) {
      const Vec2 p = A + s * d;
      double t1 = 0, t2 = 0;
      if (!edgeCrossing(gray, p, n, R, t1)) continue;
      if (!edgeCrossing(gray, p + t1 * n, n, R, t2)) continue;  // re-centred: symmetric plateau windows
      pts.push_back(p + (t1 + t2) * n);
    }
    if (pts.size() < 6) return false;
    // total least squares line, refitted once without the points farther than 3 robust sigmas (and 0.05 px)
    auto fit = [](const std::vector<Vec2>& q, Vec2& m, Vec2& dir) {
      m = Vec2::Zero();
      for (const auto& x : q) m += x;
      m /= static_cast<double>(q.size());
      Eigen::Matrix2d S = Eigen::Matrix2d::Zero();
      for (const auto& x : q) S += (x - m) * (x - m).transpose();
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(S);
      dir = es.eigenvectors().col(1);
    };
    Vec2 m, dir;
    fit(pts, m, dir);
    std::vector<double> res(pts.size());
    const Vec2 nrm(-dir.y(), dir.x());
    for (size_t i = 0; i < pts.size(); ++i) res[i] = std::abs(nrm.dot(pts[i] - m));
    std::vector<double> sorted = res;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 2), sorted.end());
    const double cut = std::max(0.05, 3.0 * 1.4826 * sorted[sorted.size() / 2]);
    std::vector<Vec2> kept;
    for (size_t i = 0; i < pts.size(); ++i)
      if (res[i] <= cut) kept.push_back(pts[i]);
    if (kept.size() < 6) return false;
    if (kept.size() < pts.size()) fit(kept, m, dir);
    lp[static_cast<size_t>(k)] = m;
    ld[static_cast<size_t>(k)] = dir;
  }
  std::array<Vec2, 4> out;
  for (int k = 0; k < 4; ++k) {
    // corner k joins edge k-1 and edge k: p1 + a d1 = p2 + b d2
    const size_t i = static_cast<size_t>((k + 3) % 4), j = static_cast<size_t>(k);
    Eigen::Matrix2d M;
    M.col(0) = ld[i];
    M.col(1) = -ld[j];
    const double det = M.determinant();
    if (std::abs(det) < 1e-3) return false;
    const Vec2 ab = M.inverse() * (lp[j] - lp[i]);
    out[static_cast<size_t>(k)] = lp[i] + ab.x() * ld[i];
    if (!((out[static_cast<size_t>(k)] - corners[static_cast<size_t>(k)]).norm() <= max_shift_px)) return false;
  }
  corners = out;
  return true;
}

struct TagDetector::Impl {
  DetectorConfig cfg;
  // the family must outlive the detector that references it: declared first, destroyed last
  TagFamily family;
  DetectorPtr td;

  explicit Impl(const DetectorConfig& c) : cfg(c), family(c.family) {
    validate(cfg);
    td.reset(apriltag_detector_create());
    if (!td) throw RuntimeFailure("apriltag_detector_create failed");
    // bits_corrected sets the size of the decode table; never correct more than the filter keeps
    apriltag_detector_add_family_bits(td.get(), family.raw(), cfg.max_hamming);
    td->quad_decimate = static_cast<float>(cfg.quad_decimate);
    td->quad_sigma = static_cast<float>(cfg.quad_sigma);
    td->refine_edges = cfg.refine_edges;
    td->nthreads = cfg.threads;
  }

  ~Impl() {
    // detach the family before the detector goes, so destruction order cannot matter
    if (td) apriltag_detector_clear_families(td.get());
  }
};

TagDetector::TagDetector(const DetectorConfig& cfg) : impl_(std::make_unique<Impl>(cfg)) {}
TagDetector::~TagDetector() = default;
TagDetector::TagDetector(TagDetector&&) noexcept = default;
TagDetector& TagDetector::operator=(TagDetector&&) noexcept = default;

const DetectorConfig& TagDetector::config() const { return impl_->cfg; }

std::vector<TagDetection> TagDetector::detect(const cv::Mat& gray) const {
  if (gray.empty()) throw InputError("TagDetector::detect: empty image");
  if (gray.type() != CV_8UC1)
    throw InputError("TagDetector::detect: expected an 8-bit single-channel image (CV_8UC1), got type " +
                     std::to_string(gray.type()) + " with " + std::to_string(gray.channels()) + " channel(s)");

  // wrap the cv::Mat without copying (AprilTag reads buf with the given stride and never writes)
  image_u8_t im{gray.cols, gray.rows, static_cast<int32_t>(gray.step[0]), const_cast<uint8_t*>(gray.ptr<uint8_t>(0))};
  DetectionsPtr dets(apriltag_detector_detect(impl_->td.get(), &im));
  if (!dets) throw RuntimeFailure("apriltag_detector_detect returned null");

  // filter, convert the +0.5 px pixel-centre convention to OpenCV's (centres at integers)
  std::vector<TagDetection> out;
  out.reserve(static_cast<size_t>(zarray_size(dets.get())));
  for (int i = 0; i < zarray_size(dets.get()); ++i) {
    apriltag_detection_t* d = nullptr;
    zarray_get(dets.get(), i, &d);
    if (d->hamming > impl_->cfg.max_hamming) continue;
    if (d->decision_margin < impl_->cfg.min_decision_margin) continue;
    TagDetection t;
    t.id = d->id;
    t.hamming = d->hamming;
    t.decision_margin = d->decision_margin;
    for (int k = 0; k < 4; ++k) t.corners_px[k] = Vec2(d->p[k][0] - 0.5, d->p[k][1] - 0.5);
    if (impl_->cfg.subpixel_edges) refineTagCorners(gray, t.corners_px, d->family->width_at_border);
    out.push_back(t);
  }

  // sort by id; ties (repeated ids) by the corner position so the order is deterministic
  std::sort(out.begin(), out.end(), [](const TagDetection& a, const TagDetection& b) {
    return std::make_tuple(a.id, a.corners_px[0].x(), a.corners_px[0].y()) <
           std::make_tuple(b.id, b.corners_px[0].x(), b.corners_px[0].y());
  });
  return out;
}

}  // namespace tagvio
