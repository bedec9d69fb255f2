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
/// Between frames each offset decays as x <- phi x, phi = exp(-dt / T), with process noise (1 - phi^2) sigma^2, so
/// its stationary sigma is sigma. The values come from a calibration on renders (eval::fitCornerNoiseModel).
#include <array>
#include <string>

#include <Eigen/Core>

#include "tagvio/frontend/corner_prediction.hpp"

namespace tagvio::ekf {

/// Options of the corner-noise model (YAML `filter: corner_noise:`).
struct CornerNoiseOptions {
  enum class Model { White, GaussMarkov };
  Model model = Model::White;
  /// White part per mode group [px, per mode coordinate]: shift/scale, rotation, non-rigid.
  std::array<double, 3> white_px{{0.0, 0.0, 0.0}};
  /// Each tag's own offsets: stationary sigma [px] and correlation time [s] of shift u, shift v, scale, rotation.
  std::array<double, 4> tag_sigma_px{{0.0, 0.0, 0.0, 0.0}};
  std::array<double, 4> tag_time_s{{0.0, 0.0, 0.0, 0.0}};
  /// The offsets shared by the tags of a frame: sigma [px] and time [s] of shift u, shift v, scale.
  std::array<double, 3> shared_sigma_px{{0.0, 0.0, 0.0}};
  std::array<double, 3> shared_time_s{{0.0, 0.0, 0.0}};

  bool gaussMarkov() const { return model == Model::GaussMarkov; }
};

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
      : opt_(options), sigma_px_(sigma_px), px_per_radps_(px_per_radps) {}

  bool gaussMarkov() const { return opt_.gaussMarkov(); }
  const CornerNoiseOptions& options() const { return opt_; }

  /// White covariance of a view with mode basis Q (unused by the white model) at body rate `rate` [rad/s] [px^2].
  Eigen::Matrix<double, 8, 8> whiteCovariance(const Eigen::Matrix<double, 8, 6>& Q, double rate = 0.0) const;
  /// Stationary sigma of tag offset j (0..5) / shared offset j (0..2) [px].
  double tagSigma(int j) const { return opt_.tag_sigma_px[static_cast<size_t>(j < 3 ? j : 3)]; }
  double sharedSigma(int j) const { return opt_.shared_sigma_px[static_cast<size_t>(j)]; }
  /// Decay of tag offset j / shared offset j over dt [s]: phi = exp(-dt / T).
  double tagDecay(int j, double dt) const;
  double sharedDecay(int j, double dt) const;
  /// The corner sigma one isolated view implies: the RMS over the 8 coordinates of white plus stationary tag
  /// offset variance, with the blur term at `rate` [rad/s] [px] (the white model: sigma_px and blur). Used by PnP
  /// and the new-tag tests.
  double singleViewSigma(double rate = 0.0) const;

 private:
  CornerNoiseOptions opt_;
  double sigma_px_;
  double px_per_radps_;
};

}  // namespace tagvio::ekf
