#pragma once
/// @file corner_noise_model.hpp
/// The filter's model of the detector's corner errors (docs/filter.md, "Corner noise").
///
/// White (the default): every corner coordinate independent, R = sigma_px^2 I8 (`filter: update: sigma_px`).
///
/// Gauss-Markov (`filter: corner_noise: model: gauss_markov`): a tag's corner error is split along its rigid image
/// modes (cornerModeBasis: shift u, shift v, scale, three rotations; the two non-rigid directions are the rest):
///   e = Q c_tag + Q_s g + n,
///  - c_tag (6): the tag's own slowly varying offsets, one first-order Gauss-Markov process per mode
///    (shift u, shift v, scale, and one sigma and time shared by the three rotation modes); a state block per tag;
///  - g (3): a shift u / shift v / scale offset shared by every tag of a frame (Q_s = the first three columns of
///    the tag's Q), Gauss-Markov per axis; one state block;
///  - n: white, its covariance R = sum over the mode groups of sigma_group^2 Q_group Q_group^T (shift/scale,
///    rotation, non-rigid).
/// Both models add motion blur: (k |w|)^2 per coordinate, k = `update.sigma_px_per_radps`, w the body rate.
/// The Gauss-Markov model also grows for tags small in the image (a mean edge below about 2 px per tag cell, where
/// AprilTag's quad fit no longer resolves the border): with g = 1 / (1 + (side / small_tag_side_px)^exponent),
/// R += g^2 small_tag_white_px^2 I8, and the tag's own scale offset's stationary variance gains
/// (g small_tag_scale_px)^2 (the inward shift lasts as long as the tag stays small).
/// Between frames each offset decays as x <- phi x, phi = exp(-dt / T), with process noise (1 - phi^2) sigma^2, so
/// its stationary sigma is sigma. The values come from a calibration on renders (eval::fitCornerNoiseModel).
#include <array>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "tagvio/frontend/corner_prediction.hpp"

namespace tagvio::ekf {

/// Options of the corner-noise model (YAML `filter: corner_noise:`).
struct CornerNoiseOptions {
  // The defaults are the model `tagvio montecarlo calibrate-noise --scene table --motion handheld --frames 400`
  // fits to AprilTag's corners on renders of the VI-Sensor rig (docs/filter.md, "Corner noise"), with the scale
  // measured online: its shape is the detector's, its size the camera's.
  enum class Model { White, GaussMarkov };
  Model model = Model::GaussMarkov;
  /// White part per mode group [px, per mode coordinate]: shift/scale, rotation, non-rigid.
  std::array<double, 3> white_px{{0.047095, 0.0611248, 0.0665474}};
  /// Each tag's own offsets: stationary sigma [px] and correlation time [s] of shift u, shift v, scale, rotation.
  std::array<double, 4> tag_sigma_px{{0.0285808, 0.0177637, 0.00789724, 0.0210479}};
  std::array<double, 4> tag_time_s{{0.360133, 0.411152, 2.1737, 0.359383}};
  /// The offsets shared by the tags of a frame: sigma [px] and time [s] of shift u, shift v, scale.
  std::array<double, 3> shared_sigma_px{{0.0639588, 0.0317367, 0.0338428}};
  std::array<double, 3> shared_time_s{{20.0, 15.7415, 2.17747}};
  /// Small tags: g(side) = 1 / (1 + (side / small_tag_side_px)^small_tag_exponent), side the view's mean edge
  /// length [px]; white sigma per coordinate and scale-mode sigma (mode amplitude: twice the inward shift of each
  /// corner) at g = 1. Fitted to AprilTag's corners on renders of tags 12-100 px wide (docs/filter.md, "Corner
  /// noise"): the corners move inward and scatter below ~20 px (0.36 px inward at 12.6 px, 0.05 at 21.6 px).
  double small_tag_side_px = 16.8;
  double small_tag_exponent = 7.1;
  double small_tag_white_px = 0.36;
  double small_tag_scale_px = 0.80;
  /// Factor on every sigma of the model (not on the blur term) [-]; with `estimate_scale` only its start value.
  double scale = 1.0;
  /// Measure the scale online (YAML `scale: auto`): before the start from the views' single-tag PnP residuals
  /// against `pnp_residual_px` (CornerNoiseMeter), once running from the updates' NIS (TagEkf).
  bool estimate_scale = true;
  /// gauss_markov: the per-coordinate sigma a single-tag PnP leaves in the views the model was fitted to (the
  /// CornerNoiseMeter figure at scale 1) [px]; the white model's is update.sigma_px.
  double pnp_residual_px = 0.0525;
  /// gauss_markov, a rig of several cameras: the correlation of a further camera's offsets with cam0's, within
  /// [0, 1] [-]. Its views take rho times cam0's offset states (the tag's and the frame's) and (1 - rho^2) of their
  /// stationary covariance as white noise. 0.7: the mean correlation of the two cameras' per-tag corner biases on
  /// EuRoC-stereo renders of `room` / `fast` with 10 ms blur (tools/stereo_corner_bias.py; 0.47 on sharp renders).
  double camera_offset_correlation = 0.7;

  bool gaussMarkov() const { return model == Model::GaussMarkov; }
  /// The white model at its configured sigma, scale fixed at 1.
  static CornerNoiseOptions white() {
    CornerNoiseOptions o;
    o.model = Model::White;
    o.estimate_scale = false;
    return o;
  }
};

/// A view's size in the image: the mean length of its quad's four edges [px].
double tagSidePx(const std::array<Vec2, 4>& corners_px);

/// "white" / "gauss_markov".
std::string cornerNoiseModelName(CornerNoiseOptions::Model m);

/// The corner covariance and the offset bases of one tag view, from the options and, for gauss_markov, the view's
/// mode basis.
class CornerNoiseModel {
 public:
  static constexpr int kTagOffsets = 6;
  static constexpr int kSharedOffsets = 3;

  /// sigma_px: the white sigma of the white model; px_per_radps: the blur term of both.
  CornerNoiseModel(const CornerNoiseOptions& options, double sigma_px, double px_per_radps = 0.0)
      : opt_(options), sigma_px_(sigma_px), px_per_radps_(px_per_radps), scale_(options.scale) {}

  bool gaussMarkov() const { return opt_.gaussMarkov(); }
  const CornerNoiseOptions& options() const { return opt_; }
  /// The factor on every sigma of the model (CornerNoiseOptions::scale, or its online measurement).
  double scale() const { return scale_; }
  void setScale(double scale) { scale_ = scale; }
  /// What a single-tag PnP leaves as residual sigma per coordinate at scale 1, without blur (white: sigma_px;
  /// gauss_markov: pnp_residual_px) [px].
  double pnpResidualSigma() const { return gaussMarkov() ? opt_.pnp_residual_px : sigma_px_; }

  /// White covariance of a view with mode basis Q (unused by the white model) at body rate `rate` [rad/s], of a
  /// tag `side_px` wide in the image (tagSidePx; the default: a large tag, no small-tag term) [px^2].
  Eigen::Matrix<double, 8, 8> whiteCovariance(const Eigen::Matrix<double, 8, 6>& Q, double rate = 0.0,
                                              double side_px = kLargeTag) const;
  /// Stationary sigma of tag offset j (0..5) of a tag `side_px` wide in the image (the scale offset, j = 2, grows
  /// for small tags) / of shared offset j (0..2) [px].
  double tagSigma(int j, double side_px = kLargeTag) const;
  double sharedSigma(int j) const { return scale_ * opt_.shared_sigma_px[static_cast<size_t>(j)]; }
  /// Decay of tag offset j / shared offset j over dt [s]: phi = exp(-dt / T).
  double tagDecay(int j, double dt) const;
  double sharedDecay(int j, double dt) const;
  /// The corner sigma one isolated view implies: the RMS over the 8 coordinates of white plus stationary tag
  /// offset variance, with the blur term at `rate` [rad/s] and the small-tag term at `side_px` [px] (the white
  /// model: sigma_px and blur). Used by PnP and the new-tag tests.
  double singleViewSigma(double rate = 0.0, double side_px = kLargeTag) const;
  /// The small-tag factor g of a view `side_px` wide (0 for the white model) [-].
  double smallTagFactor(double side_px) const;
  /// What a single-tag PnP of a view `side_px` wide leaves as residual sigma per coordinate, over
  /// pnpResidualSigma() [-]: the small tag's white part adds to it (its scale part the PnP absorbs).
  double pnpResidualFactor(double side_px) const;

  static constexpr double kLargeTag = std::numeric_limits<double>::infinity();

 private:
  CornerNoiseOptions opt_;
  double sigma_px_;
  double px_per_radps_;
  double scale_;
};

/// The corner noise the detector delivers, measured online without the filter's state. A single tag's PnP fits 6
/// pose parameters to 8 corner coordinates and leaves 2 degrees of freedom: its residual sum of squares is
/// sigma^2 chi2_2 for corners with white per-coordinate noise sigma in the two non-rigid modes. The estimate is the
/// median over the last `window` views divided by the median of chi2_2 (2 ln 2), so a misdetected quad moves it
/// little.
class CornerNoiseMeter {
 public:
  explicit CornerNoiseMeter(size_t window = 200) : window_(window) {}
  /// One view's PnP residual sum of squares over its 4 corners [px^2].
  void add(double rss_px2);
  /// Views measured so far (all of them, not only the window's).
  long views() const { return views_; }
  /// The per-coordinate sigma of the window's views [px]; 0 before the first view.
  double sigmaPx() const;

 private:
  size_t window_;
  std::vector<double> rss_;  ///< ring buffer of the last window_ views
  size_t next_ = 0;
  long views_ = 0;
};

}  // namespace tagvio::ekf
