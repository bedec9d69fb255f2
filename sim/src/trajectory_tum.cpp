// TUM waypoint files fitted by an interpolating natural quintic spline (C4) per channel: position x, y, z and
// the quaternion components w, x, y, z (signs made continuous), the quaternion normalised on evaluation.
// The normalised quaternion passes through every waypoint exactly; derivatives follow on time jets.
#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <Eigen/SparseLU>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "tagvio/core/errors.hpp"
#include "tagvio/sim/trajectory.hpp"
#include "trajectory_jet.hpp"

namespace tagvio::sim {
namespace {

using detail::Jet;
using detail::JetMat3;
using detail::JetVec3;

// quintic hermite basis on s in [0, 1], coefficients of s^0..s^5, weights of
// y0, h y0', h^2 y0'', y1, h y1', h^2 y1''
constexpr double kBasis[6][6] = {
    {1, 0, 0, -10, 15, -6},        {0, 1, 0, -6, 8, -3},  {0, 0, 0.5, -1.5, 1.5, -0.5},
    {0, 0, 0, 10, -15, 6},         {0, 0, 0, -4, 7, -3},  {0, 0, 0, 0.5, -1, 0.5},
};

/// k-th derivative in s of basis function b at s
double basisDeriv(int b, int k, double s) {
  double out = 0.0;
  for (int j = k; j < 6; ++j) {
    double f = 1.0;
    for (int m = 0; m < k; ++m) f *= static_cast<double>(j - m);
    out += kBasis[b][j] * f * std::pow(s, j - k);
  }
  return out;
}

/// Interpolating natural quintic spline (y''' = y'''' = 0 at both ends), C4 inside, several channels sharing knots.
class QuinticSpline {
 public:
  QuinticSpline(std::vector<double> t, const Eigen::MatrixXd& y) : t_(std::move(t)), y_(y) {
    const int n = static_cast<int>(t_.size());
    const int m = static_cast<int>(y.cols());
    double H = (t_.back() - t_.front()) / (n - 1);  // scale of the unknowns and rows
    // unknowns per knot i: z1 = H y'_i (index 2i), z2 = H^2 y''_i (index 2i + 1)
    std::vector<Eigen::Triplet<double>> trip;
    Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(2 * n, m);
    int row = 0;
    // adds (H^k / h^k) * d^k/ds^k of segment seg at s to the current row
    auto addSegment = [&](int seg, double s, int k, double sign) {
      const double h = t_[static_cast<size_t>(seg + 1)] - t_[static_cast<size_t>(seg)];
      const double r = h / H;
      const double scale = sign * std::pow(H / h, k);
      const int i0 = seg, i1 = seg + 1;
      rhs.row(row) -= scale * basisDeriv(0, k, s) * y.row(i0);
      rhs.row(row) -= scale * basisDeriv(3, k, s) * y.row(i1);
      trip.emplace_back(row, 2 * i0, scale * basisDeriv(1, k, s) * r);
      trip.emplace_back(row, 2 * i0 + 1, scale * basisDeriv(2, k, s) * r * r);
      trip.emplace_back(row, 2 * i1, scale * basisDeriv(4, k, s) * r);
      trip.emplace_back(row, 2 * i1 + 1, scale * basisDeriv(5, k, s) * r * r);
    };
    // natural end conditions
    for (int k = 3; k <= 4; ++k) {
      addSegment(0, 0.0, k, 1.0);
      ++row;
      addSegment(n - 2, 1.0, k, 1.0);
      ++row;
    }
    // continuity of the third and fourth derivatives at interior knots
    for (int i = 1; i + 1 < n; ++i) {
      for (int k = 3; k <= 4; ++k) {
        addSegment(i - 1, 1.0, k, 1.0);
        addSegment(i, 0.0, k, -1.0);
        ++row;
      }
    }
    Eigen::SparseMatrix<double> A(2 * n, 2 * n);
    A.setFromTriplets(trip.begin(), trip.end());
    Eigen::SparseLU<Eigen::SparseMatrix<double>> lu;
    lu.compute(A);
    if (lu.info() != Eigen::Success) throw RuntimeFailure("quintic spline system is singular");
    const Eigen::MatrixXd z = lu.solve(rhs);
    if (lu.info() != Eigen::Success || !z.allFinite()) throw RuntimeFailure("quintic spline solve failed");
    d1_.resize(n, m);
    d2_.resize(n, m);
    for (int i = 0; i < n; ++i) {
      d1_.row(i) = z.row(2 * i) / H;
      d2_.row(i) = z.row(2 * i + 1) / (H * H);
    }
  }

  /// value and first three derivatives in t of channel c at t (t within the knot range)
  std::array<double, 4> eval(double t, int c) const {
    const int n = static_cast<int>(t_.size());
    int seg = static_cast<int>(std::upper_bound(t_.begin(), t_.end(), t) - t_.begin()) - 1;
    seg = std::clamp(seg, 0, n - 2);
    const double t0 = t_[static_cast<size_t>(seg)], h = t_[static_cast<size_t>(seg + 1)] - t0;
    const double s = (t - t0) / h;
    const double w[6] = {y_(seg, c),          h * d1_(seg, c),     h * h * d2_(seg, c),
                         y_(seg + 1, c),      h * d1_(seg + 1, c), h * h * d2_(seg + 1, c)};
    std::array<double, 4> out{};
    for (int k = 0; k < 4; ++k) {
      double v = 0.0;
      for (int b = 0; b < 6; ++b) v += w[b] * basisDeriv(b, k, s);
      out[static_cast<size_t>(k)] = v / std::pow(h, k);
    }
    return out;
  }

 private:
  std::vector<double> t_;
  Eigen::MatrixXd y_, d1_, d2_;
};

class TumTrajectory : public Trajectory {
 public:
  TumTrajectory(std::string name, std::vector<double> t, const Eigen::MatrixXd& y)
      : name_(std::move(name)), duration_(t.back() - t.front()), spline_(std::move(t), y) {}

  TrajectorySample sample(double t) const override {
    if (!(t >= -1e-9 && t <= duration_ + 1e-9))
      throw ConfigError("trajectory '" + name_ + "' sampled at t = " + std::to_string(t) + " s outside [0, " +
                        std::to_string(duration_) + "]");
    std::array<Jet, 7> ch;
    for (int c = 0; c < 7; ++c) {
      const auto d = spline_.eval(t, c);
      ch[static_cast<size_t>(c)] = Jet(d[0], d[1], d[2], d[3]);
    }
    const JetVec3 p(ch[0], ch[1], ch[2]);
    const JetMat3 R = detail::rotationFromQuaternion(ch[3], ch[4], ch[5], ch[6]);
    return detail::sampleFromJets(t, p, R);
  }
  double duration() const override { return duration_; }
  std::string name() const override { return name_; }

 private:
  std::string name_;
  double duration_;
  QuinticSpline spline_;
};

/// strict number parse of a whole token
bool parseDouble(const std::string& tok, double& out) {
  errno = 0;
  char* end = nullptr;
  out = std::strtod(tok.c_str(), &end);
  return end != tok.c_str() && *end == '\0';
}

}  // namespace

std::unique_ptr<Trajectory> loadTumTrajectory(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, 0, "cannot open TUM trajectory file");
  std::vector<double> times;
  std::vector<std::array<double, 7>> rows;  // x y z qw qx qy qz
  std::string line;
  long lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const auto first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream ss(line);
    std::vector<std::string> tok;
    for (std::string w; ss >> w;) tok.push_back(w);
    if (tok.size() != 8)
      throw InputError(path, lineno, "expected 8 fields 't x y z qx qy qz qw', got " + std::to_string(tok.size()));
    std::array<double, 8> v{};
    for (size_t i = 0; i < 8; ++i) {
      if (!parseDouble(tok[i], v[i]))
        throw InputError(path, lineno, "field " + std::to_string(i + 1) + " '" + tok[i] + "' is not a number");
      if (!std::isfinite(v[i])) throw InputError(path, lineno, "field " + std::to_string(i + 1) + " is not finite");
    }
    if (!times.empty() && !(v[0] > times.back()))
      throw InputError(path, lineno, "timestamp " + tok[0] + " is not greater than the previous one");
    Eigen::Vector4d q(v[7], v[4], v[5], v[6]);  // w x y z
    if (q.norm() < 1e-6) throw InputError(path, lineno, "quaternion has zero norm");
    q.normalize();
    // continuous quaternion signs; refuse steps too large to interpolate (> 90 deg)
    if (!rows.empty()) {
      const auto& pr = rows.back();
      const Eigen::Vector4d qp(pr[3], pr[4], pr[5], pr[6]);
      if (q.dot(qp) < 0) q = -q;
      if (q.dot(qp) < std::cos(M_PI / 4))
        throw InputError(path, lineno, "rotation step from the previous waypoint exceeds 90 deg");
    }
    times.push_back(v[0]);
    rows.push_back({v[1], v[2], v[3], q[0], q[1], q[2], q[3]});
  }
  if (rows.size() < 2) throw InputError(path, 0, "a TUM trajectory needs at least 2 waypoints");
  // time relative to the first waypoint
  const double t0 = times.front();
  for (double& t : times) t -= t0;
  Eigen::MatrixXd y(static_cast<Eigen::Index>(rows.size()), 7);
  for (size_t i = 0; i < rows.size(); ++i)
    for (int c = 0; c < 7; ++c) y(static_cast<Eigen::Index>(i), c) = rows[i][static_cast<size_t>(c)];
  return std::make_unique<TumTrajectory>("tum:" + path, std::move(times), y);
}

}  // namespace tagvio::sim
