#include "tagvio/sim/image_stress.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"

namespace tagvio::sim {

cv::Mat motionBlur(const std::function<cv::Mat(double)>& render_at, double t_frame_s, double exposure_s, int n_sub) {
  if (n_sub < 1) throw ConfigError("motion blur needs at least one sub-frame");
  if (!(exposure_s >= 0)) throw ConfigError("exposure time must be >= 0 s");
  if (n_sub == 1 || exposure_s == 0) return render_at(t_frame_s);
  // box-filter the exposure: sub-frames at the centres of n_sub equal slices
  cv::Mat acc;
  for (int k = 0; k < n_sub; ++k) {
    const double t = t_frame_s - exposure_s / 2 + (k + 0.5) * exposure_s / n_sub;
    const cv::Mat f = render_at(t);
    if (f.type() != CV_8UC1) throw ConfigError("motion blur: sub-frames must be CV_8UC1");
    if (acc.empty()) acc = cv::Mat::zeros(f.size(), CV_32FC1);
    if (f.size() != acc.size()) throw ConfigError("motion blur: sub-frames differ in size");
    cv::accumulate(f, acc);
  }
  cv::Mat out;
  acc.convertTo(out, CV_8UC1, 1.0 / n_sub);
  return out;
}

cv::Mat scaleExposure(const cv::Mat& img, double scale, double offset_dn) {
  if (!(scale >= 0)) throw ConfigError("exposure scale must be >= 0");
  cv::Mat out;
  img.convertTo(out, img.type(), scale, offset_dn);
  return out;
}

cv::Mat applyVignetting(const cv::Mat& img, double a2, double a4, const Vec2& centre_px) {
  if (img.type() != CV_8UC1) throw ConfigError("vignetting: image must be CV_8UC1");
  if (!std::isfinite(a2) || !std::isfinite(a4) || 1 + std::min(0.0, a2) + std::min(0.0, a4) < 0)
    throw ConfigError("vignetting: 1 + a2 r^2 + a4 r^4 must stay >= 0 for r in [0, 1]");
  double r_max2 = 0;
  for (double x : {0.0, double(img.cols - 1)})
    for (double y : {0.0, double(img.rows - 1)}) r_max2 = std::max(r_max2, (Vec2(x, y) - centre_px).squaredNorm());
  cv::Mat out(img.size(), CV_8UC1);
  for (int r = 0; r < img.rows; ++r) {
    const uint8_t* in = img.ptr<uint8_t>(r);
    uint8_t* o = out.ptr<uint8_t>(r);
    for (int c = 0; c < img.cols; ++c) {
      const double q = (Vec2(c, r) - centre_px).squaredNorm() / r_max2;  // r^2
      o[c] = cv::saturate_cast<uint8_t>(in[c] * (1 + a2 * q + a4 * q * q));
    }
  }
  return out;
}

cv::Mat addPixelNoise(const cv::Mat& img, const PixelNoise& noise, std::mt19937_64& rng) {
  if (img.type() != CV_8UC1) throw ConfigError("pixel noise: image must be CV_8UC1");
  if (!(noise.gain_dn_per_e >= 0) || !(noise.read_noise_dn >= 0)) throw ConfigError("pixel noise must be >= 0");
  std::normal_distribution<double> n01(0.0, 1.0);
  const double read_var = noise.read_noise_dn * noise.read_noise_dn;
  cv::Mat out(img.size(), CV_8UC1);
  for (int r = 0; r < img.rows; ++r) {
    const uint8_t* in = img.ptr<uint8_t>(r);
    uint8_t* o = out.ptr<uint8_t>(r);
    for (int c = 0; c < img.cols; ++c) {
      // shot noise variance gain * S [DN^2] plus read noise
      const double s = in[c];
      const double sigma = std::sqrt(noise.gain_dn_per_e * s + read_var);
      o[c] = cv::saturate_cast<uint8_t>(s + sigma * n01(rng));
    }
  }
  return out;
}

Occluder makeTagOccluder(const std::array<Vec2, 4>& corners_px, double coverage, std::mt19937_64& rng,
                         double margin_px) {
  coverage = std::clamp(coverage, 0.0, 1.0);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  // a random direction d; the occluder covers the part of the tag beyond the cut line along d
  const double ang = 2 * M_PI * u01(rng);
  const Vec2 d(std::cos(ang), std::sin(ang));
  const Vec2 e(-d.y(), d.x());
  double a = 1e18, b = -1e18, pa = 1e18, pb = -1e18;
  for (const auto& c : corners_px) {
    a = std::min(a, c.dot(d));
    b = std::max(b, c.dot(d));
    pa = std::min(pa, c.dot(e));
    pb = std::max(pb, c.dot(e));
  }
  const double cut = b - coverage * (b - a);
  const double far = b + margin_px;
  pa -= margin_px;
  pb += margin_px;
  // an irregular quadrilateral with a slanted cut edge
  const double slant = (u01(rng) - 0.5) * 0.3 * (b - a);
  Occluder occ;
  auto pt = [&](double along, double across) {
    const Vec2 p = along * d + across * e;
    return cv::Point2d(p.x(), p.y());
  };
  occ.polygon = {pt(cut - slant, pa), pt(cut + slant, pb), pt(far + margin_px * u01(rng), pb),
                 pt(far + margin_px * u01(rng), pa)};
  occ.gray = 30 + static_cast<int>(180 * u01(rng));
  occ.textured = u01(rng) < 0.5;
  occ.texture_seed = rng();
  return occ;
}

void drawOccluder(cv::Mat& img, const Occluder& occ) {
  if (occ.polygon.size() < 3) return;
  // polygon in 1/16 px fixed point for anti-aliased sub-pixel edges
  constexpr int kShift = 4;
  std::vector<cv::Point> pts;
  for (const auto& p : occ.polygon)
    pts.emplace_back(cvRound(p.x * (1 << kShift)), cvRound(p.y * (1 << kShift)));
  const std::vector<std::vector<cv::Point>> polys{pts};
  if (!occ.textured) {
    cv::fillPoly(img, polys, cv::Scalar(occ.gray), cv::LINE_AA, kShift);
    return;
  }
  // textured: smooth blotches around the mean grey, seeded
  cv::Mat mask = cv::Mat::zeros(img.size(), CV_8UC1);
  cv::fillPoly(mask, polys, cv::Scalar(255), cv::LINE_AA, kShift);
  cv::Mat tex(img.size(), CV_32FC1);
  cv::RNG cvrng(occ.texture_seed);
  cvrng.fill(tex, cv::RNG::NORMAL, 0.0, 1.0);
  cv::GaussianBlur(tex, tex, cv::Size(0, 0), 3.0);
  cv::normalize(tex, tex, -40.0, 40.0, cv::NORM_MINMAX);
  for (int r = 0; r < img.rows; ++r) {
    const uint8_t* m = mask.ptr<uint8_t>(r);
    const float* t = tex.ptr<float>(r);
    uint8_t* o = img.ptr<uint8_t>(r);
    for (int c = 0; c < img.cols; ++c) {
      if (!m[c]) continue;
      const double a = m[c] / 255.0;
      o[c] = cv::saturate_cast<uint8_t>((1 - a) * o[c] + a * (occ.gray + t[c]));
    }
  }
}

std::vector<int> occludeTags(cv::Mat& img, const std::vector<std::array<Vec2, 4>>& tags_px, const OcclusionConfig& cfg,
                             std::mt19937_64& rng) {
  if (!(cfg.tag_probability >= 0 && cfg.tag_probability <= 1)) throw ConfigError("occlusion probability in [0, 1]");
  if (!(cfg.min_coverage >= 0 && cfg.min_coverage <= cfg.max_coverage && cfg.max_coverage <= 1))
    throw ConfigError("occlusion coverage must satisfy 0 <= min <= max <= 1");
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  std::vector<int> hit;
  for (size_t i = 0; i < tags_px.size(); ++i) {
    if (u01(rng) >= cfg.tag_probability) continue;
    const double cov = cfg.min_coverage + (cfg.max_coverage - cfg.min_coverage) * u01(rng);
    drawOccluder(img, makeTagOccluder(tags_px[i], cov, rng));
    hit.push_back(static_cast<int>(i));
  }
  return hit;
}

bool dropFrame(double probability, std::mt19937_64& rng) {
  if (!(probability >= 0 && probability <= 1)) throw ConfigError("drop probability must be in [0, 1]");
  return std::uniform_real_distribution<double>(0.0, 1.0)(rng) < probability;
}

}  // namespace tagvio::sim
