#include "tagvio/frontend/detector.hpp"

#include <algorithm>
#include <cmath>
#include <tuple>
#include <vector>

#include <Eigen/Dense>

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

// One border edge fitted to the pixels themselves: I(x) = a + (b - a) Phi((n(th) . x - rho) / w), n the outward
// normal at angle th, a the dark (inside) and b the bright (outside) level, w the edge width (pixel footprint and
// blur). Pixels: centres within +-R of the current line and between 12 % and 88 % of the edge. The model is
// symmetric about the line, so sampling the edge at every phase of the pixel grid leaves rho unbiased (a per-row
// mid-level crossing is not: it carries a sawtooth of up to ~0.1 px with the phase, which a short edge does not
// average out). Gauss-Newton with a Levenberg damping, the window re-centred twice; false when the window holds too
// few pixels, the contrast is under 10 DN or a step is not finite.
constexpr double kMinEdgeWidth = 0.3;  // [px]

struct EdgeLine {
  double th = 0, rho = 0;  // n = (cos th, sin th), points x with n . x = rho
};

bool fitEdge(const cv::Mat& g, const Vec2& A, const Vec2& B, const Vec2& n0, double R, EdgeLine& line) {
  const Vec2 d = (B - A).normalized();
  const double L = (B - A).norm();
  double th = std::atan2(n0.y(), n0.x()), rho = n0.dot(A);
  double a = 0, b = 0, w = 0.8;  // start a little wider than a sharp edge
  std::vector<Vec2> xs;
  std::vector<double> Is;
  auto select = [&]() {
    xs.clear();
    Is.clear();
    const Vec2 n(std::cos(th), std::sin(th));
    const Vec2 lo = A + 0.12 * L * d, hi = A + 0.88 * L * d;
    const int u0 = static_cast<int>(std::floor(std::min(lo.x(), hi.x()) - R - 1)),
              u1 = static_cast<int>(std::ceil(std::max(lo.x(), hi.x()) + R + 1));
    const int v0 = static_cast<int>(std::floor(std::min(lo.y(), hi.y()) - R - 1)),
              v1 = static_cast<int>(std::ceil(std::max(lo.y(), hi.y()) + R + 1));
    for (int v = std::max(0, v0); v <= std::min(g.rows - 1, v1); ++v)
      for (int u = std::max(0, u0); u <= std::min(g.cols - 1, u1); ++u) {
        const Vec2 x(u, v);
        const double s = d.dot(x - A);
        if (s < 0.12 * L || s > 0.88 * L || std::abs(n.dot(x) - rho) > R) continue;
        xs.push_back(x);
        Is.push_back(g.at<uint8_t>(v, u));
      }
  };
  select();
  if (xs.size() < 20) return false;
  {  // levels from the two sides
    const Vec2 n(std::cos(th), std::sin(th));
    double sa = 0, sb = 0;
    int na = 0, nb = 0;
    for (size_t i = 0; i < xs.size(); ++i) {
      const double t = n.dot(xs[i]) - rho;
      if (t < -0.5 * R) sa += Is[i], ++na;
      if (t > 0.5 * R) sb += Is[i], ++nb;
    }
    if (na == 0 || nb == 0) return false;
    a = sa / na;
    b = sb / nb;
    if (b - a < 10.0) return false;
  }
  double lambda = 1e-3;
  auto cost = [&](double th_, double rho_, double a_, double b_, double w_) {
    const Vec2 n(std::cos(th_), std::sin(th_));
    double c = 0;
    for (size_t i = 0; i < xs.size(); ++i) {
      const double z = (n.dot(xs[i]) - rho_) / w_;
      const double r = a_ + (b_ - a_) * 0.5 * std::erfc(-z / std::sqrt(2.0)) - Is[i];
      c += r * r;
    }
    return c;
  };
  double c = cost(th, rho, a, b, w);
  for (int it = 0; it < 30; ++it) {
    if (it == 5 || it == 10) {  // re-centre the pixel window on the current line
      select();
      if (xs.size() < 20) return false;
      c = cost(th, rho, a, b, w);
    }
    const Vec2 n(std::cos(th), std::sin(th)), dn(-std::sin(th), std::cos(th));
    Eigen::Matrix<double, 5, 5> H = Eigen::Matrix<double, 5, 5>::Zero();
    Eigen::Matrix<double, 5, 1> gvec = Eigen::Matrix<double, 5, 1>::Zero();
    for (size_t i = 0; i < xs.size(); ++i) {
      const double z = (n.dot(xs[i]) - rho) / w;
      const double Phi = 0.5 * std::erfc(-z / std::sqrt(2.0)), phi = std::exp(-0.5 * z * z) / std::sqrt(2 * M_PI);
      const double r = a + (b - a) * Phi - Is[i];
      const double k = (b - a) * phi / w;
      Eigen::Matrix<double, 5, 1> J;
      J << k * dn.dot(xs[i]), -k, 1 - Phi, Phi, -k * z;
      H += J * J.transpose();
      gvec += J * r;
    }
    bool stepped = false;
    for (int tries = 0; tries < 8 && !stepped; ++tries) {
      Eigen::Matrix<double, 5, 5> Hd = H;
      Hd.diagonal() *= (1 + lambda);
      const Eigen::Matrix<double, 5, 1> dx = -Hd.ldlt().solve(gvec);
      if (!dx.allFinite()) return false;
      // the width stays >= 0.3 px (about a pixel footprint's): a narrower model is a step whose cost is flat in rho
      // between pixel centres, and a symmetric model a little too wide still leaves rho unbiased
      const double w2 = std::clamp(w + dx(4), kMinEdgeWidth, 0.5 * R);
      const double c2 = cost(th + dx(0), rho + dx(1), a + dx(2), b + dx(3), w2);
      if (c2 <= c) {
        th += dx(0), rho += dx(1), a += dx(2), b += dx(3), w = w2;
        const bool small = std::abs(dx(1)) < 1e-5 && std::abs(dx(0)) * L < 1e-5;
        c = c2;
        lambda = std::max(1e-7, lambda * 0.3);
        stepped = true;
        if (small && it >= 10) {
          line.th = th;
          line.rho = rho;
          return b - a >= 10.0;
        }
      } else {
        lambda *= 10;
      }
    }
    if (!stepped) break;  // no decrease possible: at the minimum
  }
  line.th = th;
  line.rho = rho;
  return b - a >= 10.0 && std::isfinite(th) && std::isfinite(rho);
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
    EdgeLine line;
    if (!fitEdge(gray, A, B, n, R, line)) return false;
    const Vec2 nf(std::cos(line.th), std::sin(line.th));
    const Vec2 m = line.rho * nf, dir(-nf.y(), nf.x());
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
