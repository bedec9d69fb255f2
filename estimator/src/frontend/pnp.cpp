#include "tagvio/frontend/pnp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Cholesky>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "tagvio/core/errors.hpp"

namespace tagvio {
namespace {

using Mat26 = Eigen::Matrix<double, 2, 6>;

// stacked residuals r_i = project(T X_i) - u_i, with the normal equations J^T J and J^T r of the right perturbation.
// returns false if a point is not in front of the camera.
bool normalEquations(const Pose& T, const std::vector<Vec3>& X, const std::vector<Vec2>& u, const CameraModel& cam,
                     Mat6* H, Vec6* g, double* cost) {
  H->setZero();
  g->setZero();
  *cost = 0.0;
  const Mat3 R = T.R();
  for (size_t i = 0; i < X.size(); ++i) {
    const Vec3 pc = R * X[i] + T.p;
    if (!(pc.z() > 1e-9)) return false;
    Eigen::Matrix<double, 2, 3> Jp;
    const Vec2 r = cam.project(pc, &Jp) - u[i];
    // d(pc)/d[dp; dtheta] = [I, -R hat(X)]
    Mat26 J;
    J.leftCols<3>() = Jp;
    J.rightCols<3>() = -Jp * R * hat(X[i]);
    H->noalias() += J.transpose() * J;
    g->noalias() += J.transpose() * r;
    *cost += r.squaredNorm();
  }
  return std::isfinite(*cost);
}

Pose poseFromCv(const cv::Mat& rvec, const cv::Mat& tvec) {
  cv::Mat Rcv;
  cv::Rodrigues(rvec, Rcv);
  Mat3 R;
  Vec3 t;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R(r, c) = Rcv.at<double>(r, c);
    t(r) = tvec.at<double>(r);
  }
  return Pose(R, t);
}

void checkSigma(double sigma_px) {
  if (!(sigma_px > 0.0)) throw ConfigError("PnP: sigma_px must be > 0, got " + std::to_string(sigma_px));
}

}  // namespace

Vec3 tagCornerInTag(int i, double size) {
  const double s = 0.5 * size;
  switch (i) {
    case 0: return Vec3(-s, -s, 0.0);
    case 1: return Vec3(s, -s, 0.0);
    case 2: return Vec3(s, s, 0.0);
    case 3: return Vec3(-s, s, 0.0);
    default: break;
  }
  throw ConfigError("tag corner index must be 0..3, got " + std::to_string(i));
}

PnpSolution refinePnp(const Pose& T_init, const std::vector<Vec3>& pts_obj, const std::vector<Vec2>& px,
                      const CameraModel& cam, double sigma_px, int iterations) {
  checkSigma(sigma_px);
  if (pts_obj.size() != px.size()) throw ConfigError("PnP: object and image point counts differ");
  PnpSolution sol;
  sol.T_cam_tag = T_init;
  const double n = static_cast<double>(std::max<size_t>(pts_obj.size(), 1));

  Mat6 H;
  Vec6 g;
  double cost;
  if (!normalEquations(sol.T_cam_tag, pts_obj, px, cam, &H, &g, &cost)) {
    sol.reprojection_rms_px = std::numeric_limits<double>::infinity();
    return sol;
  }

  // levenberg-marquardt: gauss-newton steps, damped only when a step fails to reduce the cost
  double lambda = 0.0;
  for (int it = 0; it < iterations; ++it) {
    Mat6 A = H;
    A.diagonal() += lambda * H.diagonal();
    const Vec6 d = -A.ldlt().solve(g);
    if (!d.allFinite()) break;
    const Pose T_new = boxplus(sol.T_cam_tag, d);
    Mat6 H_new;
    Vec6 g_new;
    double cost_new;
    const bool ok = normalEquations(T_new, pts_obj, px, cam, &H_new, &g_new, &cost_new);
    if (ok && cost_new <= cost) {
      sol.T_cam_tag = T_new;
      H = H_new;
      g = g_new;
      const double rel = cost - cost_new;
      cost = cost_new;
      lambda = 0.0;
      if (d.norm() < 1e-13 || rel <= 1e-30) break;
    } else {
      lambda = lambda == 0.0 ? 1e-4 : lambda * 10.0;
      if (lambda > 1e8) break;
    }
  }

  // covariance sigma^2 (J^T J)^-1 at the solution, by solving against the identity
  sol.reprojection_rms_px = std::sqrt(cost / n);
  const Eigen::LDLT<Mat6> ldlt(H);
  sol.covariance = sigma_px * sigma_px * ldlt.solve(Mat6::Identity());
  sol.covariance = 0.5 * (sol.covariance + sol.covariance.transpose()).eval();
  return sol;
}

std::vector<PnpSolution> solveTagPnp(const std::array<Vec2, 4>& corners_px, double tag_size, const CameraModel& cam,
                                     double sigma_px) {
  checkSigma(sigma_px);
  if (!(tag_size > 0.0)) throw ConfigError("PnP: tag_size must be > 0, got " + std::to_string(tag_size));

  // opencv's IPPE_SQUARE wants (-s,+s), (+s,+s), (+s,-s), (-s,-s): our corners 3, 2, 1, 0 in our own tag frame,
  // so feeding the corners in reverse order gives T_cam_tag directly in the tagvio tag frame.
  std::vector<Vec3> X(4);
  std::vector<Vec2> u(4);
  std::vector<cv::Point3d> obj_cv;
  std::vector<cv::Point2d> img_cv;
  for (int i = 0; i < 4; ++i) {
    X[i] = tagCornerInTag(i, tag_size);
    u[i] = corners_px[i];
  }
  for (int i = 3; i >= 0; --i) {
    obj_cv.emplace_back(X[i].x(), X[i].y(), X[i].z());
    const Vec2 xn = cam.unprojectNormalized(corners_px[i]);
    img_cv.emplace_back(xn.x(), xn.y());
  }

  std::vector<cv::Mat> rvecs, tvecs;
  try {
    const cv::Mat K = cv::Mat::eye(3, 3, CV_64F);
    cv::solvePnPGeneric(obj_cv, img_cv, K, cv::noArray(), rvecs, tvecs, false, cv::SOLVEPNP_IPPE_SQUARE);
  } catch (const cv::Exception&) {
    return {};
  }

  // refine each candidate on the distorted pixels, drop those behind the camera, merge duplicates
  std::vector<PnpSolution> out;
  for (size_t k = 0; k < rvecs.size(); ++k) {
    PnpSolution s = refinePnp(poseFromCv(rvecs[k], tvecs[k]), X, u, cam, sigma_px, 50);
    if (!std::isfinite(s.reprojection_rms_px)) continue;
    // a printed tag is only detectable from the front: its +z must point back towards the camera
    if (!(s.T_cam_tag.R().col(2).dot(s.T_cam_tag.p) < 0.0)) continue;
    bool dup = false;
    for (auto& o : out) {
      if (boxminus(s.T_cam_tag, o.T_cam_tag).norm() < 1e-7) {
        if (s.reprojection_rms_px < o.reprojection_rms_px) o = s;
        dup = true;
      }
    }
    if (!dup) out.push_back(s);
  }
  std::sort(out.begin(), out.end(),
            [](const PnpSolution& a, const PnpSolution& b) { return a.reprojection_rms_px < b.reprojection_rms_px; });
  return out;
}

std::optional<PnpSolution> solvePointsPnp(const std::vector<Vec3>& pts_obj, const std::vector<Vec2>& px,
                                          const CameraModel& cam, double sigma_px) {
  checkSigma(sigma_px);
  if (pts_obj.size() != px.size()) throw ConfigError("PnP: object and image point counts differ");
  if (pts_obj.size() < 4) return std::nullopt;

  std::vector<cv::Point3d> obj_cv;
  std::vector<cv::Point2d> img_cv;
  for (size_t i = 0; i < px.size(); ++i) {
    obj_cv.emplace_back(pts_obj[i].x(), pts_obj[i].y(), pts_obj[i].z());
    const Vec2 xn = cam.unprojectNormalized(px[i]);
    img_cv.emplace_back(xn.x(), xn.y());
  }

  // sqpnp (globally optimal on the normalised points), opencv's iterative solver as a fallback
  const cv::Mat K = cv::Mat::eye(3, 3, CV_64F);
  std::optional<PnpSolution> best;
  for (const int method : {cv::SOLVEPNP_SQPNP, cv::SOLVEPNP_ITERATIVE}) {
    cv::Mat rvec, tvec;
    bool ok = false;
    try {
      ok = cv::solvePnP(obj_cv, img_cv, K, cv::noArray(), rvec, tvec, false, method);
    } catch (const cv::Exception&) {
      ok = false;
    }
    if (!ok || rvec.empty() || tvec.empty()) continue;
    rvec.convertTo(rvec, CV_64F);
    tvec.convertTo(tvec, CV_64F);
    PnpSolution s = refinePnp(poseFromCv(rvec, tvec), pts_obj, px, cam, sigma_px, 20);
    if (!std::isfinite(s.reprojection_rms_px)) continue;
    if (!best || s.reprojection_rms_px < best->reprojection_rms_px) best = s;
    // a good sqpnp answer needs no fallback
    if (best && best->reprojection_rms_px < 10.0 * sigma_px) break;
  }
  return best;
}

}  // namespace tagvio
