#include "tagvio/frontend/tag_corners.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "tagvio/core/errors.hpp"

namespace tagvio {

UndistortedPixels::UndistortedPixels(const CameraModel& cam) : cam_(cam) {
  if (!(cam.width > 0 && cam.height > 0)) throw ConfigError("UndistortedPixels: the camera has no image size");
  table_.resize(2 * static_cast<size_t>(cam.width) * static_cast<size_t>(cam.height));
  for (int v = 0; v < cam.height; ++v)
    for (int u = 0; u < cam.width; ++u) {
      const Vec2 x = undistort(Vec2(u, v));
      float* q = &table_[2 * (static_cast<size_t>(v) * static_cast<size_t>(cam.width) + static_cast<size_t>(u))];
      q[0] = static_cast<float>(x.x());
      q[1] = static_cast<float>(x.y());
    }
}

Vec2 UndistortedPixels::undistort(const Vec2& px) const {
  const Vec2 xn = cam_.unprojectNormalized(px);
  return Vec2(cam_.fx * xn.x() + cam_.cx, cam_.fy * xn.y() + cam_.cy);
}

Vec2 UndistortedPixels::distort(const Vec2& undistorted_px) const {
  return cam_.normalizedToPixel(
      Vec2((undistorted_px.x() - cam_.cx) / cam_.fx, (undistorted_px.y() - cam_.cy) / cam_.fy));
}

namespace {

// One border edge fitted to the pixels themselves: I(x) = a + (b - a) Phi((n(th) . x - rho) / w), n the outward
// normal at angle th, a the dark (inside) and b the bright (outside) level, w the edge width (pixel footprint and
// blur). Pixels: centres within +-R of the current line and between 12 % and 88 % of the edge. The model is
// symmetric about the line, so sampling the edge at every phase of the pixel grid leaves rho unbiased (a per-row
// mid-level crossing is not: it carries a sawtooth of up to ~0.1 px with the phase, which a short edge does not
// average out). Gauss-Newton with a Levenberg damping, the window re-centred twice; false when the window holds too
// few pixels, the contrast is under 10 DN or a step is not finite.
constexpr double kMinEdgeWidth = 0.3;  // [px]

struct EdgeLine {
  double th = 0, rho = 0;  // n = (cos th, sin th), points x with n . x = rho
};

// A, B, n0 and the line in undistorted pixels when U is given (each pixel centre at U->at), else in pixels.
bool fitEdge(const cv::Mat& g, const Vec2& A, const Vec2& B, const Vec2& n0, double R, const UndistortedPixels* U,
             EdgeLine& line) {
  const Vec2 d = (B - A).normalized();
  const double L = (B - A).norm();
  double th = std::atan2(n0.y(), n0.x()), rho = n0.dot(A);
  double a = 0, b = 0, w = 0.8;  // start a little wider than a sharp edge
  std::vector<Vec2> xs;
  std::vector<double> Is;
  auto select = [&]() {
    xs.clear();
    Is.clear();
    const Vec2 n(std::cos(th), std::sin(th));
    const Vec2 lo = A + 0.12 * L * d, hi = A + 0.88 * L * d;
    // the pixels to look at: the band's corners (and middle, where a distorted edge bows) in pixels, 2 px around
    double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
    for (const Vec2& c : {lo, hi, Vec2(0.5 * (lo + hi))})
      for (const double o : {-R, R}) {
        const Vec2 p = U ? U->distort(c + o * n) : Vec2(c + o * n);
        x0 = std::min(x0, p.x()), x1 = std::max(x1, p.x()), y0 = std::min(y0, p.y()), y1 = std::max(y1, p.y());
      }
    if (!(x1 - x0 < 4.0 * L + 4.0 * R && y1 - y0 < 4.0 * L + 4.0 * R)) return;  // not finite, or a wild map
    const int u0 = static_cast<int>(std::floor(x0 - 2)), u1 = static_cast<int>(std::ceil(x1 + 2));
    const int v0 = static_cast<int>(std::floor(y0 - 2)), v1 = static_cast<int>(std::ceil(y1 + 2));
    for (int v = std::max(0, v0); v <= std::min(g.rows - 1, v1); ++v)
      for (int u = std::max(0, u0); u <= std::min(g.cols - 1, u1); ++u) {
        const Vec2 x = U ? U->at(u, v) : Vec2(u, v);
        const double s = d.dot(x - A);
        if (s < 0.12 * L || s > 0.88 * L || std::abs(n.dot(x) - rho) > R) continue;
        xs.push_back(x);
        Is.push_back(g.at<uint8_t>(v, u));
      }
  };
  select();
  if (xs.size() < 20) return false;
  {  // levels from the two sides
    const Vec2 n(std::cos(th), std::sin(th));
    double sa = 0, sb = 0;
    int na = 0, nb = 0;
    for (size_t i = 0; i < xs.size(); ++i) {
      const double t = n.dot(xs[i]) - rho;
      if (t < -0.5 * R) sa += Is[i], ++na;
      if (t > 0.5 * R) sb += Is[i], ++nb;
    }
    if (na == 0 || nb == 0) return false;
    a = sa / na;
    b = sb / nb;
    if (b - a < 10.0) return false;
  }
  double lambda = 1e-3;
  auto cost = [&](double th_, double rho_, double a_, double b_, double w_) {
    const Vec2 n(std::cos(th_), std::sin(th_));
    double c = 0;
    for (size_t i = 0; i < xs.size(); ++i) {
      const double z = (n.dot(xs[i]) - rho_) / w_;
      const double r = a_ + (b_ - a_) * 0.5 * std::erfc(-z / std::sqrt(2.0)) - Is[i];
      c += r * r;
    }
    return c;
  };
  double c = cost(th, rho, a, b, w);
  for (int it = 0; it < 30; ++it) {
    if (it == 5 || it == 10) {  // re-centre the pixel window on the current line
      select();
      if (xs.size() < 20) return false;
      c = cost(th, rho, a, b, w);
    }
    const Vec2 n(std::cos(th), std::sin(th)), dn(-std::sin(th), std::cos(th));
    Eigen::Matrix<double, 5, 5> H = Eigen::Matrix<double, 5, 5>::Zero();
    Eigen::Matrix<double, 5, 1> gvec = Eigen::Matrix<double, 5, 1>::Zero();
    for (size_t i = 0; i < xs.size(); ++i) {
      const double z = (n.dot(xs[i]) - rho) / w;
      const double Phi = 0.5 * std::erfc(-z / std::sqrt(2.0)), phi = std::exp(-0.5 * z * z) / std::sqrt(2 * M_PI);
      const double r = a + (b - a) * Phi - Is[i];
      const double k = (b - a) * phi / w;
      Eigen::Matrix<double, 5, 1> J;
      J << k * dn.dot(xs[i]), -k, 1 - Phi, Phi, -k * z;
      H += J * J.transpose();
      gvec += J * r;
    }
    bool stepped = false;
    for (int tries = 0; tries < 8 && !stepped; ++tries) {
      Eigen::Matrix<double, 5, 5> Hd = H;
      Hd.diagonal() *= (1 + lambda);
      const Eigen::Matrix<double, 5, 1> dx = -Hd.ldlt().solve(gvec);
      if (!dx.allFinite()) return false;
      // the width stays >= 0.3 px (about a pixel footprint's): a narrower model is a step whose cost is flat in rho
      // between pixel centres, and a symmetric model a little too wide still leaves rho unbiased
      const double w2 = std::clamp(w + dx(4), kMinEdgeWidth, 0.5 * R);
      const double c2 = cost(th + dx(0), rho + dx(1), a + dx(2), b + dx(3), w2);
      if (c2 <= c) {
        th += dx(0), rho += dx(1), a += dx(2), b += dx(3), w = w2;
        const bool small = std::abs(dx(1)) < 1e-5 && std::abs(dx(0)) * L < 1e-5;
        c = c2;
        lambda = std::max(1e-7, lambda * 0.3);
        stepped = true;
        if (small && it >= 10) {
          line.th = th;
          line.rho = rho;
          return b - a >= 10.0;
        }
      } else {
        lambda *= 10;
      }
    }
    if (!stepped) break;  // no decrease possible: at the minimum
  }
  line.th = th;
  line.rho = rho;
  return b - a >= 10.0 && std::isfinite(th) && std::isfinite(rho);
}


// Bilinear intensity at x (pixel centres at integers); false outside the image.
bool sample(const cv::Mat& g, const Vec2& x, double& out) {
  const double u = x.x(), v = x.y();
  if (!(u >= 0.0 && v >= 0.0 && u <= g.cols - 1.0 && v <= g.rows - 1.0)) return false;
  const int u0 = std::min(static_cast<int>(u), g.cols - 2), v0 = std::min(static_cast<int>(v), g.rows - 2);
  const double fu = u - u0, fv = v - v0;
  const uint8_t* r0 = g.ptr<uint8_t>(v0);
  const uint8_t* r1 = g.ptr<uint8_t>(v0 + 1);
  out = (1 - fv) * ((1 - fu) * r0[u0] + fu * r0[u0 + 1]) + fv * ((1 - fu) * r1[u0] + fu * r1[u0 + 1]);
  return true;
}

// Intersection of the lines p1 + a d1 and p2 + b d2; false when they are nearly parallel.
bool intersect(const Vec2& p1, const Vec2& d1, const Vec2& p2, const Vec2& d2, Vec2& x) {
  Eigen::Matrix2d M;
  M.col(0) = d1;
  M.col(1) = -d2;
  if (std::abs(M.determinant()) < 1e-3) return false;
  x = p1 + (M.inverse() * (p2 - p1)).x() * d1;
  return true;
}

}  // namespace

bool refineTagCorners(const cv::Mat& gray, std::array<Vec2, 4>& corners, int border_cells, double max_shift_px,
                      const UndistortedPixels* undistorted) {
  if (gray.empty() || gray.type() != CV_8UC1 || border_cells < 1) return false;
  const UndistortedPixels* U = undistorted;
  if (U && (gray.cols != U->camera().width || gray.rows != U->camera().height))
    throw InputError("refineTagCorners: image " + std::to_string(gray.cols) + " x " + std::to_string(gray.rows) +
                     " px but the camera is " + std::to_string(U->camera().width) + " x " +
                     std::to_string(U->camera().height) + " px");
  std::array<Vec2, 4> c;  // the corners where the fit takes place
  for (size_t k = 0; k < 4; ++k) c[k] = U ? U->undistort(corners[k]) : corners[k];
  const Vec2 centre = 0.25 * (c[0] + c[1] + c[2] + c[3]);
  // one line per edge k (corner k to corner k+1): point and unit direction
  std::array<Vec2, 4> lp, ld;
  for (int k = 0; k < 4; ++k) {
    const Vec2 A = c[static_cast<size_t>(k)], B = c[static_cast<size_t>((k + 1) % 4)];
    const double L = (B - A).norm();
    if (!(L > 8.0)) return false;
    const Vec2 d = (B - A) / L;
    Vec2 n(-d.y(), d.x());
    if (n.dot(0.5 * (A + B) - centre) < 0) n = -n;  // outward: inside is the black border, outside the white margin
    const double cell = L / border_cells;
    const double R = std::clamp(0.45 * cell, 1.5, 6.0);
    EdgeLine line;
    if (!fitEdge(gray, A, B, n, R, U, line)) return false;
    const Vec2 nf(std::cos(line.th), std::sin(line.th));
    const Vec2 m = line.rho * nf, dir(-nf.y(), nf.x());
    lp[static_cast<size_t>(k)] = m;
    ld[static_cast<size_t>(k)] = dir;
  }
  std::array<Vec2, 4> out;
  for (int k = 0; k < 4; ++k) {
    // corner k joins edge k-1 and edge k: p1 + a d1 = p2 + b d2
    const size_t i = static_cast<size_t>((k + 3) % 4), j = static_cast<size_t>(k);
    Vec2& x = out[static_cast<size_t>(k)];
    if (!intersect(lp[i], ld[i], lp[j], ld[j], x)) return false;
    if (U) x = U->distort(x);
    if (!((x - corners[static_cast<size_t>(k)]).norm() <= max_shift_px)) return false;
  }
  corners = out;
  return true;
}


namespace {

// Each border edge of a quad sampled at kEdgeSamples points (15-85 % of its length): where the image's dark-to-bright
// step lies along the outward normal, as an offset from the quad's edge (NaN: no step in the search window).
constexpr int kEdgeSamples = 7;

struct BorderEdges {
  bool checkable = false;
  std::array<Vec2, 4> A, d, n;                            // edge k: start, direction, outward normal
  std::array<double, 4> L{};                              // length
  std::array<std::array<double, kEdgeSamples>, 4> off{};  // step offset per sample [px]
  Vec2 point(size_t k, int j) const {
    return A[k] + (0.15 + 0.7 * j / (kEdgeSamples - 1)) * L[k] * d[k] + off[k][static_cast<size_t>(j)] * n[k];
  }
};

BorderEdges sampleBorderEdges(const cv::Mat& gray, const std::array<Vec2, 4>& corners, int border_cells,
                              int black_cells) {
  BorderEdges e;
  if (gray.empty() || gray.type() != CV_8UC1 || border_cells < 1 || black_cells < 1) return e;
  const Vec2 centre = 0.25 * (corners[0] + corners[1] + corners[2] + corners[3]);
  constexpr double kStep = 0.25;  // profile spacing along the normal [px]
  auto inside = [&](const Vec2& x) {
    return x.x() >= 0 && x.y() >= 0 && x.x() <= gray.cols - 1.0 && x.y() <= gray.rows - 1.0;
  };
  // geometry first: checkable when every edge is long enough, not seen edge-on, and its search window in the image
  std::array<double, 4> W{};
  for (size_t k = 0; k < 4; ++k) {
    e.A[k] = corners[k];
    const Vec2 B = corners[(k + 1) % 4];
    e.L[k] = (B - e.A[k]).norm();
    if (!(e.L[k] >= 8.0)) return e;
    e.d[k] = (B - e.A[k]) / e.L[k];
    e.n[k] = Vec2(-e.d[k].y(), e.d[k].x());
    if (e.n[k].dot(0.5 * (e.A[k] + B) - centre) < 0) e.n[k] = -e.n[k];  // outward: dark inside, bright outside
    // the border's thickness across this edge: the quad's height over it, in cells
    const Vec2 C = corners[(k + 2) % 4], D = corners[(k + 3) % 4];
    const double cell = 0.5 * (std::abs(e.n[k].dot(C - e.A[k])) + std::abs(e.n[k].dot(D - e.A[k]))) / border_cells;
    // the search reaches 0.8 of the black band's thickness inside (and as far into the white outside)
    const double black = black_cells * cell;
    if (!(black >= 2.5)) return e;
    W[k] = 0.8 * black;
    const double reach = W[k] + 2 * kStep;
    for (const double t : {0.15, 0.85})
      for (const double o : {-reach, reach})
        if (!inside(e.A[k] + t * e.L[k] * e.d[k] + o * e.n[k])) return e;
  }
  e.checkable = true;
  const int h = static_cast<int>(std::lround(0.5 / kStep));  // the rise at o is f(o + 0.5) - f(o - 0.5)
  std::vector<double> f, rise;
  for (size_t k = 0; k < 4; ++k) {
    const int m = static_cast<int>(std::ceil(W[k] / kStep));
    f.assign(static_cast<size_t>(2 * m + 3), 0.0);  // f[i] at offset (i - m - 1) kStep
    rise.assign(f.size(), 0.0);
    for (int j = 0; j < kEdgeSamples; ++j) {
      const Vec2 p = e.A[k] + (0.15 + 0.7 * j / (kEdgeSamples - 1)) * e.L[k] * e.d[k];
      for (int i = 0; i < static_cast<int>(f.size()); ++i)
        sample(gray, p + (i - m - 1) * kStep * e.n[k], f[static_cast<size_t>(i)]);
      int best = -1;
      double best_rise = 0.0;
      for (int i = h; i + h < static_cast<int>(f.size()); ++i) {
        rise[static_cast<size_t>(i)] = f[static_cast<size_t>(i + h)] - f[static_cast<size_t>(i - h)];
        if (rise[static_cast<size_t>(i)] > best_rise) best_rise = rise[static_cast<size_t>(i)], best = i;
      }
      double& o = e.off[k][static_cast<size_t>(j)];
      o = std::numeric_limits<double>::quiet_NaN();
      // a step inside the window (not at its ends) with some contrast, refined by a parabola through the rise
      if (best <= h || best + h + 1 >= static_cast<int>(f.size()) || best_rise < 8.0) continue;
      const double r0 = rise[static_cast<size_t>(best - 1)], r1 = rise[static_cast<size_t>(best)],
                   r2 = rise[static_cast<size_t>(best + 1)];
      const double den = r0 - 2 * r1 + r2;
      const double frac = den < 0 ? std::clamp(0.5 * (r0 - r2) / den, -0.5, 0.5) : 0.0;
      o = (best + frac - m - 1) * kStep;
    }
  }
  return e;
}

}  // namespace

EdgeCorners cornersFromEdges(const cv::Mat& gray, const std::array<Vec2, 4>& corners, int border_cells,
                             const UndistortedPixels* undistorted, int black_cells) {
  EdgeCorners out;
  const BorderEdges e = sampleBorderEdges(gray, corners, border_cells, black_cells);
  out.checkable = e.checkable;
  if (!e.checkable) return out;
  const UndistortedPixels* U = undistorted;
  std::array<Vec2, 4> lp, ld;
  for (size_t k = 0; k < 4; ++k) {
    std::vector<Vec2> steps;
    for (int j = 0; j < kEdgeSamples; ++j)
      if (std::isfinite(e.off[k][static_cast<size_t>(j)]))
        steps.push_back(U ? U->undistort(e.point(k, j)) : e.point(k, j));
    if (steps.size() < 4) return out;
    // total least squares line through the steps; a step off the line (a data cell's edge, a JPEG artefact) is
    // dropped while more than 4 remain
    Vec2 mean, dir;
    for (;;) {
      mean = Vec2::Zero();
      for (const auto& s : steps) mean += s;
      mean /= double(steps.size());
      Mat2 C = Mat2::Zero();
      for (const auto& s : steps) C += (s - mean) * (s - mean).transpose();
      const Eigen::SelfAdjointEigenSolver<Mat2> es(C);
      dir = es.eigenvectors().col(1);
      if (es.eigenvalues()(0) / double(steps.size()) <= 0.5 * 0.5) break;
      if (steps.size() <= 4) return out;
      const Vec2 nrm(-dir.y(), dir.x());
      steps.erase(std::max_element(steps.begin(), steps.end(), [&](const Vec2& a, const Vec2& b) {
        return std::abs(nrm.dot(a - mean)) < std::abs(nrm.dot(b - mean));
      }));
    }
    lp[k] = mean;
    ld[k] = dir;
  }
  for (size_t k = 0; k < 4; ++k) {
    const size_t i = (k + 3) % 4;
    if (!intersect(lp[i], ld[i], lp[k], ld[k], out.corners[k])) return out;
    if (U) out.corners[k] = U->distort(out.corners[k]);
  }
  out.found = true;
  return out;
}

std::optional<int> borderEdgeOutliers(const cv::Mat& gray, const std::array<Vec2, 4>& corners, int border_cells,
                                      double tolerance_px, int black_cells) {
  const BorderEdges e = sampleBorderEdges(gray, corners, border_cells, black_cells);
  if (!e.checkable) return std::nullopt;
  int worst = 0;
  for (size_t k = 0; k < 4; ++k) {
    int bad = 0;
    for (const double o : e.off[k]) bad += !(std::abs(o) <= tolerance_px);
    worst = std::max(worst, bad);
  }
  return worst;
}

}  // namespace tagvio
