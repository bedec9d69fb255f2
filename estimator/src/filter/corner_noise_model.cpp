// The filter's corner-noise model (corner_noise_model.hpp; docs/filter.md, "Corner noise").
#include "tagvio/filter/corner_noise_model.hpp"

#include <algorithm>
#include <cmath>

namespace tagvio::ekf {

std::string cornerNoiseModelName(CornerNoiseOptions::Model m) {
  return m == CornerNoiseOptions::Model::GaussMarkov ? "gauss_markov" : "white";
}

double tagSidePx(const std::array<Vec2, 4>& c) {
  double sum = 0.0;
  for (int i = 0; i < 4; ++i) sum += (c[static_cast<size_t>(i)] - c[static_cast<size_t>((i + 1) % 4)]).norm();
  return sum / 4.0;
}

double CornerNoiseModel::smallTagFactor(double side_px) const {
  if (!gaussMarkov() || !(side_px < kLargeTag)) return 0.0;
  return 1.0 / (1.0 + std::pow(std::max(side_px, 0.0) / opt_.small_tag_side_px, opt_.small_tag_exponent));
}

double CornerNoiseModel::pnpResidualFactor(double side_px) const {
  const double base = pnpResidualSigma(), g = smallTagFactor(side_px) * opt_.small_tag_white_px;
  return base > 0.0 ? std::sqrt(1.0 + g * g / (base * base)) : 1.0;
}

Eigen::Matrix<double, 8, 8> CornerNoiseModel::whiteCovariance(const Eigen::Matrix<double, 8, 6>& Q, double rate,
                                                              double side_px) const {
  using Mat8 = Eigen::Matrix<double, 8, 8>;
  const double blur2 = (px_per_radps_ * rate) * (px_per_radps_ * rate);
  const double k = scale_;
  if (!gaussMarkov()) return Mat8::Identity() * (k * k * sigma_px_ * sigma_px_ + blur2);
  // non-rigid sigma on all 8 directions, then the rigid groups moved to their own sigma
  const double ss = k * opt_.white_px[0], sr = k * opt_.white_px[1], sn = k * opt_.white_px[2];
  Mat8 R = Mat8::Identity() * (sn * sn);
  R += (ss * ss - sn * sn) * Q.leftCols<3>() * Q.leftCols<3>().transpose();
  R += (sr * sr - sn * sn) * Q.rightCols<3>() * Q.rightCols<3>().transpose();
  const double g = k * smallTagFactor(side_px);
  R.diagonal().array() += g * g * opt_.small_tag_white_px * opt_.small_tag_white_px;
  R.diagonal().array() += blur2;
  return R;
}

double CornerNoiseModel::tagSigma(int j, double side_px) const {
  const double base = scale_ * opt_.tag_sigma_px[static_cast<size_t>(j < 3 ? j : 3)];
  if (j != 2) return base;
  const double g = scale_ * smallTagFactor(side_px) * opt_.small_tag_scale_px;
  return std::sqrt(base * base + g * g);
}

double CornerNoiseModel::tagDecay(int j, double dt) const {
  return std::exp(-dt / opt_.tag_time_s[static_cast<size_t>(j < 3 ? j : 3)]);
}

double CornerNoiseModel::sharedDecay(int j, double dt) const {
  return std::exp(-dt / opt_.shared_time_s[static_cast<size_t>(j)]);
}

double CornerNoiseModel::singleViewSigma(double rate, double side_px) const {
  const double blur2 = (px_per_radps_ * rate) * (px_per_radps_ * rate);
  const double k = scale_;
  if (!gaussMarkov()) return std::sqrt(k * k * sigma_px_ * sigma_px_ + blur2);
  const double ss = k * opt_.white_px[0], sr = k * opt_.white_px[1], sn = k * opt_.white_px[2];
  double total = 3.0 * ss * ss + 3.0 * sr * sr + 2.0 * sn * sn;
  for (int j = 0; j < kTagOffsets; ++j) total += tagSigma(j, side_px) * tagSigma(j, side_px);
  const double g = k * smallTagFactor(side_px);
  total += 8.0 * g * g * opt_.small_tag_white_px * opt_.small_tag_white_px;
  return std::sqrt(total / 8.0 + blur2);
}

void CornerNoiseMeter::add(double rss_px2) {
  if (!std::isfinite(rss_px2) || rss_px2 < 0.0) return;
  ++views_;
  if (rss_.size() < window_) {
    rss_.push_back(rss_px2);
    return;
  }
  rss_[next_] = rss_px2;
  next_ = (next_ + 1) % window_;
}

double CornerNoiseMeter::sigmaPx() const {
  if (rss_.empty()) return 0.0;
  std::vector<double> v = rss_;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(mid), v.end());
  double median = v[mid];
  if (v.size() % 2 == 0) median = 0.5 * (median + *std::max_element(v.begin(), v.begin() + static_cast<long>(mid)));
  // the median of chi2_2 is 2 ln 2
  return std::sqrt(median / (2.0 * std::log(2.0)));
}

}  // namespace tagvio::ekf
