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
#include "tagvio/core/out_file.hpp"
#include "tagvio/frontend/corner_prediction.hpp"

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

// Gauss-Markov A phi^k matched to an autocovariance c_1, c_2, ...: the lag-1 value A phi = c_1 and the sum over the
// lags up to the first c_k <= 0, A phi / (1 - phi) = sum (phi within [0.1, 0.99], A <= var). {0, 0} if c_1 <= 0.
std::pair<double, double> fitGaussMarkov(double var, const std::vector<double>& c) {
  if (c.empty() || !(c[0] > 0)) return {0.0, 0.0};
  double sum = 0;
  for (double x : c) {
    if (!(x > 0)) break;
    sum += x;
  }
  const double phi = std::clamp(1.0 - c[0] / sum, 0.1, 0.99);
  return {std::min(c[0] / phi, var), phi};
}

double framesOf(double phi) { return phi > 0 ? -1.0 / std::log(phi) : 0.0; }

// one tag view's error in its mode basis
struct ViewModes {
  Vec3 ss = Vec3::Zero();   // shift u, shift v, scale
  Vec3 rot = Vec3::Zero();  // the three rotation modes
  Eigen::Matrix<double, 8, 1> rest = Eigen::Matrix<double, 8, 1>::Zero();  // non-rigid
};
using ViewKey = std::tuple<int, int64_t, int>;  // sequence, frame, tag

std::map<ViewKey, ViewModes> viewModes(const std::vector<CornerErrorSample>& samples, const Vec2& bias) {
  std::map<ViewKey, std::array<const CornerErrorSample*, 4>> quads;
  for (const auto& c : samples)
    if (c.corner >= 0 && c.corner < 4)
      quads.try_emplace({c.sequence, c.frame, c.tag_id}, std::array<const CornerErrorSample*, 4>{})
          .first->second[size_t(c.corner)] = &c;
  std::map<ViewKey, ViewModes> out;
  for (const auto& [k, q] : quads) {
    if (std::any_of(q.begin(), q.end(), [](const CornerErrorSample* c) { return c == nullptr; })) continue;
    Eigen::Matrix<double, 8, 1> e;
    Eigen::Matrix<double, 8, 6> Q;
    for (int i = 0; i < 4; ++i) {
      e.segment<2>(2 * i) = q[size_t(i)]->error_px - bias;
      Q.middleRows<2>(2 * i) = q[size_t(i)]->mode_rows;
    }
    if (Q.isZero()) continue;
    const Eigen::Matrix<double, 6, 1> a = Q.transpose() * e;
    out[k] = ViewModes{a.head<3>(), a.tail<3>(), e - Q * a};
  }
  return out;
}

CornerModeFit fitModes(const std::vector<CornerErrorSample>& samples, const Vec2& bias) {
  CornerModeFit f;
  const std::map<ViewKey, ViewModes> modes = viewModes(samples, bias);
  f.views = long(modes.size());
  if (modes.empty()) return f;
  // mean of prod(a view, the same tag's view `lag` frames later) over the pairs, and their count
  auto sameTag = [&](int64_t lag, long* np, const auto& prod) {
    double sab = 0;
    *np = 0;
    for (const auto& [k, m] : modes) {
      auto it = modes.find({std::get<0>(k), std::get<1>(k) + lag, std::get<2>(k)});
      if (it == modes.end()) continue;
      sab += prod(m, it->second);
      ++*np;
    }
    return *np > 0 ? sab / double(*np) : 0.0;
  };
  // the lag-0 value and the autocovariance at lags 1.. up to its first non-positive value (at most 60 frames,
  // each from >= 30 pairs)
  auto lagSeries = [&](const auto& prod, double* var) {
    long np = 0;
    *var = sameTag(0, &np, prod);
    std::vector<double> cov;
    for (int64_t lag = 1; lag <= 60; ++lag) {
      const double c = sameTag(lag, &np, prod);
      if (np < 30 || !(c > 0)) break;
      cov.push_back(c);
    }
    return cov;
  };
  auto group = [](const ViewModes& x, const ViewModes& y, int g) {
    return g == 0 ? x.ss.dot(y.ss) / 3.0 : g == 1 ? x.rot.dot(y.rot) / 3.0 : x.rest.dot(y.rest) / 2.0;
  };
  // (the mean error is not white: fitCornerNoiseModel gives it to the offsets shared by every tag and frame)
  Vec3 var_g = Vec3::Zero();
  for (int g = 0; g < 3; ++g) {
    const auto prod = [&](const ViewModes& x, const ViewModes& y) { return group(x, y, g); };
    double var = 0;
    const std::vector<double> cov = lagSeries(prod, &var);
    var_g(g) = var;
    long np = 0;
    f.lag1(g) = var > 0 ? sameTag(1, &np, prod) / var : kNaN;
    const auto [A, phi] = fitGaussMarkov(var, cov);
    f.offset_px(g) = std::sqrt(A);
    f.offset_frames(g) = framesOf(phi);
    f.white_px(g) = std::sqrt(std::max(0.0, var - A));
  }
  for (int d = 0; d < 3; ++d) {
    double var = 0;
    const std::vector<double> cov =
        lagSeries([d](const ViewModes& x, const ViewModes& y) { return x.ss(d) * y.ss(d); }, &var);
    const auto [A, phi] = fitGaussMarkov(var, cov);
    f.axis_offset_px(d) = std::sqrt(A);
    f.axis_offset_frames(d) = framesOf(phi);
  }
  // shared by the tags of a frame: the shift/scale cross-covariance of two different tags, per axis and frame lag
  // (the second tag k frames later; k = 0: each pair of one frame once)
  auto cross = [&](int64_t lag, long* np) {
    Vec3 sab = Vec3::Zero();
    *np = 0;
    for (const auto& [k, m] : modes) {
      const auto [seq, frame, id] = k;
      auto it = modes.lower_bound({seq, frame + lag, std::numeric_limits<int>::min()});
      for (; it != modes.end() && std::get<0>(it->first) == seq && std::get<1>(it->first) == frame + lag; ++it) {
        const int other = std::get<2>(it->first);
        if (other == id || (lag == 0 && other < id)) continue;
        sab += m.ss.cwiseProduct(it->second.ss);
        ++*np;
      }
    }
    return *np > 0 ? Vec3(sab / double(*np)) : Vec3::Zero();
  };
  long np = 0;
  const Vec3 c0 = cross(0, &np);
  f.shared_pairs = np;
  std::vector<Vec3> ck;
  for (int64_t lag = 1; lag <= 60; ++lag) {
    const Vec3 c = cross(lag, &np);
    if (np < 30) break;
    ck.push_back(c);
  }
  for (int d = 0; d < 3; ++d) {
    if (!(c0(d) > 0)) continue;
    std::vector<double> cd;
    for (const Vec3& c : ck) cd.push_back(c(d));
    const auto [A, phi] = fitGaussMarkov(c0(d), cd);
    // without lag-1 correlation: the same-frame product as a one-frame process
    f.shared_px(d) = std::sqrt(phi > 0 ? A : c0(d));
    f.shared_frames(d) = phi > 0 ? framesOf(phi) : 1.0;
  }
  // the 8-row chi-square of each view under the per-group variances, and its 99.9 % point
  const Vec3 v = var_g;
  if ((v.array() > 0).all()) {
    std::vector<double> q;
    q.reserve(modes.size());
    for (const auto& [k, m] : modes)
      q.push_back(m.ss.squaredNorm() / v(0) + m.rot.squaredNorm() / v(1) + m.rest.squaredNorm() / v(2));
    std::sort(q.begin(), q.end());
    const double pos = 0.999 * double(q.size() - 1);
    const size_t i = size_t(pos);
    const double w = pos - double(i);
    f.chi2_999 = i + 1 < q.size() ? (1 - w) * q[i] + w * q[i + 1] : q.back();
  }
  return f;
}

}  // namespace

ekf::CornerNoiseOptions fitCornerNoiseModel(const CornerNoiseStats& s, double rate_hz) {
  const CornerModeFit& f = s.modes;
  if (f.views == 0) throw ConfigError("corner noise model: the calibration has no tag views with a mode basis");
  if (!(rate_hz > 0)) throw ConfigError("corner noise model: the camera rate must be > 0");
  ekf::CornerNoiseOptions o;
  o.model = ekf::CornerNoiseOptions::Model::GaussMarkov;
  // the fit is the model of these views: its scale is 1, not measured again
  o.scale = 1.0;
  o.estimate_scale = false;
  auto seconds = [rate_hz](double frames) { return std::max(frames, 0.1) / rate_hz; };
  // the non-rigid directions have no offset states: their white sigma carries all of their variance
  o.white_px = {{f.white_px(0), f.white_px(1), std::hypot(f.white_px(2), f.offset_px(2))}};
  // the shared part is taken from each tag's own shift/scale offsets; where it exceeds the group's offset
  // variance, from the white part
  const double g2 = f.shared_px.squaredNorm() / 3.0, A = f.offset_px(0) * f.offset_px(0);
  if (g2 > A) o.white_px[0] = std::sqrt(std::max(o.white_px[0] * o.white_px[0] - (g2 - A), 1e-8));
  for (size_t d = 0; d < 3; ++d) {
    const double own = f.axis_offset_px(int(d)) * f.axis_offset_px(int(d)) - f.shared_px(int(d)) * f.shared_px(int(d));
    o.tag_sigma_px[d] = std::sqrt(std::max(own, 1e-8));
    o.tag_time_s[d] = seconds(f.axis_offset_frames(int(d)));
    o.shared_sigma_px[d] = std::max(f.shared_px(int(d)), 1e-5);
    o.shared_time_s[d] = seconds(f.shared_frames(int(d)));
  }
  // the mean error per axis is the same on every tag of every frame: a shared shift constant over the calibration
  // (mode amplitude 2 b for a shift b of each of the 4 corners), added to the fitted shared shift with a
  // variance-weighted correlation time; white, it would average away over the views of a tag
  const double calib_frames = std::max(1.0, double(s.frames));
  for (size_t d = 0; d < 2; ++d) {
    const double a2 = 4.0 * s.bias_px(int(d)) * s.bias_px(int(d));
    const double g2 = o.shared_sigma_px[d] * o.shared_sigma_px[d];
    if (!(a2 > 0.0)) continue;
    o.shared_time_s[d] = seconds((g2 * f.shared_frames(int(d)) + a2 * calib_frames) / (g2 + a2));
    o.shared_sigma_px[d] = std::sqrt(g2 + a2);
  }
  o.tag_sigma_px[3] = std::max(f.offset_px(1), 1e-5);
  o.tag_time_s[3] = seconds(f.offset_frames(1));
  for (double& w : o.white_px) w = std::max(w, 1e-5);
  return o;
}

std::string cornerNoiseModelYaml(const ekf::CornerNoiseOptions& m, double chi2_threshold) {
  std::ostringstream os;
  os.precision(6);
  auto list = [&os](const auto& a) {
    os << "[";
    for (size_t i = 0; i < a.size(); ++i) os << (i ? ", " : "") << a[i];
    os << "]\n";
  };
  os << "# The corner-noise model fitted to rendered corners (tagvio montecarlo calibrate-noise); docs/filter.md,\n"
     << "# \"Corner noise\". Use with --config, or copy the section into a config.\n"
     << "filter:\n  update:\n    chi2_threshold: " << chi2_threshold << "\n  corner_noise:\n    model: "
     << ekf::cornerNoiseModelName(m.model) << "\n    scale: ";
  if (m.estimate_scale) {
    os << "auto\n";
  } else {
    os << m.scale << "\n";
  }
  if (m.gaussMarkov()) {
    os << "    white_px: ";  // shift/scale, rotation, non-rigid
    list(m.white_px);
    os << "    tag_sigma_px: ";
    list(m.tag_sigma_px);
    os << "    tag_time_s: ";
    list(m.tag_time_s);
    os << "    shared_sigma_px: ";
    list(m.shared_sigma_px);
    os << "    shared_time_s: ";
    list(m.shared_time_s);
  }
  return os.str();
}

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
  s.modes = fitModes(samples, s.bias_px);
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
    const size_t first = run.samples.size();
    run.counts.matched_tags +=
        matchCorners(sequence, f->index, det, proj, run.samples, &run.counts.unmatched_detections);
    // each matched tag's mode basis at its true pose
    for (size_t i = first; i + 4 <= run.samples.size(); i += 4) {
      const int id = run.samples[i].tag_id;
      const auto tag =
          std::find_if(sim.tags().begin(), sim.tags().end(), [&](const sim::TagInfo& t) { return t.id == id; });
      Vec8 z;
      Mat8x6 H_tag;
      if (tag == sim.tags().end() || !predictCorners(sim.config().camera, f->T_world_imu, sim.config().T_imu_cam,
                                                      tag->T_world_tag, tag->size, &z, nullptr, &H_tag))
        continue;
      const Eigen::Matrix<double, 8, 6> Q = cornerModeBasis(z, H_tag);
      for (int c = 0; c < 4; ++c) run.samples[i + size_t(c)].mode_rows = Q.middleRows<2>(2 * c);
    }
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
     << ", \"correlated_sigma_px\": " << jsonNum(s.correlated_sigma_px);
  auto v3 = [](const Vec3& v) { return "[" + jsonNum(v.x()) + ", " + jsonNum(v.y()) + ", " + jsonNum(v.z()) + "]"; };
  const CornerModeFit& m = s.modes;
  js << ", \"modes\": {\"groups\": [\"shift_scale\", \"rotation\", \"non_rigid\"], \"views\": " << m.views
     << ", \"lag1\": " << v3(m.lag1) << ", \"white_px\": " << v3(m.white_px) << ", \"offset_px\": " << v3(m.offset_px)
     << ", \"offset_frames\": " << v3(m.offset_frames) << ", \"axes\": [\"shift_u\", \"shift_v\", \"scale\"]"
     << ", \"axis_offset_px\": " << v3(m.axis_offset_px) << ", \"axis_offset_frames\": " << v3(m.axis_offset_frames)
     << ", \"shared_pairs\": " << m.shared_pairs << ", \"shared_px\": " << v3(m.shared_px)
     << ", \"shared_frames\": " << v3(m.shared_frames) << ", \"chi2_999\": " << jsonNum(m.chi2_999) << "}}";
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
  if (s.modes.views > 0) {
    const CornerModeFit& m = s.modes;
    std::snprintf(b, sizeof b,
                  "  tag image modes (%ld views), shift-scale / rotation / non-rigid: lag-1 corr %+.3f / %+.3f / "
                  "%+.3f, white %.4f / %.4f / %.4f px, Gauss-Markov %.4f px over %.1f frames / %.4f px over %.1f "
                  "frames / %.4f px over %.1f frames\n"
                  "  per tag, shift u / shift v / scale: %.4f / %.4f / %.4f px over %.1f / %.1f / %.1f frames; shared "
                  "by the tags of a frame (%ld pairs): %.4f / %.4f / %.4f px over %.1f / %.1f / %.1f frames; "
                  "chi2 99.9 %% %.2f\n",
                  m.views, m.lag1(0), m.lag1(1), m.lag1(2), m.white_px(0), m.white_px(1), m.white_px(2),
                  m.offset_px(0), m.offset_frames(0), m.offset_px(1), m.offset_frames(1), m.offset_px(2),
                  m.offset_frames(2), m.axis_offset_px(0), m.axis_offset_px(1), m.axis_offset_px(2),
                  m.axis_offset_frames(0), m.axis_offset_frames(1), m.axis_offset_frames(2), m.shared_pairs,
                  m.shared_px(0), m.shared_px(1), m.shared_px(2), m.shared_frames(0), m.shared_frames(1),
                  m.shared_frames(2), m.chi2_999);
    out += b;
  }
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
  std::ostringstream f;
  f << "#sequence,frame,tag_id,corner,error_u_px,error_v_px,radial_u,radial_v,u_px,v_px\n";
  char b[200];
  for (const auto& r : runs)
    for (const auto& c : r.samples) {
      std::snprintf(b, sizeof b, "%d,%ld,%d,%d,%.6f,%.6f,%.5f,%.5f,%.3f,%.3f\n", c.sequence, static_cast<long>(c.frame),
                    c.tag_id, c.corner, c.error_px.x(), c.error_px.y(), c.radial.x(), c.radial.y(), c.projected_px.x(),
                    c.projected_px.y());
      f << b;
    }
  writeTextFile(path, f.str());
}

}  // namespace tagvio::eval
