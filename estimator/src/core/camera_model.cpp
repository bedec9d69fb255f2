#include "tagvio/core/camera_model.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>

#include "tagvio/core/errors.hpp"

namespace tagvio {
namespace {

// radial-tangential (OpenCV plumb_bob / Kalibr radtan), [k1 k2 p1 p2 (k3)]:
//   xd = x rad + 2 p1 x y + p2 (r2 + 2 x^2),  yd = y rad + p1 (r2 + 2 y^2) + 2 p2 x y,
//   rad = 1 + k1 r2 + k2 r2^2 + k3 r2^3.
Vec2 distortRadTan(const std::vector<double>& c, const Vec2& xn, Mat2* J) {
  const double k1 = c[0], k2 = c[1], p1 = c[2], p2 = c[3];
  const double k3 = c.size() > 4 ? c[4] : 0.0;
  const double x = xn.x(), y = xn.y();
  const double x2 = x * x, y2 = y * y, xy = x * y;
  const double r2 = x2 + y2;
  const double rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const Vec2 out(x * rad + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x2),
                 y * rad + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy);
  if (J) {
    // d rad / d r2
    const double drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
    (*J)(0, 0) = rad + 2.0 * x2 * drad + 2.0 * p1 * y + 6.0 * p2 * x;
    (*J)(0, 1) = 2.0 * xy * drad + 2.0 * p1 * x + 2.0 * p2 * y;
    (*J)(1, 0) = 2.0 * xy * drad + 2.0 * p1 * x + 2.0 * p2 * y;
    (*J)(1, 1) = rad + 2.0 * y2 * drad + 6.0 * p1 * y + 2.0 * p2 * x;
  }
  return out;
}

// equidistant (Kalibr equidistant / OpenCV fisheye), [k1 k2 k3 k4]:
//   theta = atan(r), theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8), xd = theta_d / r * xn.
Vec2 distortEquidistant(const std::vector<double>& c, const Vec2& xn, Mat2* J) {
  const double k1 = c[0], k2 = c[1], k3 = c[2], k4 = c[3];
  const double r2 = xn.squaredNorm();
  const double r = std::sqrt(r2);
  // near the axis: s = theta_d / r = 1 + (k1 - 1/3) r^2 + O(r^4)
  if (r < 1e-5) {
    const double a = k1 - 1.0 / 3.0;
    const double s = 1.0 + a * r2;
    if (J) *J = s * Mat2::Identity() + 2.0 * a * xn * xn.transpose();
    return s * xn;
  }
  const double th = std::atan(r);
  const double t2 = th * th;
  const double poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
  const double thd = th * poly;
  const double s = thd / r;
  if (J) {
    // d theta_d / d theta and d s / d r, then J = s I + (ds/dr / r) xn xn^T
    const double dthd = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
    const double ds_dr = (dthd / (1.0 + r2) - s) / r;
    *J = s * Mat2::Identity() + (ds_dr / r) * xn * xn.transpose();
  }
  return s * xn;
}

void checkCoeffs(DistortionModel m, const std::vector<double>& c) {
  if (m == DistortionModel::RadTan && c.size() != 4 && c.size() != 5)
    throw ConfigError("radtan distortion needs 4 coefficients [k1 k2 p1 p2] (or 5 with k3), got " +
                      std::to_string(c.size()));
  if (m == DistortionModel::Equidistant && c.size() != 4)
    throw ConfigError("equidistant distortion needs 4 coefficients [k1 k2 k3 k4], got " + std::to_string(c.size()));
}

}  // namespace

DistortionModel parseDistortionModel(const std::string& name) {
  std::string n = name;
  std::transform(n.begin(), n.end(), n.begin(), [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  if (n == "none") return DistortionModel::None;
  if (n == "radtan" || n == "radial-tangential" || n == "plumb_bob") return DistortionModel::RadTan;
  if (n == "equidistant" || n == "fisheye") return DistortionModel::Equidistant;
  throw ConfigError("unknown distortion model '" + name +
                    "' (known: none, radtan, radial-tangential, plumb_bob, equidistant, fisheye)");
}

std::string toString(DistortionModel m) {
  switch (m) {
    case DistortionModel::None: return "none";
    case DistortionModel::RadTan: return "radtan";
    case DistortionModel::Equidistant: return "equidistant";
  }
  throw ConfigError("invalid DistortionModel value");
}

Vec2 CameraModel::distort(const Vec2& xn, Mat2* J) const {
  checkCoeffs(model, coeffs);
  switch (model) {
    case DistortionModel::RadTan: return distortRadTan(coeffs, xn, J);
    case DistortionModel::Equidistant: return distortEquidistant(coeffs, xn, J);
    case DistortionModel::None: break;
  }
  if (J) J->setIdentity();
  return xn;
}

Vec2 CameraModel::undistort(const Vec2& xd) const {
  if (model == DistortionModel::None) return xd;
  // gauss-newton on distort(x) = xd from x = xd, halving steps that do not reduce the residual
  Vec2 x = xd;
  Mat2 J;
  Vec2 f = distort(x, &J) - xd;
  double err = f.squaredNorm();
  for (int it = 0; it < 50 && err > 1e-32; ++it) {
    const Vec2 step = J.partialPivLu().solve(f);
    double lambda = 1.0;
    bool improved = false;
    for (int ls = 0; ls < 20; ++ls) {
      const Vec2 xt = x - lambda * step;
      Mat2 Jt;
      const Vec2 ft = distort(xt, &Jt) - xd;
      const double et = ft.squaredNorm();
      if (std::isfinite(et) && et < err) {
        x = xt;
        f = ft;
        J = Jt;
        err = et;
        improved = true;
        break;
      }
      lambda *= 0.5;
    }
    if (!improved) break;
  }
  return x;
}

namespace {

// d(distorted normalised coordinates) / d(coefficients), 2 x coeffs.size()
Eigen::Matrix<double, 2, Eigen::Dynamic> distortionCoeffJacobian(DistortionModel m, const std::vector<double>& c,
                                                                 const Vec2& xn) {
  Eigen::Matrix<double, 2, Eigen::Dynamic> J = Eigen::Matrix<double, 2, Eigen::Dynamic>::Zero(2, static_cast<int>(c.size()));
  const double x = xn.x(), y = xn.y(), r2 = xn.squaredNorm();
  if (m == DistortionModel::RadTan) {
    J.col(0) = r2 * xn;
    J.col(1) = r2 * r2 * xn;
    J.col(2) = Vec2(2.0 * x * y, r2 + 2.0 * y * y);
    J.col(3) = Vec2(r2 + 2.0 * x * x, 2.0 * x * y);
    if (c.size() > 4) J.col(4) = r2 * r2 * r2 * xn;
  } else if (m == DistortionModel::Equidistant) {
    // xd = theta (1 + k1 theta^2 + ...) / r xn: d xd / d k_i = theta^(2i+1) / r xn
    const double r = std::sqrt(r2);
    const double th = r < 1e-5 ? r : std::atan(r);
    const double ratio = r < 1e-5 ? 1.0 : th / r;
    double t = th * th;
    for (int i = 0; i < 4; ++i, t *= th * th) J.col(i) = ratio * t * xn;
  }
  return J;
}

}  // namespace

Eigen::VectorXd CameraModel::intrinsics() const {
  Eigen::VectorXd v(numIntrinsics());
  v.head<4>() << fx, fy, cx, cy;
  for (size_t i = 0; i < coeffs.size(); ++i) v(4 + static_cast<int>(i)) = coeffs[i];
  return v;
}

void CameraModel::setIntrinsics(const Eigen::VectorXd& v) {
  if (v.size() != numIntrinsics())
    throw ConfigError("CameraModel::setIntrinsics: " + std::to_string(v.size()) + " values for " +
                      std::to_string(numIntrinsics()) + " intrinsics");
  fx = v(0);
  fy = v(1);
  cx = v(2);
  cy = v(3);
  for (size_t i = 0; i < coeffs.size(); ++i) coeffs[i] = v(4 + static_cast<int>(i));
}

Vec2 CameraModel::project(const Vec3& p_cam, Eigen::Matrix<double, 2, 3>* J,
                          Eigen::Matrix<double, 2, Eigen::Dynamic>* J_intr) const {
  // pixel = K distort(x/z, y/z)
  const double iz = 1.0 / p_cam.z();
  const Vec2 xn(p_cam.x() * iz, p_cam.y() * iz);
  Mat2 Jd;
  const Vec2 xd = distort(xn, J ? &Jd : nullptr);
  if (J_intr) {
    J_intr->setZero(2, numIntrinsics());
    (*J_intr)(0, 0) = xd.x();
    (*J_intr)(1, 1) = xd.y();
    (*J_intr)(0, 2) = 1.0;
    (*J_intr)(1, 3) = 1.0;
    if (!coeffs.empty()) {
      const Eigen::Matrix<double, 2, Eigen::Dynamic> Jc = distortionCoeffJacobian(model, coeffs, xn);
      J_intr->block(0, 4, 1, Jc.cols()) = fx * Jc.row(0);
      J_intr->block(1, 4, 1, Jc.cols()) = fy * Jc.row(1);
    }
  }
  if (J) {
    Eigen::Matrix<double, 2, 3> Jn;
    Jn << iz, 0.0, -xn.x() * iz,
          0.0, iz, -xn.y() * iz;
    const Eigen::Matrix<double, 2, 3> JdJn = Jd * Jn;
    J->row(0) = fx * JdJn.row(0);
    J->row(1) = fy * JdJn.row(1);
  }
  return Vec2(fx * xd.x() + cx, fy * xd.y() + cy);
}

Vec2 CameraModel::unprojectNormalized(const Vec2& px) const {
  return undistort(Vec2((px.x() - cx) / fx, (px.y() - cy) / fy));
}

Vec2 CameraModel::normalizedToPixel(const Vec2& xn) const {
  const Vec2 xd = distort(xn);
  return Vec2(fx * xd.x() + cx, fy * xd.y() + cy);
}

bool CameraModel::inImage(const Vec2& px, double margin) const {
  // pixel centres at integers: the image covers [-0.5, width - 0.5] x [-0.5, height - 0.5]
  return px.x() >= -0.5 + margin && px.x() <= width - 0.5 - margin && px.y() >= -0.5 + margin &&
         px.y() <= height - 0.5 - margin;
}

}  // namespace tagvio
