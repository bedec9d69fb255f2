// The filter's corner-noise model (corner_noise_model.hpp; docs/filter.md, "Corner noise").
#include "tagvio/filter/corner_noise_model.hpp"

#include <algorithm>
#include <cmath>

namespace tagvio::ekf {

std::string cornerNoiseModelName(CornerNoiseOptions::Model m) {
  return m == CornerNoiseOptions::Model::GaussMarkov ? "gauss_markov" : "white";
}

Eigen::Matrix<double, 8, 8> CornerNoiseModel::whiteCovariance(const Eigen::Matrix<double, 8, 6>& Q,
                                                              double rate) const {
  using Mat8 = Eigen::Matrix<double, 8, 8>;
  const double blur2 = (px_per_radps_ * rate) * (px_per_radps_ * rate);
  const double k = scale_;
  if (!gaussMarkov()) return Mat8::Identity() * (k * k * sigma_px_ * sigma_px_ + blur2);
  // non-rigid sigma on all 8 directions, then the rigid groups moved to their own sigma
  const double ss = k * opt_.white_px[0], sr = k * opt_.white_px[1], sn = k * opt_.white_px[2];
  Mat8 R = Mat8::Identity() * (sn * sn);
  R += (ss * ss - sn * sn) * Q.leftCols<3>() * Q.leftCols<3>().transpose();
  R += (sr * sr - sn * sn) * Q.rightCols<3>() * Q.rightCols<3>().transpose();
  R.diagonal().array() += blur2;
  return R;
}

double CornerNoiseModel::tagDecay(int j, double dt) const {
  return std::exp(-dt / opt_.tag_time_s[static_cast<size_t>(j < 3 ? j : 3)]);
}

double CornerNoiseModel::sharedDecay(int j, double dt) const {
  return std::exp(-dt / opt_.shared_time_s[static_cast<size_t>(j)]);
}

double CornerNoiseModel::singleViewSigma(double rate) const {
  const double blur2 = (px_per_radps_ * rate) * (px_per_radps_ * rate);
  const double k = scale_;
  if (!gaussMarkov()) return std::sqrt(k * k * sigma_px_ * sigma_px_ + blur2);
  const double ss = k * opt_.white_px[0], sr = k * opt_.white_px[1], sn = k * opt_.white_px[2];
  double total = 3.0 * ss * ss + 3.0 * sr * sr + 2.0 * sn * sn;
  for (int j = 0; j < kTagOffsets; ++j) total += tagSigma(j) * tagSigma(j);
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
