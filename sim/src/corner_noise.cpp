// Corner-noise calibration: detected corners of rendered frames against their analytic projections.
#include "tagvio/sim/corner_noise.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <tuple>
#include <variant>

#include "tagvio/errors.hpp"

namespace tagvio::sim {
namespace {

double median(std::vector<double> v) {
  const size_t n = v.size();
  std::nth_element(v.begin(), v.begin() + long(n / 2), v.end());
  const double hi = v[n / 2];
  if (n % 2 == 1) return hi;
  const double lo = *std::max_element(v.begin(), v.begin() + long(n / 2));
  return 0.5 * (lo + hi);
}

}  // namespace

double CornerNoiseStats::detectionRate() const {
  return frames > 0 ? double(frames_with_detection) / double(frames) : std::numeric_limits<double>::quiet_NaN();
}

CornerNoiseStats summariseCornerErrors(const std::vector<CornerErrorSample>& samples) {
  if (samples.empty()) throw ConfigError("corner noise: no matched corners (no tag detected where one projects)");
  CornerNoiseStats s;
  const double n = double(samples.size());
  s.corners = long(samples.size());
  for (int ax = 0; ax < 2; ++ax) {
    // plain moments
    double sum = 0, sum2 = 0;
    std::vector<double> v;
    v.reserve(samples.size());
    for (const auto& c : samples) {
      const double e = c.error_px[ax];
      sum += e;
      sum2 += e * e;
      v.push_back(e);
      s.max_abs_px = std::max(s.max_abs_px, std::abs(e));
    }
    const double mean = sum / n;
    s.bias_px[ax] = mean;
    s.rms_px[ax] = std::sqrt(sum2 / n);
    double ss = 0;
    for (double e : v) ss += (e - mean) * (e - mean);
    s.sigma_px[ax] = samples.size() > 1 ? std::sqrt(ss / (n - 1)) : 0.0;
    // robust: median and normal-consistent MAD
    const double med = median(v);
    for (double& e : v) e = std::abs(e - med);
    s.median_px[ax] = med;
    s.robust_sigma_px[ax] = 1.4826 * median(v);
  }
  s.filter_sigma_px = std::sqrt(0.5 * (s.rms_px.squaredNorm()));

  // lag-1 pairs: same sequence, tag and corner in frames k and k + 1
  std::map<std::tuple<int, int64_t, int, int>, Vec2> by_key;
  for (const auto& c : samples) by_key[{c.sequence, c.frame, c.tag_id, c.corner}] = c.error_px;
  std::vector<std::pair<Vec2, Vec2>> pairs;
  for (const auto& [k, e] : by_key) {
    auto it = by_key.find({std::get<0>(k), std::get<1>(k) + 1, std::get<2>(k), std::get<3>(k)});
    if (it != by_key.end()) pairs.emplace_back(e, it->second);
  }
  s.lag1_pairs = long(pairs.size());
  for (int ax = 0; ax < 2; ++ax) {
    if (pairs.size() < 2) {
      s.lag1_corr[ax] = std::numeric_limits<double>::quiet_NaN();
      continue;
    }
    double ma = 0, mb = 0;
    for (const auto& [a, b] : pairs) {
      ma += a[ax];
      mb += b[ax];
    }
    ma /= double(pairs.size());
    mb /= double(pairs.size());
    double sab = 0, saa = 0, sbb = 0;
    for (const auto& [a, b] : pairs) {
      sab += (a[ax] - ma) * (b[ax] - mb);
      saa += (a[ax] - ma) * (a[ax] - ma);
      sbb += (b[ax] - mb) * (b[ax] - mb);
    }
    s.lag1_corr[ax] = saa > 0 && sbb > 0 ? sab / std::sqrt(saa * sbb) : std::numeric_limits<double>::quiet_NaN();
  }
  return s;
}

int matchCorners(int sequence, int64_t frame, const std::vector<TagDetection>& detected,
                 const std::vector<TagDetection>& projected, std::vector<CornerErrorSample>& out, long* unmatched) {
  int matched = 0;
  for (const auto& d : detected) {
    const auto it = std::find_if(projected.begin(), projected.end(), [&](const TagDetection& p) { return p.id == d.id; });
    if (it == projected.end()) {
      if (unmatched) ++*unmatched;
      continue;
    }
    ++matched;
    for (int c = 0; c < 4; ++c) {
      CornerErrorSample e;
      e.sequence = sequence;
      e.frame = frame;
      e.tag_id = d.id;
      e.corner = c;
      e.error_px = d.corners_px[size_t(c)] - it->corners_px[size_t(c)];
      out.push_back(e);
    }
  }
  return matched;
}

CornerNoiseRun collectCornerErrors(Simulator& sim, int sequence, const CornerNoiseOptions& opts,
                                   const std::function<void(long)>& progress) {
  if (!sim.config().render_images)
    throw ConfigError("corner noise calibration needs rendered images (measurement-level simulator given)");
  CornerNoiseRun run;
  TagDetector detector(opts.detector);
  while (auto ev = sim.next()) {
    const auto* f = std::get_if<SimFrame>(&*ev);
    if (!f || f->dropped || f->image.empty()) continue;
    // detect on the stressed image, project the truth at mid-exposure
    const std::vector<TagDetection> det = detector.detect(f->image);
    const std::vector<TagDetection> proj = sim.projectTags(f->T_world_imu);
    ++run.counts.frames;
    if (!det.empty()) ++run.counts.frames_with_detection;
    run.counts.projected_tags += long(proj.size());
    run.counts.matched_tags += matchCorners(sequence, f->index, det, proj, run.samples, &run.counts.unmatched_detections);
    if (progress) progress(run.counts.frames);
    if (opts.max_frames > 0 && run.counts.frames >= opts.max_frames) break;
  }
  return run;
}

CornerNoiseStats combineCornerRuns(const std::vector<CornerNoiseRun>& runs) {
  std::vector<CornerErrorSample> all;
  for (const auto& r : runs) all.insert(all.end(), r.samples.begin(), r.samples.end());
  CornerNoiseStats s = summariseCornerErrors(all);
  for (const auto& r : runs) {
    s.frames += r.counts.frames;
    s.frames_with_detection += r.counts.frames_with_detection;
    s.projected_tags += r.counts.projected_tags;
    s.matched_tags += r.counts.matched_tags;
    s.unmatched_detections += r.counts.unmatched_detections;
  }
  return s;
}

}  // namespace tagvio::sim
