// Corner-noise calibration: detected corners of rendered frames against their analytic projections.
#include "tagvio/sim/corner_noise.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <tuple>
#include <variant>

#include "tagvio/errors.hpp"
#include "tagvio/filter.hpp"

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

// Gauss-Markov A phi^k matched to an autocovariance: the lag-1 value A phi = c_1 and the sum over the lags up to
// the first c_k <= 0, A phi / (1 - phi) = sum (phi within [0.1, 0.99], A <= var). {0, 0} when c_1 <= 0.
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

}  // namespace

double CornerNoiseStats::detectionRate() const {
  return frames > 0 ? double(frames_with_detection) / double(frames) : std::numeric_limits<double>::quiet_NaN();
}

std::vector<CornerModeSample> cornerModeSamples(const std::vector<CornerErrorSample>& samples, const Vec2& bias_px) {
  std::map<std::tuple<int, int64_t, int>, std::array<const CornerErrorSample*, 4>> quads;
  for (const auto& c : samples)
    if (c.corner >= 0 && c.corner < 4)
      quads.try_emplace({c.sequence, c.frame, c.tag_id}, std::array<const CornerErrorSample*, 4>{})
          .first->second[size_t(c.corner)] = &c;
  std::vector<CornerModeSample> out;
  for (const auto& [k, q] : quads) {
    if (std::any_of(q.begin(), q.end(), [](const CornerErrorSample* c) { return c == nullptr; })) continue;
    Eigen::Matrix<double, 8, 1> e;
    Eigen::Matrix<double, 8, 6> Q;
    for (int i = 0; i < 4; ++i) {
      e.segment<2>(2 * i) = q[size_t(i)]->error_px - bias_px;
      Q.middleRows<2>(2 * i) = q[size_t(i)]->mode_rows;
    }
    if (Q.isZero()) continue;
    const Eigen::Matrix<double, 6, 1> a = Q.transpose() * e;
    CornerModeSample m;
    std::tie(m.sequence, m.frame, m.tag_id) = k;
    m.shift_scale = a.head<3>();
    m.rotation = a.tail<3>();
    m.rest = e - Q * a;
    out.push_back(m);
  }
  return out;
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

  // integrated autocorrelation time: correlation at frame lag k of the same (sequence, tag, corner), about the mean
  std::vector<std::vector<double>> rho_axis(2);
  for (int ax = 0; ax < 2; ++ax) {
    const double var = s.sigma_px[ax] * s.sigma_px[ax];
    double tau = 1.0;
    bool summing = true;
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
      if (lag <= 20) rho_axis[ax].push_back(rho);
      if (!(rho > 0)) summing = false;
      if (summing) tau += 2.0 * rho;
      if (!summing && lag >= 20) break;
    }
    s.autocorr_time[ax] = tau;
  }
  // Gauss-Markov fit rho_k = f phi^k over the lags of both axes
  {
    double best = std::numeric_limits<double>::infinity();
    for (int i = 1; i < 100; ++i) {
      const double phi = 0.01 * i;
      double num = 0, den = 0;
      for (const auto& r : rho_axis)
        for (size_t k = 0; k < r.size(); ++k) {
          const double pk = std::pow(phi, double(k + 1));
          num += r[k] * pk;
          den += pk * pk;
        }
      if (den <= 0) continue;
      const double f = std::clamp(num / den, 0.0, 1.0);
      double res = 0;
      for (const auto& r : rho_axis)
        for (size_t k = 0; k < r.size(); ++k) res += std::pow(r[k] - f * std::pow(phi, double(k + 1)), 2);
      if (res < best) {
        best = res;
        s.gm_fraction = f;
        s.gm_corr_frames = -1.0 / std::log(phi);
      }
    }
    const double var = 0.5 * s.sigma_px.squaredNorm(), b2 = 0.5 * s.bias_px.squaredNorm();
    s.gm_offset_sigma_px = std::sqrt(s.gm_fraction * var);
    s.gm_white_sigma_px = std::sqrt(b2 + (1.0 - s.gm_fraction) * var);
  }
  s.correlated_sigma_px = std::sqrt(0.5 * (s.bias_px.squaredNorm() + s.sigma_px.cwiseProduct(s.sigma_px).dot(s.autocorr_time)));

  // Gauss-Markov fit per mode group of each tag (shift/scale, rotation, non-rigid)
  {
    struct Modes {
      Eigen::Vector3d ss, rot;
      Eigen::Matrix<double, 8, 1> rest;
    };
    std::map<std::tuple<int, int64_t, int>, Modes> modes;
    for (const CornerModeSample& m : cornerModeSamples(samples, s.bias_px))
      modes[{m.sequence, m.frame, m.tag_id}] = Modes{m.shift_scale, m.rotation, m.rest};
    auto dotOf = [](const Modes& x, const Modes& y, int g) {
      return g == 0 ? x.ss.dot(y.ss) : g == 1 ? x.rot.dot(y.rot) : x.rest.dot(y.rest);
    };
    // mean of prod(a tag's view, the same tag's view `lag` frames later) over the pairs, and their count
    auto sameTagCov = [&](int64_t lag, long* np, const auto& prod) {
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
    // lag-0 value and the autocovariance at lags 1.. up to its first non-positive value (at most 60 frames, each
    // from >= 30 pairs): what fitGaussMarkov matches
    auto lagSeries = [&](const auto& prod, double* var) {
      long np = 0;
      *var = sameTagCov(0, &np, prod);
      std::vector<double> cov;
      for (int64_t lag = 1; lag <= 60; ++lag) {
        const double c = sameTagCov(lag, &np, prod);
        if (np < 30 || !(c > 0)) break;
        cov.push_back(c);
      }
      return cov;
    };
    const double dims[3] = {3.0, 3.0, 2.0};
    const double b2 = 0.5 * s.bias_px.squaredNorm();
    double var_g[3] = {0.0, 0.0, 0.0};  // lag-0 value per group
    for (int g = 0; g < 3 && !modes.empty(); ++g) {
      const auto prod = [&](const Modes& x, const Modes& y) { return dotOf(x, y, g) / dims[g]; };
      double var = 0;
      const std::vector<double> cov = lagSeries(prod, &var);
      var_g[g] = var;
      long np = 0;
      s.mode_lag1[g] = var > 0 ? sameTagCov(1, &np, prod) / var : std::numeric_limits<double>::quiet_NaN();
      // Gauss-Markov A phi^k with the measured lag-1 value A phi = c1 and the measured sum A phi / (1 - phi) = sum:
      // the short-window and the long-window (integrated) correlation both right
      const auto [A_best, phi_best] = fitGaussMarkov(var, cov);
      s.mode_offset_sigma_px[g] = std::sqrt(A_best);
      s.mode_corr_frames[g] = phi_best > 0 ? -1.0 / std::log(phi_best) : 0.0;
      s.mode_white_sigma_px[g] = std::sqrt(b2 + std::max(0.0, var - A_best));
    }
    // the shift/scale group per dimension (u, v, scale): the same fit on each coordinate alone
    for (int d = 0; d < 3 && !modes.empty(); ++d) {
      double var = 0;
      const std::vector<double> cov = lagSeries([d](const Modes& x, const Modes& y) { return x.ss[d] * y.ss[d]; }, &var);
      const auto [A, phi] = fitGaussMarkov(var, cov);
      s.mode_ss_var_px2[d] = var;
      s.mode_ss_offset_sigmas_px[d] = std::sqrt(A);
      s.mode_ss_corr_frames[d] = phi > 0 ? -1.0 / std::log(phi) : 0.0;
    }
    // the part the tags of a frame share: the shift/scale cross-covariance of two different tags, per dimension and
    // frame lag (the second tag k frames later; k = 0: each pair of the same frame once). Pooled over the
    // dimensions at lag 0 it is the common offset of FilterConfig::corner_offset_common_sigma_px
    {
      auto crossCov = [&](int64_t lag, long* np) {
        Eigen::Vector3d sab = Eigen::Vector3d::Zero();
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
        return *np > 0 ? Eigen::Vector3d(sab / double(*np)) : Eigen::Vector3d::Zero();
      };
      long np = 0;
      const Eigen::Vector3d c0 = crossCov(0, &np);
      s.mode_common_pairs = np;
      s.mode_common_sigma_px = std::sqrt(std::max(0.0, c0.sum() / 3.0));
      std::vector<Eigen::Vector3d> ck;
      for (int64_t lag = 1; lag <= 60; ++lag) {
        const Eigen::Vector3d c = crossCov(lag, &np);
        if (np < 30) break;
        ck.push_back(c);
      }
      for (int d = 0; d < 3; ++d) {
        s.mode_common_sigmas_px[d] = 0.0;
        s.mode_common_frames[d] = 0.0;
        if (!(c0[d] > 0)) continue;
        std::vector<double> cd;
        for (const auto& c : ck) cd.push_back(c[d]);
        const auto [A, phi] = fitGaussMarkov(c0[d], cd);
        // no lag-1 correlation: the same-frame product as a 1-frame process
        s.mode_common_sigmas_px[d] = std::sqrt(phi > 0 ? A : c0[d]);
        s.mode_common_frames[d] = phi > 0 ? -1.0 / std::log(phi) : 1.0;
      }
    }
    // the 8-row chi-square of each quad under this model, and its 99.9 % point
    std::vector<double> q;
    q.reserve(modes.size());
    const double v[3] = {b2 + var_g[0], b2 + var_g[1], b2 + var_g[2]};
    if (v[0] > 0 && v[1] > 0 && v[2] > 0)
      for (const auto& [k, m] : modes) q.push_back(m.ss.squaredNorm() / v[0] + m.rot.squaredNorm() / v[1] + m.rest.squaredNorm() / v[2]);
    s.mode_quads = long(q.size());
    if (!q.empty()) {
      std::sort(q.begin(), q.end());
      const double pos = 0.999 * double(q.size() - 1);
      const size_t i = size_t(pos);
      const double f = pos - double(i);
      s.mode_chi2_999 = i + 1 < q.size() ? (1 - f) * q[i] + f * q[i + 1] : q.back();
    }
  }

  // radial component and corner-to-corner correlation within (sequence, frame, tag)
  double rs = 0, rs2 = 0;
  for (const auto& c : samples) {
    const double r = c.error_px.dot(c.radial);
    rs += r;
    rs2 += r * r;
  }
  s.radial_bias_px = rs / n;
  s.radial_sigma_px = samples.size() > 1 ? std::sqrt(std::max(0.0, (rs2 - n * s.radial_bias_px * s.radial_bias_px) / (n - 1))) : 0.0;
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
  std::map<std::tuple<int, int64_t, int>, std::vector<Vec2>> by_tag;
  for (const auto& c : samples) by_tag[{c.sequence, c.frame, c.tag_id}].push_back(c.error_px);
  for (int ax = 0; ax < 2; ++ax) {
    double sab = 0, saa = 0;
    long np = 0;
    for (const auto& [k, es] : by_tag)
      for (size_t i = 0; i < es.size(); ++i) {
        for (size_t j = i + 1; j < es.size(); ++j) {
          sab += (es[i][ax] - s.bias_px[ax]) * (es[j][ax] - s.bias_px[ax]);
          ++np;
        }
      }
    for (const auto& c : samples) saa += (c.error_px[ax] - s.bias_px[ax]) * (c.error_px[ax] - s.bias_px[ax]);
    // covariance of corner pairs over the variance of single corners (both about the overall mean)
    s.within_tag_corr[ax] = np > 0 && saa > 0 ? (sab / double(np)) / (saa / n) : std::numeric_limits<double>::quiet_NaN();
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
    const size_t first = run.samples.size();
    run.counts.matched_tags += matchCorners(sequence, f->index, det, proj, run.samples, &run.counts.unmatched_detections);
    // the tag's mode basis at the projected corners, from the true camera and tag poses
    for (size_t i = first; i + 4 <= run.samples.size(); i += 4) {
      const int id = run.samples[i].tag_id;
      const auto tag = std::find_if(sim.tags().begin(), sim.tags().end(), [&](const TagInfo& t) { return t.id == id; });
      if (tag == sim.tags().end()) continue;
      ekf::Vec8 z;
      ekf::Mat8x6 H_tag;
      if (!ekf::predictCorners(sim.config().camera, f->T_world_imu, sim.config().T_imu_cam, tag->T_world_tag, tag->size,
                               &z, nullptr, &H_tag))
        continue;
      const Eigen::Matrix<double, 8, 6> Q = ekf::cornerModeBasis(z, H_tag);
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

}  // namespace tagvio::sim
