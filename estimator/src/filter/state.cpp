// The filter state's index bookkeeping (state.hpp).
#include "tagvio/filter/state.hpp"

#include <algorithm>
#include <stdexcept>

namespace tagvio::ekf {

Eigen::MatrixXd removeBlock(const Eigen::MatrixXd& P, int o, int k) {
  const int n = static_cast<int>(P.rows());
  const int e = n - o - k;
  Eigen::MatrixXd Q(n - k, n - k);
  Q.topLeftCorner(o, o) = P.topLeftCorner(o, o);
  Q.topRightCorner(o, e) = P.topRightCorner(o, e);
  Q.bottomLeftCorner(e, o) = P.bottomLeftCorner(e, o);
  Q.bottomRightCorner(e, e) = P.bottomRightCorner(e, e);
  return Q;
}

Eigen::MatrixXd insertBlock(const Eigen::MatrixXd& P, int o, int k) {
  const int n = static_cast<int>(P.rows());
  const int e = n - o;
  Eigen::MatrixXd Q = Eigen::MatrixXd::Zero(n + k, n + k);
  Q.topLeftCorner(o, o) = P.topLeftCorner(o, o);
  Q.topRightCorner(o, e) = P.topRightCorner(o, e);
  Q.bottomLeftCorner(e, o) = P.bottomLeftCorner(e, o);
  Q.bottomRightCorner(e, e) = P.bottomRightCorner(e, e);
  return Q;
}

int StateMean::tagIndex(int id) const {
  auto it = std::find(tag_ids_.begin(), tag_ids_.end(), id);
  return it == tag_ids_.end() ? -1 : kImuDim + 6 * static_cast<int>(it - tag_ids_.begin());
}

int StateMean::tagOffsetIndex(int id) const {
  auto it = std::find(offset_ids_.begin(), offset_ids_.end(), id);
  if (it == offset_ids_.end()) return -1;
  return calibrationEnd() + (shared_offsets_ ? 3 : 0) + 6 * static_cast<int>(it - offset_ids_.begin());
}

int StateMean::cloneIndex(int64_t t_ns) const {
  const int c0 = dim() - 6 * static_cast<int>(clones_.size());
  for (size_t k = 0; k < clones_.size(); ++k)
    if (clones_[k].t_ns == t_ns) return c0 + 6 * static_cast<int>(k);
  return -1;
}

const Clone& StateMean::clone(int64_t t_ns) const {
  for (const Clone& c : clones_)
    if (c.t_ns == t_ns) return c;
  throw std::out_of_range("StateMean::clone: no clone of that frame");
}

StateMean StateMean::boxplus(const Eigen::VectorXd& dx) const {
  StateMean y = *this;
  y.imu = ekf::boxplus(imu, dx.head<kImuDim>());
  for (size_t k = 0; k < tag_ids_.size(); ++k) {
    Pose& T = y.tags_[tag_ids_[k]];
    T = tagvio::boxplus(T, Vec6(dx.segment<6>(kImuDim + 6 * static_cast<int>(k))));
  }
  if (extrinsics_) y.extrinsics_ = tagvio::boxplus(*extrinsics_, Vec6(dx.segment<6>(extrinsicsIndex())));
  if (intrinsics_) {
    const int k = intrinsics_->numIntrinsics();
    y.intrinsics_->setIntrinsics(intrinsics_->intrinsics() + dx.segment(intrinsicsIndex(), k));
  }
  if (time_offset_) *y.time_offset_ += dx(timeOffsetIndex());
  if (tag_scale_) *y.tag_scale_ += dx(tagScaleIndex());
  if (shared_offsets_) *y.shared_offsets_ += dx.segment<3>(sharedOffsetIndex());
  for (int id : offset_ids_) y.offsets_[id] += dx.segment<6>(tagOffsetIndex(id));
  const int c0 = dim() - 6 * static_cast<int>(clones_.size());
  for (size_t k = 0; k < clones_.size(); ++k)
    y.clones_[k].T_ref_imu = tagvio::boxplus(clones_[k].T_ref_imu, Vec6(dx.segment<6>(c0 + 6 * static_cast<int>(k))));
  return y;
}

void EkfState::reset(const ImuNominal& imu, const Mat17& P_imu) {
  const Pose calib = x.T_imu_cam_calib_;
  const CameraModel cam = x.camera_calib_;
  x = StateMean();
  x.T_imu_cam_calib_ = calib;
  x.camera_calib_ = cam;
  x.imu = imu;
  P = P_imu;
}

void EkfState::addTag(int id, const Pose& T, const Eigen::MatrixXd& C, const Mat6& P_tt) {
  // the slot goes after the other tags, before the extrinsics and clones
  const int o = kImuDim + 6 * x.numTags();
  const int e = dim() - o;
  Eigen::MatrixXd Q = insertBlock(P, o, 6);
  Q.block(o, 0, 6, o) = C.leftCols(o);
  Q.block(0, o, o, 6) = C.leftCols(o).transpose();
  Q.block(o, o + 6, 6, e) = C.rightCols(e);
  Q.block(o + 6, o, e, 6) = C.rightCols(e).transpose();
  Q.block<6, 6>(o, o) = 0.5 * (P_tt + P_tt.transpose());
  P = std::move(Q);
  x.tag_ids_.push_back(id);
  x.tags_[id] = T;
}

bool EkfState::removeTag(int id) {
  const int o = x.tagIndex(id);
  if (o < 0) return false;
  P = removeBlock(P, o, 6);
  x.tag_ids_.erase(std::find(x.tag_ids_.begin(), x.tag_ids_.end(), id));
  x.tags_.erase(id);
  return true;
}

void EkfState::addExtrinsics(const Pose& T_imu_cam, const Mat6& P_ee) {
  const int o = kImuDim + 6 * x.numTags();
  P = insertBlock(P, o, 6);
  P.block<6, 6>(o, o) = P_ee;
  x.extrinsics_ = T_imu_cam;
}

void EkfState::addIntrinsics(const Eigen::MatrixXd& P_kk) {
  // after the extrinsics, before the time offset
  const int o = kImuDim + 6 * x.numTags() + (x.extrinsics_ ? 6 : 0);
  const int k = x.camera_calib_.numIntrinsics();
  if (P_kk.rows() != k || P_kk.cols() != k) throw std::invalid_argument("EkfState::addIntrinsics: wrong P_kk size");
  P = insertBlock(P, o, k);
  P.block(o, o, k, k) = P_kk;
  x.intrinsics_ = x.camera_calib_;
}

void EkfState::addTimeOffset(double sigma_s) {
  // after the intrinsics, before the tag size scale
  const int o = x.calibrationEnd() - (x.tag_scale_ ? 1 : 0);
  P = insertBlock(P, o, 1);
  P(o, o) = sigma_s * sigma_s;
  x.time_offset_ = 0.0;
}

void EkfState::addTagScale(double sigma) {
  const int o = x.calibrationEnd();
  P = insertBlock(P, o, 1);
  P(o, o) = sigma * sigma;
  x.tag_scale_ = 1.0;
}

void EkfState::addSharedOffsets(const Vec3& sigma) {
  if (x.shared_offsets_) return;
  const int o = x.calibrationEnd();
  P = insertBlock(P, o, 3);
  P.block<3, 3>(o, o) = sigma.cwiseAbs2().asDiagonal();
  x.shared_offsets_ = Vec3::Zero();
}

void EkfState::addTagOffsets(int id, const Vec6& sigma) {
  if (x.offsets_.count(id)) return;
  // after the other offsets, before the clones
  const int o = dim() - 6 * static_cast<int>(x.clones_.size());
  P = insertBlock(P, o, 6);
  P.block<6, 6>(o, o) = sigma.cwiseAbs2().asDiagonal();
  x.offset_ids_.push_back(id);
  x.offsets_[id] = Vec6::Zero();
}

void EkfState::decayOffsets(const Vec3& phi_s, const Vec3& q_s, const Vec6& phi_t,
                            const std::function<Vec6(int)>& q_t) {
  auto scale = [this](int row, double phi, double q) {
    P.row(row) *= phi;
    P.col(row) *= phi;
    P(row, row) += q;
  };
  if (const int g = x.sharedOffsetIndex(); g >= 0) {
    *x.shared_offsets_ = x.shared_offsets_->cwiseProduct(phi_s);
    for (int j = 0; j < 3; ++j) scale(g + j, phi_s(j), q_s(j));
  }
  for (int id : x.offset_ids_) {
    const int o = x.tagOffsetIndex(id);
    x.offsets_[id] = x.offsets_[id].cwiseProduct(phi_t);
    const Vec6 q = q_t(id);
    for (int j = 0; j < 6; ++j) scale(o + j, phi_t(j), q(j));
  }
}

void EkfState::addClone(int64_t t_ns) {
  // the clone equals the current IMU pose: its rows are the pose rows, at the end of the state
  const int n = dim();
  Eigen::MatrixXd Q = insertBlock(P, n, 6);
  Q.bottomLeftCorner(6, n) = P.topRows<6>();
  Q.topRightCorner(n, 6) = P.leftCols<6>();
  Q.bottomRightCorner<6, 6>() = P.topLeftCorner<6, 6>();
  P = std::move(Q);
  x.clones_.push_back({t_ns, x.imu.T_ref_imu});
}

void EkfState::removeClone(size_t k) {
  P = removeBlock(P, dim() - 6 * static_cast<int>(x.clones_.size() - k), 6);
  x.clones_.erase(x.clones_.begin() + static_cast<long>(k));
}

Eigen::MatrixXd rotationNullspace(const StateMean& x, double g) {
  Eigen::MatrixXd N = Eigen::MatrixXd::Zero(x.dim(), 3);
  N.topRows<kImuDim>() = rotationNullspace(x.imu, g);
  auto pose = [&](int o, const Pose& T) {
    N.block<3, 3>(o, 0) = -hat(T.p);
    N.block<3, 3>(o + 3, 0) = T.R().transpose();
  };
  for (int id : x.tagIds()) pose(x.tagIndex(id), x.tag(id));
  for (const Clone& c : x.clones()) pose(x.cloneIndex(c.t_ns), c.T_ref_imu);
  return N;
}

Eigen::VectorXd scaleDirection(const StateMean& x) {
  if (x.tagScaleIndex() < 0) return Eigen::VectorXd();
  Eigen::VectorXd N = Eigen::VectorXd::Zero(x.dim());
  N.segment<3>(ImuBlock::kPosition) = x.imu.T_ref_imu.p;
  N.segment<3>(ImuBlock::kVelocity) = x.imu.v;
  for (int id : x.tagIds()) N.segment<3>(x.tagIndex(id)) = x.tag(id).p;
  for (const Clone& c : x.clones()) N.segment<3>(x.cloneIndex(c.t_ns)) = c.T_ref_imu.p;
  N(x.tagScaleIndex()) = x.tagScale();
  return N;
}

namespace {
// the directions correctWithReset carries along: the rotation's, and the scaling's when the scale is estimated
Eigen::MatrixXd carriedDirections(const StateMean& x, double g) {
  const Eigen::MatrixXd R = rotationNullspace(x, g);
  const Eigen::VectorXd S = scaleDirection(x);
  if (S.size() == 0) return R;
  Eigen::MatrixXd N(R.rows(), 4);
  N << R, S;
  return N;
}
}  // namespace

void EkfState::correctWithReset(const Eigen::VectorXd& dx, double g) {
  Eigen::MatrixXd N0 = carriedDirections(x, g);
  // the reset of a right-perturbed attitude: the error e about R0, of mean d (the correction) and deviation u,
  // re-expressed about R1 = R0 Exp(d): Exp(d + u) = Exp(d) Exp(Jr(d) u), so e' = Jr(d) u on its rows of P (and N0)
  auto reset = [&](int o) {
    const Mat3 G = rightJacobianSO3(dx.segment<3>(o + 3));
    P.middleRows<3>(o + 3) = (G * P.middleRows<3>(o + 3)).eval();
    P.middleCols<3>(o + 3) = (P.middleCols<3>(o + 3) * G.transpose()).eval();
    N0.middleRows<3>(o + 3) = (G * N0.middleRows<3>(o + 3)).eval();
  };
  reset(0);
  for (int id : x.tagIds()) reset(x.tagIndex(id));
  if (const int e = x.extrinsicsIndex(); e >= 0) reset(e);
  for (const Clone& c : x.clones()) reset(x.cloneIndex(c.t_ns));
  correct(dx);
  // what the reset leaves of N1 - N0 (the rows of the positions, the velocity and gravity): Psi = I + dN W,
  // W = (N0^T N0)^-1 N0^T, Psi P Psi^T = P + dN (W P) + (W P)^T dN^T + dN M dN^T with M = W P W^T, i.e. the
  // symmetric rank-6 update P + dN Y^T + Y dN^T, Y = (W P)^T + dN M / 2, on the lower triangle only
  const Eigen::MatrixXd dN = carriedDirections(x, g) - N0;
  const int k = static_cast<int>(N0.cols());
  const Eigen::LDLT<Eigen::MatrixXd> G(N0.transpose() * N0);
  const Eigen::MatrixXd WPt = G.solve(N0.transpose() * P).transpose();
  Eigen::MatrixXd M = G.solve(N0.transpose() * WPt);  // = W P W^T (symmetric)
  M = 0.5 * (M + M.transpose()).eval();
  Eigen::MatrixXd U(P.rows(), 2 * k), V(P.rows(), 2 * k);
  U << dN, WPt + 0.5 * dN * M;
  V << U.rightCols(k), dN;
  P.triangularView<Eigen::Lower>() += U * V.transpose();
  P.triangularView<Eigen::StrictlyUpper>() = P.transpose();
}

void EkfState::symmetrise() { P = 0.5 * (P + P.transpose()).eval(); }

}  // namespace tagvio::ekf
