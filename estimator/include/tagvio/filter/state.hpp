#pragma once
/// @file state.hpp
/// The filter's state: mean and covariance of an error-state EKF on the manifold, with named blocks that own the
/// index bookkeeping. Layout of the error state (docs/filter.md, "State"):
///
///   [ IMU 17 | tag 6 per estimated tag | extrinsics T_imu_cam 6 (optional) | intrinsics 4 + distortion (optional)
///     | camera time offset 1 (optional) | tag size scale 1 (optional) | shared corner offsets 3 (optional) | corner offsets 6 per seen tag
///     (optional) | clone 6 per cloned IMU pose ]
///
/// IMU block: dp 0..2, dθ 3..5, dv 6..8, dba 9..11, dbg 12..14, dg 15..16 (ImuBlock). Tags are in slot order
/// (tagIds()); slots are compacted when a tag is removed. Corner offsets exist only with the Gauss-Markov corner
/// model (corner_noise_model.hpp): the shared block once, a tag's block from its first view on, for every seen tag
/// (estimated, fixed or the reference), in order of first view (offsetIds()); they are plain vectors (x [+] d =
/// x + d). Clones are cloned IMU poses of past frames, in time order, kept while a new tag waits for its
/// multi-view initialisation.
///
/// PERTURBATION CONVENTION (one for the whole filter, geometry.hpp): right perturbation on the local tangent,
///   pose  T [+] [dp; dθ] = (p + dp, R Exp(dθ)),   vectors x [+] d = x + d,   gravity R_g [+] dg = R_g Exp([dg; 0]).
/// The covariance P is the covariance of that error state.
#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/geometry.hpp"
#include "tagvio/filter/propagation.hpp"

namespace tagvio::ekf {

/// Offsets of the IMU block's parts in the error state.
struct ImuBlock {
  static constexpr int kPosition = 0;
  static constexpr int kAttitude = 3;
  static constexpr int kPose = 0;  ///< [dp; dθ], 6
  static constexpr int kVelocity = 6;
  static constexpr int kAccelBias = 9;
  static constexpr int kGyroBias = 12;
  static constexpr int kGravity = 15;  ///< 2
};

/// Online camera-IMU extrinsics (YAML `filter: extrinsics:`): whether T_imu_cam is a state block, its initial
/// sigmas per axis.
struct ExtrinsicsOptions {
  bool estimate = false;
  double sigma_pos = 0.005;  ///< [m]
  double sigma_rot = 0.005;  ///< [rad]
};

/// Online camera intrinsics (YAML `filter: intrinsics:`): whether [fx fy cx cy distortion...]
/// (CameraModel::intrinsics()) is a state block, its initial sigmas. No process noise: they are constants.
struct IntrinsicsOptions {
  bool estimate = false;
  double sigma_focal_px = 5.0;     ///< fx, fy [px]
  double sigma_center_px = 5.0;    ///< cx, cy [px]
  double sigma_distortion = 0.01;  ///< each distortion coefficient [-]
};

/// Online camera-IMU time offset (YAML `filter: time_offset:`): whether the correction `dt` to the calibration's
/// timeshift_cam_imu is a state (a frame stamped t on the IMU clock was taken at t + dt), its initial sigma.
struct TimeOffsetOptions {
  bool estimate = false;
  double sigma_s = 0.01;  ///< [s]
};

/// Online tag size (YAML `filter: tag_size:`): whether one scale s on every tag's configured size is a state (a tag
/// of configured edge a has the edge s a), its initial sigma. The IMU makes it observable: a wrong size scales the
/// whole visual geometry, and the accelerometer's double integral does not follow. No process noise: it is a
/// constant.
struct TagSizeOptions {
  bool estimate = false;
  double sigma = 0.1;  ///< of s [-]
};

/// A cloned IMU pose: T_ref_imu at the frame t_ns.
struct Clone {
  int64_t t_ns = 0;
  Pose T_ref_imu;
};

/// The mean: IMU part, estimated tags, optional extrinsics and clones, and where each sits in the error state.
class StateMean {
 public:
  ImuNominal imu;

  int dim() const {
    return calibrationEnd() + (shared_offsets_ ? 3 : 0) + 6 * static_cast<int>(offset_ids_.size()) +
           6 * static_cast<int>(clones_.size());
  }
  int numTags() const { return static_cast<int>(tag_ids_.size()); }

  /// Ids of the estimated tags, in slot order.
  const std::vector<int>& tagIds() const { return tag_ids_; }
  bool hasTag(int id) const { return tags_.count(id) > 0; }
  const Pose& tag(int id) const { return tags_.at(id); }
  /// First error-state row of tag `id`, -1 if it is not estimated.
  int tagIndex(int id) const;

  /// T_imu_cam: estimated (extrinsicsIndex() >= 0) or the calibration.
  const Pose& T_imu_cam() const { return extrinsics_ ? *extrinsics_ : T_imu_cam_calib_; }
  void setCalibratedExtrinsics(const Pose& T_imu_cam) { T_imu_cam_calib_ = T_imu_cam; }
  /// First row of the extrinsics block, -1 if not estimated.
  int extrinsicsIndex() const { return extrinsics_ ? kImuDim + 6 * numTags() : -1; }

  /// The camera: with estimated intrinsics (intrinsicsIndex() >= 0) the calibration's model with the estimated
  /// [fx fy cx cy distortion...], else the calibration.
  const CameraModel& camera() const { return intrinsics_ ? *intrinsics_ : camera_calib_; }
  void setCalibratedCamera(const CameraModel& cam) { camera_calib_ = cam; }
  /// First row of the intrinsics block (camera().numIntrinsics() rows), -1 if not estimated.
  int intrinsicsIndex() const { return intrinsics_ ? kImuDim + 6 * numTags() + (extrinsics_ ? 6 : 0) : -1; }

  /// Correction to the calibration's camera-IMU time shift [s]: a frame stamped t (IMU clock) was taken at t + dt.
  /// 0 when not estimated.
  double timeOffset() const { return time_offset_ ? *time_offset_ : 0.0; }
  /// Row of the time offset, -1 if not estimated.
  int timeOffsetIndex() const { return time_offset_ ? calibrationEnd() - 1 - (tag_scale_ ? 1 : 0) : -1; }

  /// Scale s on every tag's configured size (TagSizeOptions); 1 when not estimated.
  double tagScale() const { return tag_scale_ ? *tag_scale_ : 1.0; }
  /// Row of the tag size scale, -1 if not estimated.
  int tagScaleIndex() const { return tag_scale_ ? calibrationEnd() - 1 : -1; }

  /// The shared corner offsets (shift u, shift v, scale [px]); first row, -1 if not in the state.
  const Vec3& sharedOffsets() const { return shared_offsets_ ? *shared_offsets_ : kZero3; }
  int sharedOffsetIndex() const { return shared_offsets_ ? calibrationEnd() : -1; }
  /// Ids with corner offsets, in state order; a tag's offsets (the 6 mode coordinates [px]) and first row (-1 if
  /// none).
  const std::vector<int>& offsetIds() const { return offset_ids_; }
  const Vec6& tagOffsets(int id) const { return offsets_.at(id); }
  int tagOffsetIndex(int id) const;

  const std::vector<Clone>& clones() const { return clones_; }
  /// First row of the clone of frame t_ns, -1 if none.
  int cloneIndex(int64_t t_ns) const;
  /// The clone of frame t_ns (must exist).
  const Clone& clone(int64_t t_ns) const;

  /// x [+] dx over the whole layout.
  StateMean boxplus(const Eigen::VectorXd& dx) const;

 private:
  friend class EkfState;
  /// One past the last row of the calibration blocks (extrinsics, intrinsics, time offset, tag size scale).
  int calibrationEnd() const {
    return kImuDim + 6 * numTags() + (extrinsics_ ? 6 : 0) + (intrinsics_ ? intrinsics_->numIntrinsics() : 0) +
           (time_offset_ ? 1 : 0) + (tag_scale_ ? 1 : 0);
  }
  std::map<int, Pose> tags_;
  std::vector<int> tag_ids_;
  std::optional<Pose> extrinsics_;
  Pose T_imu_cam_calib_;
  std::optional<CameraModel> intrinsics_;
  CameraModel camera_calib_;
  std::optional<double> time_offset_;
  std::optional<double> tag_scale_;
  std::optional<Vec3> shared_offsets_;
  std::vector<int> offset_ids_;
  std::map<int, Vec6> offsets_;
  static inline const Vec3 kZero3 = Vec3::Zero();
  std::vector<Clone> clones_;
};

/// Mean and covariance. Every change of the layout goes through these members, which keep P consistent.
class EkfState {
 public:
  StateMean x;
  Eigen::MatrixXd P;

  int dim() const { return static_cast<int>(P.rows()); }

  /// Start: the IMU block alone with covariance P_imu (17x17).
  void reset(const ImuNominal& imu, const Mat17& P_imu);
  /// Add a tag (slot after the other tags) with cross-covariance C (6 x dim(), w.r.t. the current layout) and
  /// covariance P_tt. Replaces nothing: the tag must not be estimated yet.
  void addTag(int id, const Pose& T_ref_tag, const Eigen::MatrixXd& C, const Mat6& P_tt);
  /// Marginalise a tag out. Returns false if it is not estimated.
  bool removeTag(int id);
  /// Estimate the extrinsics from now on, uncorrelated, with covariance P_ee.
  void addExtrinsics(const Pose& T_imu_cam, const Mat6& P_ee);
  /// Estimate the intrinsics of the calibrated camera from now on, uncorrelated, with covariance P_kk
  /// (numIntrinsics() square).
  void addIntrinsics(const Eigen::MatrixXd& P_kk);
  /// Estimate the time offset from now on, zero mean, uncorrelated, with sigma [s].
  void addTimeOffset(double sigma_s);
  /// Estimate the tag size scale from now on, mean 1, uncorrelated, with sigma [-].
  void addTagScale(double sigma);
  /// Add the shared corner offsets, zero mean, uncorrelated, with stationary sigmas [px].
  void addSharedOffsets(const Vec3& sigma);
  /// Add tag `id`'s corner offsets (after the other offsets), zero mean, uncorrelated, sigmas [px].
  void addTagOffsets(int id, const Vec6& sigma);
  /// Gauss-Markov step of every offset: x <- phi x, P rows and columns scaled by phi, plus q on the diagonal (per
  /// coordinate: shared phi_s / q_s, each tag's phi_t / q_t(id)).
  void decayOffsets(const Vec3& phi_s, const Vec3& q_s, const Vec6& phi_t, const std::function<Vec6(int)>& q_t);
  /// Clone the current IMU pose as the pose of frame t_ns (exactly correlated with it).
  void addClone(int64_t t_ns);
  /// Marginalise the clones for which keep(t_ns) is false.
  template <typename Keep>
  void pruneClones(Keep keep) {
    for (size_t k = x.clones_.size(); k-- > 0;)
      if (!keep(x.clones_[k].t_ns)) removeClone(k);
  }
  /// Apply a correction to the mean.
  void correct(const Eigen::VectorXd& dx) { x = x.boxplus(dx); }
  /// Apply a correction to the mean, with the covariance re-expressed at the corrected mean (docs/filter.md,
  /// "Observability constraint"): the rows of each attitude (IMU, tags, extrinsics, clones) by the reset Jr(d),
  /// d its correction; then the direction of a rotation of the whole estimate about the reference origin carried
  /// along, P <- Psi P Psi^T with Psi = I + (N1 - N0') (N0'^T N0')^-1 N0'^T, N0' the reset rotationNullspace
  /// before and N1 the one after (Psi N0' = N1); with an estimated tag size scale, N also holds scaleDirection.
  void correctWithReset(const Eigen::VectorXd& dx, double g);
  /// P <- (P + P^T) / 2.
  void symmetrise();

 private:
  void removeClone(size_t k);
};

/// Error-state directions (dim() x 3) of a small rotation phi of the whole estimate about the reference origin:
/// the IMU rows of rotationNullspace(ImuNominal), each tag's and clone's pose rows dp = -hat(p), dθ = R^T, zero for
/// the extrinsics, intrinsics, time offset and corner offsets (they live in the rig's frames). An estimated tag's
/// corners are unchanged by it: H N = 0 for every tag but the reference.
Eigen::MatrixXd rotationNullspace(const StateMean& x, double g);

/// Error-state direction (dim() x 1) of a scaling of the whole estimate about the reference origin, with an
/// estimated tag size scale s (else empty): every position (IMU, tags, clones) dp = p, the velocity dv = v, the
/// scale ds = s, zero elsewhere (the extrinsics' lever arm is metric). The corners are unchanged by it but for the
/// lever arm: only the IMU sees it.
Eigen::VectorXd scaleDirection(const StateMean& x);

/// P with rows and columns [o, o + k) removed / with k zero rows and columns inserted before o.
Eigen::MatrixXd removeBlock(const Eigen::MatrixXd& P, int o, int k);
Eigen::MatrixXd insertBlock(const Eigen::MatrixXd& P, int o, int k);

}  // namespace tagvio::ekf
