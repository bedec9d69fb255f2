#include "tagvio/detector.hpp"

#include <algorithm>
#include <cmath>
#include <tuple>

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

}  // namespace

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
