// Corner-noise calibration: detected corners of rendered frames against their analytic projections.
#include "tagvio/eval/corner_noise.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <tuple>
#include <variant>

#include "tagvio/core/errors.hpp"

namespace tagvio::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double median(std::vector<double> v) {
  const size_t n = v.size();
  std::nth_element(v.begin(), v.begin() + long(n / 2), v.end());
  const double hi = v[n / 2];
  if (n % 2 == 1) return hi;
  const double lo = *std::max_element(v.begin(), v.begin() + long(n / 2));
  return 0.5 * (lo + hi);
}

std::string jsonNum(double v) {
  if (!std::isfinite(v)) return "null";
  char b[64];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}

}  // namespace

double CornerNoiseStats::detectionRate() const {
  return frames > 0 ? double(frames_with_detection) / double(frames) : kNaN;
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

  // mean error per corner index
  {
    std::array<Vec2, 4> sum{{Vec2::Zero(), Vec2::Zero(), Vec2::Zero(), Vec2::Zero()}};
    std::array<long, 4> cnt{{0, 0, 0, 0}};
    for (const auto& c : samples)
      if (c.corner >= 0 && c.corner < 4) {
        sum[size_t(c.corner)] += c.error_px;
        ++cnt[size_t(c.corner)];
      }
    for (size_t c = 0; c < 4; ++c) s.corner_bias_px[c] = cnt[c] > 0 ? Vec2(sum[c] / double(cnt[c])) : Vec2::Zero();
  }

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
      s.lag1_corr[ax] = kNaN;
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
    s.lag1_corr[ax] = saa > 0 && sbb > 0 ? sab / std::sqrt(saa * sbb) : kNaN;
  }

  // integrated autocorrelation time: correlation at frame lag k of the same (sequence, tag, corner), about the mean
  for (int ax = 0; ax < 2; ++ax) {
    const double var = s.sigma_px[ax] * s.sigma_px[ax];
    double tau = 1.0;
    for (int64_t lag = 1; lag <= 60 && var > 0; ++lag) {
      double sab = 0;
      long np = 0;
      for (const auto& [k, e] : by_key) {
        auto it = by_key.find({std::get<0>(k), std::get<1>(k) + lag, std::get<2>(k), std::get<3>(k)});
        if (it == by_key.end()) continue;
        sab += (e[ax] - s.bias_px[ax]) * (it->second[ax] - s.bias_px[ax]);
        ++np;
      }
      if (np < 30) break;
      const double rho = sab / double(np) / var;
      if (!(rho > 0)) break;
      tau += 2.0 * rho;
    }
    s.autocorr_time[ax] = tau;
  }
  s.correlated_sigma_px =
      std::sqrt(0.5 * (s.bias_px.squaredNorm() + s.sigma_px.cwiseProduct(s.sigma_px).dot(s.autocorr_time)));

  // radial component
  double rs = 0, rs2 = 0;
  for (const auto& c : samples) {
    const double r = c.error_px.dot(c.radial);
    rs += r;
    rs2 += r * r;
  }
  s.radial_bias_px = rs / n;
  s.radial_sigma_px =
      samples.size() > 1 ? std::sqrt(std::max(0.0, (rs2 - n * s.radial_bias_px * s.radial_bias_px) / (n - 1))) : 0.0;

  // seed-dependent part: the same (frame, tag, corner) in different sequences (first two sequences it appears in)
  std::map<std::tuple<int64_t, int, int>, std::vector<Vec2>> by_corner;
  for (const auto& [k, e] : by_key) by_corner[{std::get<1>(k), std::get<2>(k), std::get<3>(k)}].push_back(e);
  Vec2 d1 = Vec2::Zero(), d2 = Vec2::Zero();
  for (const auto& [k, es] : by_corner)
    if (es.size() >= 2) {
      const Vec2 d = es[0] - es[1];
      d1 += d;
      d2 += d.cwiseProduct(d);
      ++s.seed_pairs;
    }
  if (s.seed_pairs >= 2) {
    const double m = double(s.seed_pairs);
    for (int ax = 0; ax < 2; ++ax) {
      const double var = (d2[ax] - d1[ax] * d1[ax] / m) / (m - 1);
      s.random_sigma_px[ax] = std::sqrt(std::max(0.0, var / 2));
      s.shared_rms_px[ax] = std::sqrt(std::max(0.0, s.rms_px[ax] * s.rms_px[ax] - var / 2));
    }
  }

  // corner-to-corner correlation within (sequence, frame, tag): covariance of corner pairs over the variance of
  // single corners (both about the overall mean)
  std::map<std::tuple<int, int64_t, int>, std::vector<Vec2>> by_tag;
  for (const auto& c : samples) by_tag[{c.sequence, c.frame, c.tag_id}].push_back(c.error_px);
  for (int ax = 0; ax < 2; ++ax) {
    double sab = 0, saa = 0;
    long np = 0;
    for (const auto& [k, es] : by_tag)
      for (size_t i = 0; i < es.size(); ++i)
        for (size_t j = i + 1; j < es.size(); ++j) {
          sab += (es[i][ax] - s.bias_px[ax]) * (es[j][ax] - s.bias_px[ax]);
          ++np;
        }
    for (const auto& c : samples) saa += (c.error_px[ax] - s.bias_px[ax]) * (c.error_px[ax] - s.bias_px[ax]);
    s.within_tag_corr[ax] = np > 0 && saa > 0 ? (sab / double(np)) / (saa / n) : kNaN;
  }
  return s;
}

int matchCorners(int sequence, int64_t frame, const std::vector<TagDetection>& detected,
                 const std::vector<TagDetection>& projected, std::vector<CornerErrorSample>& out, long* unmatched) {
  int matched = 0;
  for (const auto& d : detected) {
    const auto it =
        std::find_if(projected.begin(), projected.end(), [&](const TagDetection& p) { return p.id == d.id; });
    if (it == projected.end()) {
      if (unmatched) ++*unmatched;
      continue;
    }
    ++matched;
    Vec2 centre = Vec2::Zero();
    for (const Vec2& c : it->corners_px) centre += 0.25 * c;
    for (int c = 0; c < 4; ++c) {
      CornerErrorSample e;
      e.sequence = sequence;
      e.frame = frame;
      e.tag_id = d.id;
      e.corner = c;
      e.error_px = d.corners_px[size_t(c)] - it->corners_px[size_t(c)];
      e.projected_px = it->corners_px[size_t(c)];
      const Vec2 r = it->corners_px[size_t(c)] - centre;
      if (r.norm() > 0) e.radial = r.normalized();
      out.push_back(e);
    }
  }
  return matched;
}

CornerNoiseRun collectCornerErrors(sim::Simulator& sim, int sequence, const CornerNoiseOptions& opts,
                                   const std::function<void(long)>& progress) {
  if (!sim.config().render_images)
    throw ConfigError("corner noise calibration needs rendered images (measurement-level simulator given)");
  CornerNoiseRun run;
  TagDetector detector(opts.detector);
  while (auto ev = sim.next()) {
    const auto* f = std::get_if<sim::SimFrame>(&*ev);
    if (!f || f->dropped || f->image.empty()) continue;
    // detect on the stressed image, project the truth at mid-exposure
    const std::vector<TagDetection> det = detector.detect(f->image);
    const std::vector<TagDetection> proj = sim.projectTags(f->T_world_imu);
    ++run.counts.frames;
    if (!det.empty()) ++run.counts.frames_with_detection;
    run.counts.projected_tags += long(proj.size());
    run.counts.matched_tags +=
        matchCorners(sequence, f->index, det, proj, run.samples, &run.counts.unmatched_detections);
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

void removeCornerBias(std::vector<CornerNoiseRun>& runs, const std::array<Vec2, 4>& bias) {
  for (auto& r : runs)
    for (auto& c : r.samples)
      if (c.corner >= 0 && c.corner < 4) c.error_px -= bias[size_t(c.corner)];
}

std::string cornerNoiseJson(const CornerNoiseStats& s) {
  auto v2 = [](const Vec2& v) { return "[" + jsonNum(v.x()) + ", " + jsonNum(v.y()) + "]"; };
  std::ostringstream js;
  js << "{\"frames\": " << s.frames << ", \"frames_with_detection\": " << s.frames_with_detection
     << ", \"detection_rate\": " << jsonNum(s.detectionRate()) << ", \"projected_tags\": " << s.projected_tags
     << ", \"matched_tags\": " << s.matched_tags << ", \"unmatched_detections\": " << s.unmatched_detections
     << ", \"corners\": " << s.corners << ", \"bias_px\": " << v2(s.bias_px) << ", \"sigma_px\": " << v2(s.sigma_px)
     << ", \"rms_px\": " << v2(s.rms_px) << ", \"median_px\": " << v2(s.median_px)
     << ", \"robust_sigma_px\": " << v2(s.robust_sigma_px) << ", \"max_abs_px\": " << jsonNum(s.max_abs_px)
     << ", \"lag1_corr\": " << v2(s.lag1_corr) << ", \"lag1_pairs\": " << s.lag1_pairs
     << ", \"within_tag_corr\": " << v2(s.within_tag_corr) << ", \"radial_bias_px\": " << jsonNum(s.radial_bias_px)
     << ", \"radial_sigma_px\": " << jsonNum(s.radial_sigma_px) << ", \"corner_bias_px\": [";
  for (size_t c = 0; c < 4; ++c) js << (c ? ", " : "") << v2(s.corner_bias_px[c]);
  js << "], \"random_sigma_px\": " << v2(s.random_sigma_px) << ", \"shared_rms_px\": " << v2(s.shared_rms_px)
     << ", \"seed_pairs\": " << s.seed_pairs << ", \"filter_sigma_px\": " << jsonNum(s.filter_sigma_px)
     << ", \"autocorr_time\": " << v2(s.autocorr_time)
     << ", \"correlated_sigma_px\": " << jsonNum(s.correlated_sigma_px) << "}";
  return js.str();
}

std::string formatCornerNoise(const CornerNoiseStats& s) {
  char b[1024];
  std::string out;
  std::snprintf(b, sizeof b,
                "corner noise (detected - projected ground truth), %ld frames, %ld with a detection (%.1f %%), "
                "%ld of %ld projected tags detected, %ld other detections, %ld corners\n"
                "  axis    bias     sigma    rms      median   robust(MAD) lag-1 corr\n"
                "  u     %+8.4f %8.4f %8.4f %+8.4f %8.4f    %+6.3f\n"
                "  v     %+8.4f %8.4f %8.4f %+8.4f %8.4f    %+6.3f   (%ld pairs)\n"
                "  corner-to-corner correlation within a tag: u %+.3f, v %+.3f; radial error (outward +) mean %+.4f, "
                "sigma %.4f px\n"
                "  max |error| %.3f px; filter sigma_px = sqrt((rms_u^2 + rms_v^2)/2) = %.4f px\n",
                s.frames, s.frames_with_detection, 100 * s.detectionRate(), s.matched_tags, s.projected_tags,
                s.unmatched_detections, s.corners, s.bias_px.x(), s.sigma_px.x(), s.rms_px.x(), s.median_px.x(),
                s.robust_sigma_px.x(), s.lag1_corr.x(), s.bias_px.y(), s.sigma_px.y(), s.rms_px.y(), s.median_px.y(),
                s.robust_sigma_px.y(), s.lag1_corr.y(), s.lag1_pairs, s.within_tag_corr.x(), s.within_tag_corr.y(),
                s.radial_bias_px, s.radial_sigma_px, s.max_abs_px, s.filter_sigma_px);
  out += b;
  std::snprintf(b, sizeof b,
                "  autocorrelation time (frames) u %.2f v %.2f; white-equivalent sigma for a filter using every frame "
                "sqrt(bias^2 + sigma^2 tau) = %.4f px\n"
                "  mean error per corner index (u, v) [px]: 0 (%+.4f, %+.4f) 1 (%+.4f, %+.4f) 2 (%+.4f, %+.4f) "
                "3 (%+.4f, %+.4f)\n",
                s.autocorr_time.x(), s.autocorr_time.y(), s.correlated_sigma_px, s.corner_bias_px[0].x(),
                s.corner_bias_px[0].y(), s.corner_bias_px[1].x(), s.corner_bias_px[1].y(), s.corner_bias_px[2].x(),
                s.corner_bias_px[2].y(), s.corner_bias_px[3].x(), s.corner_bias_px[3].y());
  out += b;
  if (s.seed_pairs >= 2) {
    std::snprintf(b, sizeof b,
                  "  across seeds (%ld corner pairs): seed-dependent sigma u %.4f v %.4f px, shared by every seed "
                  "(rms) u %.4f v %.4f px\n",
                  s.seed_pairs, s.random_sigma_px.x(), s.random_sigma_px.y(), s.shared_rms_px.x(), s.shared_rms_px.y());
    out += b;
  } else {
    out += "  one image realisation only (noise-free images of one motion segment are identical for every seed): "
           "without --vary-offset every Monte Carlo run sees these same corner errors\n";
  }
  return out;
}

void writeCornerErrorsCsv(const std::vector<CornerNoiseRun>& runs, const std::string& path) {
  std::ofstream f(path);
  if (!f) throw InputError(path, 0, "cannot open for writing");
  f << "#sequence,frame,tag_id,corner,error_u_px,error_v_px,radial_u,radial_v,u_px,v_px\n";
  char b[200];
  for (const auto& r : runs)
    for (const auto& c : r.samples) {
      std::snprintf(b, sizeof b, "%d,%ld,%d,%d,%.6f,%.6f,%.5f,%.5f,%.3f,%.3f\n", c.sequence, static_cast<long>(c.frame),
                    c.tag_id, c.corner, c.error_px.x(), c.error_px.y(), c.radial.x(), c.radial.y(), c.projected_px.x(),
                    c.projected_px.y());
      f << b;
    }
}

}  // namespace tagvio::eval
