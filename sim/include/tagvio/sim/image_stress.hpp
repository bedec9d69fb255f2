#pragma once
/// @file image_stress.hpp
/// Image degradations for simulated frames: motion blur, exposure/gain, pixel noise, occluders, dropped frames.
///
/// Randomness: every function that draws takes the caller's std::mt19937_64 (one RNG per stream, seeded from the
/// configuration and owned by the caller), so two runs with one seed are bit-identical. Nothing here keeps state.
/// Images are CV_8UC1 in digital numbers [DN] (0..255) unless stated otherwise.
#include <array>
#include <cstdint>
#include <functional>
#include <random>
#include <vector>

#include <opencv2/core.hpp>

#include "tagvio/core/geometry.hpp"

namespace tagvio::sim {

/// Motion blur of a global-shutter exposure: the average of `n_sub` renders at the sub-frame times
/// t_frame - exposure/2 + (k + 0.5) exposure / n_sub, k = 0 .. n_sub-1 (centred on the frame stamp).
/// `render_at(t)` renders the frame at time t [s] (CV_8UC1, all of one size). exposure_s [s] >= 0;
/// with exposure_s == 0 or n_sub == 1 it renders once at t_frame. Throws ConfigError on n_sub < 1 or exposure < 0.
cv::Mat motionBlur(const std::function<cv::Mat(double t_s)>& render_at, double t_frame_s, double exposure_s,
                   int n_sub);

/// Exposure and gain: out = clamp(round(in * scale + offset_dn)). scale [-] (exposure time ratio x analogue
/// gain ratio), offset_dn [DN] (black level).
cv::Mat scaleExposure(const cv::Mat& img, double scale, double offset_dn = 0.0);

/// Vignetting: out = clamp(round(in * (1 + a2 r^2 + a4 r^4))), r = |x - centre| / (distance from the centre to the
/// farthest image corner) [-]. Throws ConfigError if the factor is negative anywhere in the image or the image is
/// not CV_8UC1.
cv::Mat applyVignetting(const cv::Mat& img, double a2, double a4, const Vec2& centre_px);

/// Sensor noise in DN. Shot noise: a pixel of signal S [DN] holds S / gain electrons, Poisson distributed, so its
/// variance is gain * S [DN^2] (Gaussian approximation); read noise adds read_noise_dn^2 [DN^2].
struct PixelNoise {
  double gain_dn_per_e = 0.05;  ///< conversion gain [DN per electron] (0 disables shot noise)
  double read_noise_dn = 1.0;   ///< read noise standard deviation [DN] (0 disables)
};

/// Add PixelNoise to a CV_8UC1 image with the caller's RNG; result rounded and clamped to 0..255.
/// Throws ConfigError on negative parameters or a non-CV_8UC1 image.
cv::Mat addPixelNoise(const cv::Mat& img, const PixelNoise& noise, std::mt19937_64& rng);

/// A filled polygon drawn over the image (a hand, a cable, a passer-by).
struct Occluder {
  std::vector<cv::Point2d> polygon;  ///< vertices [px], OpenCV pixel convention
  int gray = 90;                     ///< mean grey level [DN]
  bool textured = false;             ///< add a seeded blotchy texture instead of a flat grey
  uint64_t texture_seed = 0;         ///< seed of the texture (drawn from the caller's RNG)
};

/// An occluder covering the tag with the given projected corners [px] up to `coverage` (0..1) of its extent
/// along a random direction: a polygon bounded by a random cut line through the tag, extending `margin_px`
/// beyond the tag on the other three sides, with jittered vertices. Random grey level, textured half the time.
Occluder makeTagOccluder(const std::array<Vec2, 4>& corners_px, double coverage, std::mt19937_64& rng,
                         double margin_px = 6.0);
/// Draw an occluder in place (anti-aliased edges).
void drawOccluder(cv::Mat& img, const Occluder& occ);

/// Which tags of a frame get occluded: each visible tag independently with probability `tag_probability`,
/// covering a fraction drawn uniformly in [min_coverage, max_coverage].
struct OcclusionConfig {
  double tag_probability = 0.1;  ///< probability that a visible tag is occluded in a frame [-]
  double min_coverage = 0.3;     ///< [-] fraction of the tag's extent
  double max_coverage = 1.0;     ///< [-]
};

/// Occlude tags in place; `tags_px` are the projected corners of the tags visible in the frame.
/// Returns the indices (into tags_px) of the tags that were occluded.
std::vector<int> occludeTags(cv::Mat& img, const std::vector<std::array<Vec2, 4>>& tags_px, const OcclusionConfig& cfg,
                             std::mt19937_64& rng);

/// True with probability `probability` (a dropped frame); use a dedicated RNG for the drop stream.
bool dropFrame(double probability, std::mt19937_64& rng);

}  // namespace tagvio::sim
