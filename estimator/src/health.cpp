// What a run's evidence says about its settings (health.hpp).
#include "tagvio/health.hpp"

#include <algorithm>
#include <cstdarg>
#include <cstdio>
#include <cmath>
#include <deque>
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <Eigen/SVD>

#include "tagvio/pipeline.hpp"

namespace tagvio {
namespace {
constexpr double kMaxViewGapS = 0.15;     // consecutive views of a tag further apart make no rate
constexpr double kMaxRateRadps = 10.0;    // a faster vision rate is a flip between the planar solutions
constexpr double kSystematicRateRadps = 0.002;  // vision's slowly varying rate error (RateLagMeter::result)
constexpr double kSystematicPositionM = 0.0003;  // PnP's slowly varying position error (SizeScaleMeter::result)
constexpr double kRateBaselineS = 0.4;    // a rate between views at most this far apart (the oldest of them)
constexpr double kScanStepS = 0.001;
constexpr long kMinPairs = 50;
constexpr double kMinRateRmsRadps = 0.2;
constexpr double kRefitRotationDeg = 5.0;  // a calibration rotation this far from the rates' fit: read the lag with the fit

Vec3 rotationLog(const Mat3& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

// of a view's planar PnP solutions (their R_cam_tag), the one closest in rotation to the previous view's
size_t closestTo(const Mat3& R_prev, const std::vector<Mat3>& R_cam_tag) {
  size_t pick = 0;
  double best = std::numeric_limits<double>::infinity();
  for (size_t j = 0; j < R_cam_tag.size(); ++j) {
    const double a = rotationLog(R_prev * R_cam_tag[j].transpose()).norm();
    if (a < best) {
      best = a;
      pick = j;
    }
  }
  return pick;
}

// y at t, linear between the samples (t_k, y_k), held beyond them
Vec3 interpolate(const std::vector<double>& ts, const std::vector<Vec3>& ys, double t) {
  const auto hi = std::upper_bound(ts.begin(), ts.end(), t);
  if (hi == ts.begin()) return ys.front();
  if (hi == ts.end()) return ys.back();
  const size_t k = static_cast<size_t>(hi - ts.begin());
  const double a = (t - ts[k - 1]) / (ts[k] - ts[k - 1]);
  return (1.0 - a) * ys[k - 1] + a * ys[k];
}
}  // namespace

RateLagMeter::RateLagMeter(const Mat3& R_imu_cam, double max_lag_s, double max_seconds)
    : R_imu_cam_(R_imu_cam), max_lag_s_(max_lag_s), max_seconds_(max_seconds) {}

void RateLagMeter::addGyro(int64_t t_ns, const Vec3& gyro) {
  if (t_first_ns_ < 0) t_first_ns_ = t_ns;
  const double t = static_cast<double>(t_ns - t_first_ns_) * 1e-9;
  if (t > max_seconds_ + 2.0 * max_lag_s_ || !gyro.allFinite()) return;
  if (!gyro_t_.empty() && !(t > gyro_t_.back())) return;
  // trapezoid between samples
  Vec3 I = Vec3::Zero();
  if (!gyro_t_.empty()) I = gyro_int_.back() + 0.5 * (gyro + last_gyro_) * (t - gyro_t_.back());
  last_gyro_ = gyro;
  gyro_w_.push_back(gyro);
  gyro_t_.push_back(t);
  gyro_int_.push_back(I);
}

void RateLagMeter::addView(int64_t t_ns, int id, const std::vector<Mat3>& R_cam_tag) {
  if (t_first_ns_ < 0 || R_cam_tag.empty()) return;
  if (static_cast<double>(t_ns - t_first_ns_) * 1e-9 > max_seconds_) return;
  std::deque<std::pair<int64_t, Mat3>>& h = history_[id];
  if (!h.empty() && (t_ns <= h.back().first || static_cast<double>(t_ns - h.back().first) * 1e-9 > kMaxViewGapS))
    h.clear();
  const size_t pick = h.empty() ? 0 : closestTo(h.back().second, R_cam_tag);
  // the rate against the view about kRateBaselineS earlier (a longer baseline than one frame: the attitudes'
  // noise divided by more time): Exp(w dt) = R_cam_tag(t0) R_cam_tag(t1)^T
  const Mat3& R1 = R_cam_tag[pick];
  const std::pair<int64_t, Mat3>* base = nullptr;
  for (const auto& v : h)
    if (static_cast<double>(t_ns - v.first) * 1e-9 <= kRateBaselineS) {
      base = &v;
      break;
    }
  if (base) {
    const double dt = static_cast<double>(t_ns - base->first) * 1e-9;
    const Vec3 w_cam = rotationLog(base->second * R1.transpose()) / dt;
    if (w_cam.norm() < kMaxRateRadps) rates_.push_back({base->first, t_ns, R_imu_cam_ * w_cam});
  }
  h.emplace_back(t_ns, R1);
  while (!h.empty() && static_cast<double>(t_ns - h.front().first) * 1e-9 > kRateBaselineS) h.pop_front();
}

Vec3 RateLagMeter::integral(double t) const { return interpolate(gyro_t_, gyro_int_, t); }

Vec3 RateLagMeter::rate(double t) const { return interpolate(gyro_t_, gyro_w_, t); }

std::pair<double, double> RateLagMeter::pairTimes(const Rate& r, double lag) const {
  return {static_cast<double>(r.t0_ns - t_first_ns_) * 1e-9 + lag,
          static_cast<double>(r.t1_ns - t_first_ns_) * 1e-9 + lag};
}

Vec3 RateLagMeter::gyroMean(const Rate& r, double lag) const {
  const auto [t0, t1] = pairTimes(r, lag);
  return (integral(t1) - integral(t0)) / (t1 - t0);
}

double RateLagMeter::cost(double lag, const std::vector<char>& use, const Mat3& correction,
                          std::vector<double>* residuals) const {
  std::vector<Vec3> d(rates_.size(), Vec3::Zero());
  Vec3 mean = Vec3::Zero();
  long n = 0;
  for (size_t i = 0; i < rates_.size(); ++i) {
    if (!use[i]) continue;
    d[i] = gyroMean(rates_[i], lag) - correction * rates_[i].w_imu;
    mean += d[i];
    ++n;
  }
  if (n == 0) return 0.0;
  mean /= static_cast<double>(n);  // the gyro bias
  double c = 0.0;
  if (residuals) residuals->assign(rates_.size(), 0.0);
  for (size_t i = 0; i < rates_.size(); ++i) {
    if (!use[i]) continue;
    const double e = (d[i] - mean).squaredNorm();
    c += e;
    if (residuals) (*residuals)[i] = std::sqrt(e);
  }
  return c;
}

bool RateLagMeter::fitRotation(double lag, const std::vector<char>& use, Mat3* R_fit) const {
  // gyro mean g_i ~ R w_cam_i + bias, w_cam_i = R_calib^T w_imu_i: Kabsch on the pairs with their means removed
  std::vector<Vec3> g, w;
  Vec3 g_mean = Vec3::Zero(), w_mean = Vec3::Zero();
  for (size_t i = 0; i < rates_.size(); ++i) {
    if (!use[i]) continue;
    g.push_back(gyroMean(rates_[i], lag));
    w.push_back(R_imu_cam_.transpose() * rates_[i].w_imu);
    g_mean += g.back();
    w_mean += w.back();
  }
  if (g.size() < static_cast<size_t>(kMinPairs)) return false;
  g_mean /= static_cast<double>(g.size());
  w_mean /= static_cast<double>(w.size());
  Mat3 M = Mat3::Zero();
  for (size_t i = 0; i < g.size(); ++i) M += (g[i] - g_mean) * (w[i] - w_mean).transpose();
  const Eigen::JacobiSVD<Mat3> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  if (!(svd.singularValues()(0) > 0.0) || svd.singularValues()(1) < 0.1 * svd.singularValues()(0)) return false;
  Mat3 D = Mat3::Identity();
  D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1.0 : 1.0;
  *R_fit = svd.matrixU() * D * svd.matrixV().transpose();
  return true;
}

RateLagMeter::Result RateLagMeter::result() const {
  Result res;
  if (gyro_t_.size() < 2) return res;
  // the pairs inside the gyro's span at every scanned lag
  std::vector<char> use(rates_.size(), 0);
  double rate2 = 0.0;
  long n = 0;
  for (size_t i = 0; i < rates_.size(); ++i) {
    const auto [t0, t1] = pairTimes(rates_[i], 0.0);
    if (t0 - max_lag_s_ < gyro_t_.front() || t1 + max_lag_s_ > gyro_t_.back()) continue;
    use[i] = 1;
    rate2 += rates_[i].w_imu.squaredNorm();
    ++n;
  }
  if (n < kMinPairs || std::sqrt(rate2 / static_cast<double>(n)) < kMinRateRmsRadps) return res;
  // a calibration rotation far off (beyond kRefitRotationDeg) turns vision's rates away from the gyro's, and the
  // lag read from them means nothing: the lag is then read from rates turned by their own fit at lag 0
  Mat3 C = Mat3::Identity();
  Mat3 R0;
  if (fitRotation(0.0, use, &R0) &&
      rotationLog(R_imu_cam_.transpose() * R0).norm() > kRefitRotationDeg * M_PI / 180.0)
    C = R0 * R_imu_cam_.transpose();
  const int steps = static_cast<int>(std::lround(max_lag_s_ / kScanStepS));
  auto scan = [&](const std::vector<char>& u, double* c_best) {
    int best = 0;
    *c_best = std::numeric_limits<double>::infinity();
    for (int k = -steps; k <= steps; ++k) {
      const double c = cost(k * kScanStepS, u, C);
      if (c < *c_best) {
        *c_best = c;
        best = k;
      }
    }
    return best;
  };
  double c0 = 0.0;
  int k = scan(use, &c0);
  // pairs far off at that lag (a misread attitude, a view through motion blur) out, then the scan again
  std::vector<double> r;
  cost(k * kScanStepS, use, C, &r);
  std::vector<double> used_r;
  for (size_t i = 0; i < r.size(); ++i)
    if (use[i]) used_r.push_back(r[i]);
  std::nth_element(used_r.begin(), used_r.begin() + static_cast<long>(used_r.size() / 2), used_r.end());
  const double med = used_r[used_r.size() / 2];
  n = 0;
  for (size_t i = 0; i < r.size(); ++i) {
    if (use[i] && r[i] > 5.0 * med) use[i] = 0;
    n += use[i];
  }
  if (n < kMinPairs) return res;
  k = scan(use, &c0);
  // parabola through the minimum and its neighbours: C(l) = C0 + a (l - l*)^2
  const double h = kScanStepS, lag_k = k * h;
  const double cm = cost(lag_k - h, use, C), cp = cost(lag_k + h, use, C);
  const double curv = (cp - 2.0 * c0 + cm) / (h * h);  // = 2 a
  double lag = lag_k;
  if (curv > 0.0) lag = lag_k - 0.5 * h * (cp - cm) / (cp - 2.0 * c0 + cm);
  res.valid = true;
  res.lag_s = lag;
  res.pairs = n;
  const double c_min = cost(lag, use, C);
  res.residual_radps = std::sqrt(c_min / static_cast<double>(n));
  // var(lag) = sigma_r^2 / a, sigma_r^2 per component from the residual (3 n values, 4 fitted); x2 in variance for
  // the pairs' correlation (each view is in two pairs, the tags of a frame share its motion)
  const double s2 = c_min / static_cast<double>(3 * n - 4);
  const double sigma_noise = curv > 0.0 ? std::sqrt(2.0 * s2 / (0.5 * curv)) : max_lag_s_;
  // the excitation: RMS over the pairs of d(gyro mean)/d(lag) = (w(t1) - w(t0)) / (t1 - t0), its mean removed (a
  // constant one is the bias's); vision's rates carry slowly varying errors of their own (an attitude bias that
  // follows the viewing angle), which do not average away: kSystematicRateRadps over the excitation
  Vec3 J_mean = Vec3::Zero();
  std::vector<Vec3> J;
  for (size_t i = 0; i < rates_.size(); ++i) {
    if (!use[i]) continue;
    const auto [t0, t1] = pairTimes(rates_[i], lag);
    J.push_back((rate(t1) - rate(t0)) / (t1 - t0));
    J_mean += J.back();
  }
  J_mean /= static_cast<double>(J.size());
  double j2 = 0.0;
  for (const Vec3& j : J) j2 += (j - J_mean).squaredNorm();
  res.excitation_radps2 = std::sqrt(j2 / static_cast<double>(J.size()));
  const double sigma_sys = res.excitation_radps2 > 0.0 ? kSystematicRateRadps / res.excitation_radps2 : max_lag_s_;
  res.sigma_s = std::sqrt(sigma_noise * sigma_noise + sigma_sys * sigma_sys);

  // the rotation from the same pairs at the lag
  res.rotation_valid = fitRotation(lag, use, &res.R_imu_cam_fit);
  if (res.rotation_valid)
    res.rotation_error_deg = rotationLog(R_imu_cam_.transpose() * res.R_imu_cam_fit).norm() * 180.0 / M_PI;
  return res;
}

SizeScaleMeter::SizeScaleMeter(const Pose& T_imu_cam, double max_seconds)
    : T_imu_cam_(T_imu_cam), max_seconds_(max_seconds) {}

void SizeScaleMeter::addImu(int64_t t_ns, const Vec3& gyro, const Vec3& accel) {
  if (t_first_ns_ < 0) t_first_ns_ = t_ns;
  if (static_cast<double>(t_ns - t_first_ns_) * 1e-9 > max_seconds_ + 1.0) return;
  if (!gyro.allFinite() || !accel.allFinite() || (!imu_t_.empty() && t_ns <= imu_t_.back())) return;
  imu_t_.push_back(t_ns);
  imu_w_.push_back(gyro);
  imu_a_.push_back(accel);
}

void SizeScaleMeter::addView(int64_t t_ns, int id, const std::vector<Pose>& T_cam_tag) {
  if (t_first_ns_ < 0 || T_cam_tag.empty()) return;
  if (static_cast<double>(t_ns - t_first_ns_) * 1e-9 > max_seconds_) return;
  std::vector<View>& v = views_[id];
  size_t pick = 0;
  if (!v.empty() && static_cast<double>(t_ns - v.back().t_ns) * 1e-9 <= kMaxViewGapS) {
    std::vector<Mat3> R;
    for (const Pose& T : T_cam_tag) R.push_back(T.R());
    pick = closestTo(v.back().T_tag_cam.R().transpose(), R);
  }
  v.push_back({t_ns, T_cam_tag[pick].inverse()});
}

SizeScaleMeter::Result SizeScaleMeter::result() const {
  constexpr size_t kWindow = 40, kMinWindowViews = 20;
  constexpr int kMinWindows = 3;
  Result res;
  if (imu_t_.size() < 2 || views_.empty()) return res;
  const int64_t lag_ns = std::llround(lag_s_ * 1e9);
  const Mat3 R_cam_imu = T_imu_cam_.R().transpose();
  const Vec3 p_cam_imu = -(R_cam_imu * T_imu_cam_.p);
  // per window (up to kWindow consecutive views of one tag, inside the IMU's span) its rows
  //   p_j - p_i = (1/s) (R_i alpha_ij - (c_j - c_i)) + (g/s) T^2 / 2 + (v/s) T,
  // with its own gravity and velocity: an error of the window's start attitude R_i times gravity's share of
  // alpha grows as T^2 / 2 like gravity and goes into it. 1/s is the one shared unknown: the windows' own six
  // are eliminated (Schur complement), N = sum a^T (I - L (L^T L)^-1 L^T) a.
  struct Window {
    Eigen::MatrixXd A;  // columns: 1/s, then g/s (3), v/s (3)
    Eigen::VectorXd b;
  };
  std::vector<Window> windows;
  for (const auto& [id, v] : views_) {
    for (size_t i = 0; i < v.size();) {
      size_t j = i + 1;
      while (j < v.size() && j - i < kWindow && static_cast<double>(v[j].t_ns - v[j - 1].t_ns) * 1e-9 <= kMaxViewGapS)
        ++j;
      const size_t i0 = i, i1 = j;
      i = j;
      if (i1 - i0 < kMinWindowViews || v[i0].t_ns + lag_ns < imu_t_.front() || v[i1 - 1].t_ns + lag_ns > imu_t_.back())
        continue;
      Window w;
      w.A = Eigen::MatrixXd::Zero(3 * static_cast<int>(i1 - i0 - 1), 7);
      w.b = Eigen::VectorXd::Zero(w.A.rows());
      const int64_t t0 = v[i0].t_ns + lag_ns;
      const Mat3 R_i = v[i0].T_tag_cam.R() * R_cam_imu;  // R_tag_imu at the window's start
      const Vec3 c_i = v[i0].T_tag_cam.R() * p_cam_imu;
      // preintegration from t0 in the IMU frame at t0: dR, alpha = double integral of dR a
      size_t k = static_cast<size_t>(std::upper_bound(imu_t_.begin(), imu_t_.end(), t0) - imu_t_.begin()) - 1;
      Mat3 dR = Mat3::Identity();
      Vec3 alpha = Vec3::Zero(), vel = Vec3::Zero();
      int64_t t = t0;
      for (size_t jj = i0 + 1; jj < i1; ++jj) {
        const int64_t tj = v[jj].t_ns + lag_ns;
        while (t < tj) {
          const int64_t t_next = std::min(tj, k + 1 < imu_t_.size() ? imu_t_[k + 1] : tj);
          const double dt = static_cast<double>(t_next - t) * 1e-9;
          const Vec3 a = dR * imu_a_[k];
          alpha += vel * dt + 0.5 * a * dt * dt;
          vel += a * dt;
          dR = dR * expSO3(imu_w_[k] * dt);
          t = t_next;
          if (k + 1 < imu_t_.size() && t >= imu_t_[k + 1]) ++k;
        }
        const double T = static_cast<double>(tj - t0) * 1e-9;
        const int r = 3 * static_cast<int>(jj - i0 - 1);
        w.A.block<3, 1>(r, 0) = R_i * alpha - (v[jj].T_tag_cam.R() * p_cam_imu - c_i);
        w.A.block<3, 3>(r, 1) = 0.5 * T * T * Mat3::Identity();
        w.A.block<3, 3>(r, 4) = T * Mat3::Identity();
        w.b.segment<3>(r) = v[jj].T_tag_cam.p - v[i0].T_tag_cam.p;
        ++res.views;
      }
      windows.push_back(std::move(w));
    }
  }
  if (static_cast<int>(windows.size()) < kMinWindows) return res;
  // the windows' own unknowns eliminated: the reduced normal equation of x0 = 1/s
  double N = 0.0, y = 0.0;
  long rows = 0;
  std::vector<Eigen::MatrixXd> proj;  // I - L (L^T L)^-1 L^T per window
  for (const Window& w : windows) {
    const Eigen::MatrixXd L = w.A.rightCols(6);
    const Eigen::MatrixXd P =
        Eigen::MatrixXd::Identity(L.rows(), L.rows()) - L * (L.transpose() * L).ldlt().solve(L.transpose());
    const Eigen::VectorXd a = w.A.col(0);
    N += a.dot(P * a);
    y += a.dot(P * w.b);
    rows += w.A.rows();
    proj.push_back(P);
  }
  if (!(N > 0.0)) return res;
  const double x0 = y / N;
  double ssr = 0.0;
  for (size_t i = 0; i < windows.size(); ++i) {
    const Eigen::VectorXd e = proj[i] * (windows[i].b - x0 * windows[i].A.col(0));
    ssr += e.squaredNorm();
  }
  const long dof = rows - 1 - 6 * static_cast<long>(windows.size());
  if (!(x0 > 0.0) || dof <= 0) return res;
  const double s2 = ssr / static_cast<double>(dof);
  res.scale = 1.0 / x0;
  // x2 in variance: the views of a window share its start, so its rows are correlated; and the PnP positions carry
  // slowly varying errors of their own (a bias that follows the viewing angle), which do not average away:
  // kSystematicPositionM over the excitation, the RMS of the motion the windows' own unknowns do not explain
  res.excitation_m = std::sqrt(N / static_cast<double>(rows));
  const double sigma_noise = std::sqrt(2.0 * s2 / N);
  const double sigma_sys = kSystematicPositionM / res.excitation_m;
  res.sigma = std::sqrt(sigma_noise * sigma_noise + sigma_sys * sigma_sys) * res.scale * res.scale;
  res.id = views_.begin()->first;
  for (const auto& [id, v] : views_)
    if (v.size() > views_.at(res.id).size()) res.id = id;
  res.valid = std::isfinite(res.scale) && res.sigma < 0.1;
  return res;
}

namespace {
// health limits: a few percent of gated updates, re-initialisations per thousand updates, the NIS of a fixed
// corner-noise scale within a factor 2 of its dimension, a lag of the images beyond 3 ms and 4 sigma, a tag-size
// scale beyond 3 % and 4 sigma, a camera-IMU rotation beyond 1 deg and 3 sigma, the IMU's white noise a factor 3
// off the configured (the real VI-Sensor's ADIS16448 reads 1.06 (gyro) and 1.2 (accel) times its calibration)
constexpr double kGatedFractionLimit = 0.05;
constexpr double kImuNoiseFactorLimit = 3.0;
constexpr double kReinitPerThousandLimit = 2.0;
constexpr double kNisFactorLimit = 2.0;
constexpr double kLagLimitS = 0.003, kLagLimitSigmas = 4.0;
constexpr double kSizeScaleLimit = 0.03, kSizeScaleSigmas = 4.0;
constexpr double kExtrinsicWarnDeg = 1.0;

std::string formatted(const char* fmt, ...) __attribute__((format(printf, 1, 2)));
std::string formatted(const char* fmt, ...) {
  char b[1024];
  va_list ap;
  va_start(ap, fmt);
  std::vsnprintf(b, sizeof b, fmt, ap);
  va_end(ap);
  return b;
}

}  // namespace

void ImuNoiseMeter::add(int64_t t_ns, const Vec3& gyro, const Vec3& accel) {
  if (t_first_ns_ < 0) t_first_ns_ = t_ns;
  if (static_cast<double>(t_ns - t_first_ns_) * 1e-9 > max_seconds_) return;
  if (t_ns_[1] >= 0) {
    const double a = static_cast<double>(t_ns - t_ns_[0]), b = static_cast<double>(t_ns_[0] - t_ns_[1]);
    if (a > 0 && b > 0 && std::abs(a - b) <= 0.05 * b) {  // evenly spaced: no gap, no jitter
      d2_gyro_.push_back(gyro - 2.0 * gyro_[0] + gyro_[1]);
      d2_accel_.push_back(accel - 2.0 * accel_[0] + accel_[1]);
      spacing_s_.push_back(0.5 * (a + b) * 1e-9);
    }
  }
  t_ns_[1] = t_ns_[0];
  gyro_[1] = gyro_[0];
  accel_[1] = accel_[0];
  t_ns_[0] = t_ns;
  gyro_[0] = gyro;
  accel_[0] = accel;
}

ImuNoiseMeter::Result ImuNoiseMeter::result() const {
  Result r;
  r.samples = static_cast<long>(spacing_s_.size());
  if (r.samples < 1000) return r;
  auto median = [](std::vector<double> v) {
    const size_t m = v.size() / 2;
    std::nth_element(v.begin(), v.begin() + static_cast<long>(m), v.end());
    return v[m];
  };
  const double dt = median(spacing_s_);
  // per axis: 1.4826 MAD of the second differences, over sqrt(6), times sqrt(dt); the median axis
  auto density = [&](const std::vector<Vec3>& d2) {
    std::vector<double> axes;
    for (int k = 0; k < 3; ++k) {
      std::vector<double> v(d2.size());
      for (size_t i = 0; i < d2.size(); ++i) v[i] = d2[i](k);
      const double m = median(v);
      for (double& x : v) x = std::abs(x - m);
      axes.push_back(1.4826 * median(v) / std::sqrt(6.0) * std::sqrt(dt));
    }
    return median(axes);
  };
  r.gyro_density = density(d2_gyro_);
  r.accel_density = density(d2_accel_);
  r.valid = r.gyro_density > 0 && r.accel_density > 0;
  return r;
}

std::vector<HealthCheck> healthChecks(const RunResult& r, const RunOptions& o, size_t probed,
                                      const std::pair<std::string, long>& probe, const Calibration& calib) {
  std::vector<HealthCheck> h;
  const FilterCounters& c = r.counters;
  const long attempts = c.updates_accepted + c.outliers_gated;
  if (attempts > 0) {
    HealthCheck g{"gated_fraction", static_cast<double>(c.outliers_gated) / static_cast<double>(attempts),
                  kGatedFractionLimit, true, "", true};
    g.ok = g.value <= g.limit;
    if (!g.ok)
      g.warning = formatted(
          "WARNING: %.1f %% of the tag updates were gated as outliers (health limit %.0f %%): the corners disagree "
          "with the model by more than their noise. Check the tag sizes (filter tags.default_size, tags.sizes), the "
          "camera-IMU calibration (T_imu_cam, timeshift_cam_imu) and that the tags are fixed; `tagvio validate` on "
          "a board recording measures the corner noise",
          100.0 * g.value, 100.0 * g.limit);
    h.push_back(g);
    HealthCheck ri{"reinitialisations_per_1000_updates",
                   1000.0 * static_cast<double>(c.reinitialisations) / static_cast<double>(attempts),
                   kReinitPerThousandLimit, true, "", true};
    ri.ok = ri.value <= ri.limit;
    if (!ri.ok)
      ri.warning = formatted(
          "WARNING: %ld tag re-initialisations in %ld updates (health limit %.0f per 1000): the tags are outvoted "
          "again and again. Check the tag sizes (filter tags.default_size, tags.sizes), the camera-IMU rotation "
          "(T_imu_cam) and the IMU noise (imu.noise_scale, the calibration's imu.yaml)",
          c.reinitialisations, attempts, ri.limit);
    h.push_back(ri);
  }
  if (r.nis_count > 0) {
    HealthCheck n{"nis", r.meanNis(), 8.0 * kNisFactorLimit, true, "", true};
    // with corner_noise.scale auto the scale is set by the NIS itself: the check is for a fixed scale
    const bool fixed = !o.filter.corner_noise.estimate_scale;
    n.ok = !fixed || (n.value <= 8.0 * kNisFactorLimit && n.value >= 8.0 / kNisFactorLimit);
    if (!n.ok)
      n.warning = formatted(
          "WARNING: mean NIS %.2f per 8-row tag update, expected 8 (health limits [%.0f, %.0f]) with the corner noise "
          "fixed: set filter corner_noise.scale: auto, or measure update.sigma_px with `tagvio validate` on a board "
          "recording",
          n.value, 8.0 / kNisFactorLimit, 8.0 * kNisFactorLimit);
    h.push_back(n);
  }
  if (r.time_lag.valid) {
    const double lim = std::max(kLagLimitS, kLagLimitSigmas * r.time_lag.sigma_s);
    HealthCheck l{"time_lag_s", r.time_lag.lag_s, lim, true, "", false};
    l.ok = std::abs(l.value) <= lim;
    if (!l.ok)
      l.warning = formatted(
          "WARNING: the images lag their stamps by %.1f +- %.1f ms against the gyro (vision vs gyro rotation rates): "
          "set timeshift_cam_imu to %.4f s in the calibration (now %.4f s), or estimate it online (filter "
          "time_offset.estimate: true with startup.window_s: 0.5)",
          1e3 * r.time_lag.lag_s, 1e3 * r.time_lag.sigma_s, calib.timeshift_cam_imu + r.time_lag.lag_s,
          calib.timeshift_cam_imu);
    h.push_back(l);
  }
  if (r.size_scale.valid) {
    const double lim = std::max(kSizeScaleLimit, kSizeScaleSigmas * r.size_scale.sigma);
    HealthCheck z{"tag_size_scale", r.size_scale.scale, lim, true, "", false};
    z.ok = std::abs(z.value - 1.0) <= lim;
    if (!z.ok) {
      const int id = r.size_scale.id;
      z.warning = formatted(
          "WARNING: the IMU puts the tags at %.3f +- %.3f times their configured size (tag %d: %.4f m for the "
          "configured %.4f m): check filter tags.default_size and tags.sizes (the outer edge of the black border), "
          "or let the filter estimate the size (filter tag_size.estimate: true)",
          r.size_scale.scale, r.size_scale.sigma, id, r.size_scale.scale * o.filter.tags.sizeOf(id),
          o.filter.tags.sizeOf(id));
    }
    h.push_back(z);
  }
  if (r.extrinsic_rotation_deg >= 0) {
    HealthCheck e{"camera_imu_rotation_deg", r.extrinsic_rotation_deg, kExtrinsicWarnDeg, true, "", false};
    e.ok = !(r.extrinsic_rotation_deg > kExtrinsicWarnDeg &&
             r.extrinsic_rotation_deg > 3.0 * r.extrinsic_rotation_sigma_deg);
    if (!e.ok) {
      e.warning = formatted(
          "WARNING: the data put the camera-IMU rotation %.2f +- %.2f deg from the calibration's (T_imu_cam): check "
          "the calibration, or estimate it online (filter extrinsics.estimate: true)",
          r.extrinsic_rotation_deg, r.extrinsic_rotation_sigma_deg);
      // the online check's prior on T_imu_cam holds a large error back; vision's rates against the gyro's do not
      if (r.time_lag.rotation_valid && r.time_lag.rotation_error_deg > r.extrinsic_rotation_deg) {
        const Eigen::Quaterniond q(r.time_lag.R_imu_cam_fit);
        e.warning += formatted(
            "; vision's rotation rates against the gyro's put it %.1f deg off, at R_imu_cam = q_wxyz [%.4f %.4f %.4f "
            "%.4f]",
            r.time_lag.rotation_error_deg, q.w(), q.x(), q.y(), q.z());
      }
    }
    h.push_back(e);
  }
  if (r.imu_noise.valid) {
    // the samples' own noise against the calibration's densities times imu.noise_scale, by the factor it is off
    const double scale = o.filter.imu.noise_scale;
    const double fg = r.imu_noise.gyro_density / (scale * calib.imu.gyro_noise);
    const double fa = r.imu_noise.accel_density / (scale * calib.imu.accel_noise);
    const double worst = std::abs(std::log(fg)) >= std::abs(std::log(fa)) ? fg : fa;
    HealthCheck m{"imu_noise_factor", worst, kImuNoiseFactorLimit, true, "", false};
    m.ok = worst <= kImuNoiseFactorLimit && worst >= 1.0 / kImuNoiseFactorLimit;
    if (!m.ok)
      m.warning = formatted(
          "WARNING: the IMU's samples are %s than configured: white noise %.3g rad/s/sqrt(Hz) (gyro) and %.3g "
          "m/s^2/sqrt(Hz) (accel) measured from their second differences, against %.3g and %.3g (the IMU "
          "calibration's noise densities times filter imu.noise_scale %g): set filter imu.noise_scale to about %.2g, "
          "or correct the densities in the IMU calibration (imu.yaml or sensor.yaml)%s",
          worst > 1.0 ? "noisier" : "quieter", r.imu_noise.gyro_density, r.imu_noise.accel_density,
          scale * calib.imu.gyro_noise, scale * calib.imu.accel_noise, scale, scale * std::sqrt(fg * fa),
          worst > 1.0 ? "" : " (unless the IMU low-pass filters its samples, which makes them look quieter)");
    h.push_back(m);
  }
  if (probed > 0 && c.detections == 0) {
    HealthCheck f{"other_family_detections", static_cast<double>(probe.second), 0.0, true, "", false};
    f.ok = probe.second == 0;
    if (!f.ok)
      f.warning = formatted(
          "WARNING: no tag of detector.family %s was detected, but family %s finds %ld tags in the first %zu images: "
          "set detector.family: %s (`tagvio detect --config` shows what a family finds)",
          o.detector.family.c_str(), probe.first.c_str(), probe.second, probed, probe.first.c_str());
    h.push_back(f);
  }
  return h;
}

}  // namespace tagvio
