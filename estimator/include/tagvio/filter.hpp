#pragma once
/// @file filter.hpp
/// TagEkf: error-state EKF on the manifold over IMU samples and AprilTag corners, with online 6-DoF tag poses.
///
/// FRAMES. The workspace frame "ref" is the frame of the reference tag (FilterConfig::reference_tag_id, default the
/// first tag seen), or the frame of a loaded map. The reference tag is not in the state: it is the identity by
/// definition, which removes the gauge freedom (global position and yaw), so every state is observable.
/// Gravity in ref is estimated: g_ref = R_g * (0, 0, -g), R_g in SO(3) perturbed as R_g Exp([d1, d2, 0]) (yaw about g
/// is meaningless, so its error state has 2 dimensions).
///
/// STATE (mean) and ERROR STATE, right perturbation as in geometry.hpp (T [+] [dp; dtheta] = (p + dp, R Exp(dtheta))):
///
///   index  0..2  dp     position of imu in ref [m]          p  [+] dp
///          3..5  dth    attitude R_ref_imu [rad]              R  Exp(dth)
///          6..8  dv     velocity of imu in ref [m/s]          v  + dv
///          9..11 dba    accelerometer bias [m/s^2]            ba + dba
///         12..14 dbg    gyroscope bias [rad/s]                bg + dbg
///         15..16 dg     gravity direction [rad]               R_g Exp([dg; 0])
///         17 + 6k ..    tag k: T_ref_tag [dp; dth]  (slot k of tagIds(); slots are compacted on removal)
///         then 6        T_imu_cam [dp; dth]  (only with FilterConfig::estimate_extrinsics)
///         then per tag corner offsets c [px] (only with corner_offset_sigma_px > 0), c + dc: 8 (u0 v0 .. u3 v3)
///               with corner_offset_model corners, 6 rigid-mode coordinates (cornerModeBasis) with modes
///
/// The number of tags is unbounded (dynamic Eigen), ids are any int.
///
/// PROPAGATION, per pair of IMU samples, with the measured rate and specific force taken constant over the interval
/// (midpoint of the two samples, biases removed: w = (w0 + w1)/2 - bg, a = (a0 + a1)/2 - ba). The mean is integrated
/// in closed form (exact for constant body-frame w and a; Forster et al., "On-Manifold Preintegration", TRO 2017,
/// and the SO(3) Gamma functions of Barrau & Bonnabel, "A Mathematical Framework for IMU Error Propagation with
/// Applications to Preintegration", ICRA 2020):
///
///   R+ = R Exp(w dt)
///   v+ = v + g dt + R Gamma1(w dt) a dt
///   p+ = p + v dt + 1/2 g dt^2 + R Gamma2(w dt) a dt^2
///   Gamma1(phi) = sum_n phi^n / (n+1)! = Jl(phi),  Gamma2(phi) = sum_n phi^n / (n+2)!   (phi^n: powers of hat(phi))
///
/// Error-state dynamics (continuous): d(dp) = dv, d(dth) = -[w]x dth - dbg - n_g,
/// d(dv) = -R [a]x dth - R dba + Jg dg - R n_a, d(dba) = n_ba, d(dbg) = n_bg, with Jg = d g_ref / d dg.
/// Discretised as Phi = I + A dt + 1/2 (A dt)^2 with A evaluated at the interval midpoint (R_mid = R Exp(w dt/2)),
/// which makes Phi second-order exact for the time-varying system. Qd = G Qc G^T dt from the Kalibr densities
/// (sigma_g^2, sigma_a^2 white noise on dth / dv; sigma_bg^2, sigma_ba^2 random walks).
/// Only the IMU block and its cross terms change (tags and extrinsics are static); Phi and Qd are accumulated over the
/// samples between two frames and applied to the covariance once per frame (same result, cheaper).
/// OBSERVABILITY CONSTRAINT (observability_constraint, on by default; needs update_iterations 1). A rotation phi of
/// the whole estimate about the reference origin (R -> Exp(phi) R, p, v, g_ref rotated alike; ekf::rotationNullspace
/// N(x): dp = -[p]x, dth = R^T, dv = -[v]x, dg = -Jg^T [g_ref]x / g^2) is invisible to the IMU and to every tag but
/// the reference, which sees it only through its own perspective: weakly when it is small and far. The exact
/// transition carries N(x_k) to N(x_k+1); the one computed along the corrected mean does not carry N at the point
/// where the last frame's updates were linearised (x_lin, before them), and the EKF gains information along phi
/// from every correction (on room/fast, started from a 16 cm tag at 3 m with a 19 deg attitude sigma: pose NEES
/// 300-450 after 20 s). With the constraint, the attitude columns of the frame-to-frame Phi are solved so that
/// Phi N(x_lin) = N(x) exactly (the attitude row becomes R^T R_lin, the first-estimate transition; the structured
/// OC-EKF of Hesch et al., "Consistency analysis and improvement of vision-aided inertial navigation", TRO 2014,
/// for this nullspace). Measured: docs/accuracy.md, room section. The iterated update linearises the corners at
/// the corrected state, which is where the plain transition starts, so the two are not combined. With the
/// constraint, the known tags of a frame are all linearised at the frame's prior x_lin (the point the constraint
/// assumes): sequential in P and in the accumulated correction (tag k's residual r_k - H_k dx_acc, gated on its NIS
/// given the tags accepted before it), the mean moved once after the last; equal to one stacked update at x_lin.
///
/// UPDATE, one 8-row update per detected tag: corner i predicted by
///   p_cam = T_imu_cam^-1 * T_ref_imu^-1 * T_ref_tag * tagCornerInTag(i, size),  u = CameraModel::project(p_cam)
/// (distortion included: the measurement is the raw distorted corner pixel), R = sigma_px^2 I8, analytic Jacobians.
/// Before any use (update, PnP, start-up), each corner is moved corner_bias_px outward along the direction from
/// the detection's corner centroid: AprilTag's quad corners sit a roughly constant ~0.2 px inside the true ones on
/// the real EuRoC AprilGrid (measured in docs/accuracy.md), which otherwise shrinks every tag by ~1 % at 1 m and
/// inflates the map by that much against the IMU's metric scale. Default 0.
/// CORNER OFFSETS (corner_offset_sigma_px > 0): the detector's errors are correlated from frame to frame; each tag
/// seen gets offset states, first-order Gauss-Markov: between frames c_j <- phi_j c_j with phi_j = exp(-dt / T_j),
/// covariance rows/columns scaled by phi_j plus (1 - phi_j^2) sigma_j^2; corners predicted as project(...) + B c.
/// corner_offset_model corners: 8 states, B = I8, one sigma and T. modes: 6 states (3, the shift/scale ones, when
/// corner_offset_rotation_sigma_px is 0), B = the first 6 (3) columns of cornerModeBasis(z, H_tag)
/// (orthonormal: shift u, shift v, scale, then the three tag rotations with those removed, evaluated at the
/// prediction like H), sigma/T of the shift/scale three and of the rotation three. White part: R = sigma_px^2 I8,
/// or per mode group with sigma_shift_scale_px / sigma_rotation_px (cornerCovariance). PnP and new-tag tests use
/// singleViewSigma(), the RMS over the 8 coordinates of white plus stationary offset variance.
/// COMMON OFFSETS (corner_offset_common_sigma_px > 0, modes model): 3 more Gauss-Markov states g after the
/// extrinsics, shared by every tag: corners predicted as project(...) + B c + Qs g, Qs = the tag's shift/scale
/// columns of cornerModeBasis. A new tag's block depends on g through its PnP view (-G Qs g, initTagFrom).
/// Kalman update (kalmanUpdate): S = H P H^T + R, LLT solve (no explicit inverse), Joseph form computed as two rank-8
/// corrections, re-symmetrised. With update_iterations > 1 (default 1; 3 in config/vi_sensor.yaml, without the
/// observability constraint) the update is iterated (Gauss-Newton): gated on
/// the NIS at the prior, then the corners are re-linearised at x0 [+] dx_i, dx_{i+1} = K_i (r_i + H_i dx_i), and the
/// covariance comes from the last linearisation (dense scene: pose ANEES mean/d 8.2 -> 3.4). Chi-square gate on NIS = r^T S^-1 r (default 26.12 = chi2_8(0.999)); a tag seen
/// but predicted behind the camera counts as gated. After max_consecutive_rejections gated updates in a row:
///  - if another tag of the same frame was accepted, the pose is fine and the tag is wrong: an estimated tag is
///    re-initialised from PnP (slot marginalised, re-added); a fixed one re-seeds the IMU pose (below);
///  - if no tag of the frame was accepted, the IMU pose is lost (long outage, IMU glitch): it is re-seeded from the
///    best-known rejected tag (fixed, else smallest position covariance) as T_ref_tag * T_cam_tag^-1 * T_imu_cam^-1,
///    covariance by augmentation (tag and extrinsics cross terms kept), velocity reset to 0 +- init_sigma_velocity;
///    of the two IPPE solutions, the one under which the frame's other known tags reproject best. Unless that pose
///    and the estimate agree within their summed covariance (Mahalanobis^2 < ekf::kRelocaliseAgreeChi2): then the
///    view does not show the estimate is lost, only that it is overconfident (a small far tag's PnP is worse
///    determined than the estimate), and the mean is kept, the pose covariance widened by the view's chain
///    covariance and the velocity's by init_sigma_velocity^2 (room/fast: docs/accuracy.md, session 5).
/// The covariance is checked by LLT after each frame's updates; failure throws RuntimeFailure.
///
/// NEW TAG (observeNewTag): only from a view whose best PnP attitude sigma (RMS of 3 axes) is below
/// init_tag_max_rot_sigma (default off; 0.02 rad in config/vi_sensor.yaml: a far or small tag's single-view PnP is far
/// from Gaussian, and its linearised prior made the dense Monte Carlo 3x overconfident). Both IPPE solutions (solveTagPnp). If the view alone tells them apart (fit chi-square
/// 4 rms^2 / sigma_px^2 of the worse exceeds the better's by 13.82, a likelihood ratio of 1000) the better one is
/// used at once. Otherwise both T_ref_tag hypotheses (composed with the current pose, covariance of that chain) are
/// kept and each later view adds -2 log likelihood (NIS + log det S, S from the pose, hypothesis and pixel
/// covariances) to each; when the two totals differ by more than 13.82 the tag is initialised from that view's
/// IPPE solution closest in rotation to the winner. If neither hypothesis passes the gate in a view, they are
/// replaced by that view's. (Re-initialisation after rejections uses pnpPose: the lower RMS, or within
/// pnp_ambiguity_px the solution whose face normal points more towards the camera.)
/// T_ref_tag = T_ref_imu * T_imu_cam * T_cam_tag, covariance by EKF augmentation:
///   P_tt = Jx P_xx Jx^T + Jpnp Sigma_pnp Jpnp^T,  P_tx = Jx P_xx   (x = IMU pose and, if estimated, extrinsics).
/// Multi-view (init_tag_window_s > 0; 1 s in config/vi_sensor.yaml, library default 0): a tag none of whose single
/// views meets init_tag_max_rot_sigma keeps its views of the last init_tag_window_s; the IMU pose of each such frame
/// is cloned into the state (6 static dims at the end, one clone per frame shared by all pending tags, exactly
/// correlated with the pose when made, updated with the rest of the state, dropped when no kept view refers to it).
/// From 3 views on, the planar-pose basin is decided by Gauss-Newton fits of T_ref_tag to all views at the clones'
/// means (corner covariance sigma^2 I + H_x P_clone H_x^T), seeded from this view's IPPE solutions and the previous
/// fit's basins: plausible (whitened RMS < 3) and better than every other basin by 13.82. The tag then enters by
/// delayed initialisation against the clones (as in MSCKF / OpenVINS): stacking r = H_x e_x + H_t e_T + n over the
/// views and H_t = Q1 R1 (QR), e_T = -R1^-1 Q1^T (H_x e_x + n), so
///   P_tt = A P A^T + sigma^2 (R1^T R1)^-1,  P_tx = -A P,  A = R1^-1 Q1^T H_x,
/// if its attitude sigma meets init_tag_max_rot_sigma (the Q2 rows, information on the clones only, are dropped).
/// Dense measurement-level Monte Carlo: 18 of 24 tags mapped instead of 4, every quantity consistent
/// (docs/results/README.md). With corner-offset states the fit takes sigma_px and their sigma together as white.
///
/// START-UP at the first frame that sees the reference tag (or a tag of a loaded map) with an unambiguous PnP (the
/// other IPPE solution's fit chi-square exceeds the better one's by chi2_2(0.999) = 13.82 at sigma_px) and a PnP
/// attitude sigma below init_anchor_max_rot_sigma (of several such tags, the best-determined one; after
/// init_anchor_max_wait_s from the first unambiguous anchor view, if set, below 1.5x the best sigma seen so far,
/// doubled per further wait period): T_ref_imu from
/// its PnP composed
/// with T_imu_cam^-1 (covariance by the same augmentation), gravity direction from the mean accelerometer of the last
/// gravity_window_s (specific force = -g at rest). Its sigma per tilt axis is
///   sqrt(spread^2 + sigma_ba0^2 + a_m^2) / g,  floored at init_sigma_gravity_min,
/// with `spread` the RMS deviation of the window's accelerometer samples from their mean (it captures motion during
/// the window; a bias of sigma_ba0 tilts the estimate by sigma_ba0 / g) and a_m = max(init_sigma_motion_accel,
/// | |a_mean| - g |) the mean motion acceleration over the window, which the accelerometer mean contains: the
/// window is short and the start moving (handheld), and without that term the 50-run table Monte Carlo had
/// velocity ANEES ~20 (d = 3) at t ~ 2 s. Velocity and biases from the configured
/// initial sigmas. Tags seen in the same frame are initialised right after. Before start-up, IMU samples are buffered
/// (a window of 2 gravity_window_s).
///
/// BATCH START-UP (startup_window_s > 0, 1 s in config/vi_sensor.yaml; filter_startup.cpp): the first frame from
/// which the above would start opens a window instead; frames are buffered until it has lasted startup_window_s
/// and its last frame sees a known tag (else, after 3 windows, it starts over). The 17-dim IMU state x0 at the
/// window's first frame is then solved by Levenberg-Marquardt on
///   sum over the window's views of known tags |corners - project(x_k)|^2 / sigma_px^2
///   + |v0 / sigma_v0|^2 + |ba / sigma_ba0|^2 + |bg / sigma_bg0|^2 + |dg / s_dir|^2,
/// x_k = x0 carried to frame k by the filter's own closed-form integration of the buffered IMU samples (known
/// tags: the anchor, i.e. the future reference, or the fixed map), numerical Jacobians, from the single-view
/// start above as the first guess and again from the anchor view's other planar-pose solution: the lower cost wins
/// if the other is worse by 13.82 (likelihood ratio 1000), else the window starts over. The EKF starts at the window's last frame with x_end = x0 carried there and
/// P = F (J^T J)^-1 F^T (F = d x_end / d x0, numerical); a fit with RMS whitened corner residual above 3 (a wrong
/// basin) is discarded and the window starts over. The window's IMU noise is not added (that made the start
/// underconfident). Measured over 20 seeds of table/handheld (StartupWindow test): start position error 7.8 mm
/// (single-view start 31.8 mm), ANEES pose 5.0 (d = 6), velocity 3.1 (d = 3; single view 0.12, a 1 m/s prior).
///
/// OUTPUTS: the mean is propagated at every IMU sample, so state() is the low-latency IMU-rate estimate;
/// stateAtLastFrame() is the estimate right after the last frame's updates. The stream must be time-ordered.
#include <cmath>
#include <cstdint>
#include <map>
#include <optional>
#include <vector>
#include <array>

#include <Eigen/Core>

#include "tagvio/filter_config.hpp"
#include "tagvio/sensor.hpp"
#include "tagvio/tag_map.hpp"
#include "tagvio/pnp.hpp"

namespace tagvio {

/// Estimate at one time.
struct FilterState {
  int64_t t_ns = 0;       ///< IMU clock [ns]
  Pose T_ref_imu;         ///< IMU pose in ref [m]
  Vec3 v_ref = Vec3::Zero();      ///< IMU velocity in ref [m/s]
  Vec3 body_rate = Vec3::Zero();  ///< gyro - b_g, in imu [rad/s]
  Vec3 accel_bias = Vec3::Zero(); ///< [m/s^2]
  Vec3 gyro_bias = Vec3::Zero();  ///< [rad/s]
  Vec3 g_ref = Vec3::Zero();      ///< gravity in ref [m/s^2]
  Pose T_imu_cam;                 ///< camera in imu (estimated or calibrated) [m]
};

/// One tag update attempt.
struct UpdateRecord {
  int64_t t_ns = 0;
  int tag_id = -1;
  double nis = 0.0;       ///< r^T S^-1 r [-]
  bool accepted = false;  ///< passed the chi-square gate
  bool reinitialised = false;  ///< this detection re-initialised the tag
  Eigen::Matrix<double, 8, 1> innovation = Eigen::Matrix<double, 8, 1>::Zero();  ///< measured - predicted [px]
};

struct FilterCounters {
  long imu_samples = 0;
  long frames = 0;
  long frames_with_detections = 0;
  long detections = 0;          ///< tag detections received
  long updates_accepted = 0;
  long outliers_gated = 0;
  long reinitialisations = 0;
  long tags_initialised = 0;    ///< new tags added (re-inits not counted)
  long frames_skipped = 0;      ///< frames before start-up or out of time order
  long anchor_views = 0;        ///< unambiguous views of an eligible anchor tag seen before start-up
  double best_anchor_rot_sigma = -1.0;  ///< smallest PnP attitude sigma of those views [rad]; -1 if none
  int64_t start_t_ns = -1;      ///< time of the frame at which the filter started; -1 if it has not
  bool anchor_wait_expired = false;  ///< started from a view above init_anchor_max_rot_sigma (init_anchor_max_wait_s)
};

/// Free functions of the filter maths, exposed for tests.
namespace ekf {

constexpr int kImuDim = 17;
/// The two planar-pose (IPPE) solutions of a tag are told apart when their -2 log likelihoods differ by more than
/// this (likelihood ratio 1000, = chi2_2(0.999)).
constexpr double kPnpDecisionChi2 = 13.82;
/// A lost-pose re-seed (TagEkf::relocalise) keeps the mean and widens the pose instead when the tag's PnP pose and
/// the estimate agree within their combined covariance: chi2_6(0.999).
constexpr double kRelocaliseAgreeChi2 = 22.46;
using Mat17 = Eigen::Matrix<double, kImuDim, kImuDim>;
using Vec8 = Eigen::Matrix<double, 8, 1>;
using Mat8x6 = Eigen::Matrix<double, 8, 6>;

/// IMU part of the mean.
struct ImuNominal {
  Pose T_ref_imu;
  Vec3 v = Vec3::Zero();
  Vec3 ba = Vec3::Zero();
  Vec3 bg = Vec3::Zero();
  Quat R_g = Quat::Identity();
};

/// Gamma1(phi) = Jl(phi), Gamma2(phi) = sum phi^n/(n+2)! (see file doc).
Mat3 gamma1(const Vec3& phi);
Mat3 gamma2(const Vec3& phi);
/// g_ref = R_g (0, 0, -g) and its 3x2 Jacobian w.r.t. dg.
Vec3 gravityRef(const Quat& R_g, double g);
Eigen::Matrix<double, 3, 2> gravityJacobian(const Quat& R_g, double g);
/// Apply a 17-dim error state to an ImuNominal.
ImuNominal boxplus(const ImuNominal& x, const Eigen::Matrix<double, kImuDim, 1>& d);
/// x2 [-] x1 (17-dim).
Eigen::Matrix<double, kImuDim, 1> boxminus(const ImuNominal& x2, const ImuNominal& x1);

/// IMU sample at time t by linear interpolation between a and b (b's values if they share a time stamp).
ImuSample interpolateImu(const ImuSample& a, const ImuSample& b, int64_t t);
/// Closed-form mean propagation over dt [s] with measured gyro [rad/s] and accel [m/s^2] (biases not yet removed).
ImuNominal propagateMean(const ImuNominal& x, const Vec3& gyro, const Vec3& accel, double dt, double g);
/// Error-state transition Phi (17x17) of that step, and the discrete noise Qd (may be null).
Mat17 propagationJacobian(const ImuNominal& x, const Vec3& gyro, const Vec3& accel, double dt, double g,
                          const ImuNoise& noise, Mat17* Qd = nullptr);

/// Error-state directions (17x3) of a small rotation phi of the whole estimate about the reference origin
/// (R -> Exp(phi) R, p -> Exp(phi) p, v -> Exp(phi) v, g -> Exp(phi) g): dp = -hat(p), dth = R^T, dv = -hat(v),
/// dg = -Jg^T hat(g_ref) / |g|^2, biases 0. The IMU measurements cannot see it; only the reference tag's views can.
Eigen::Matrix<double, kImuDim, 3> rotationNullspace(const ImuNominal& x, double g);

/// Predicted corners (u0 v0 u1 v1 ...) [px] and Jacobians w.r.t. the IMU pose, tag pose and extrinsics (tangent
/// [dp; dth] each). Returns false if a corner is not in front of the camera (z < 1 cm).
bool predictCorners(const CameraModel& cam, const Pose& T_ref_imu, const Pose& T_imu_cam, const Pose& T_ref_tag,
                    double size, Vec8* z, Mat8x6* H_imu = nullptr, Mat8x6* H_tag = nullptr,
                    Mat8x6* H_extr = nullptr);

/// Orthonormal basis (8x6, columns) of a tag's rigid image modes at predicted corners z [px] with tag Jacobian
/// H_tag (predictCorners): columns 0..2 the common shift in u, in v and the radial scale (each corner along the unit
/// vector from the centroid of z to it), Gram-Schmidt in that order; columns 3..5 the tag's rotation columns of
/// H_tag (about its own x, y, z) with those removed, Gram-Schmidt in that order. The remaining two directions of
/// the 8 corner coordinates are the non-rigid ones. Continuous in z and H_tag, so a state expressed in it keeps
/// its meaning from frame to frame. Degenerate columns (zero after the projection) are left zero.
Eigen::Matrix<double, 8, 6> cornerModeBasis(const Vec8& z, const Mat8x6& H_tag);

/// C = A * B and d C / d A, d C / d B (6x6, Pose tangents).
Pose compose(const Pose& A, const Pose& B, Mat6* JA = nullptr, Mat6* JB = nullptr);

struct KalmanResult {
  double nis = 0.0;
  bool accepted = false;
  Eigen::VectorXd dx;  ///< correction (empty if rejected)
};
/// Gated Kalman update of P (n x n) with H (m x n), innovation r (m), noise Rm (m x m). If NIS > gate, P is not
/// touched and accepted = false. Else P <- (I - KH) P (I - KH)^T + K Rm K^T (Joseph), symmetrised, and dx = K r.
/// Throws RuntimeFailure if S is not positive definite.
KalmanResult kalmanUpdate(Eigen::MatrixXd& P, const Eigen::MatrixXd& H, const Eigen::VectorXd& r,
                          const Eigen::MatrixXd& Rm, double gate);

}  // namespace ekf

class TagEkf {
 public:
  /// Throws ConfigError if the config is invalid.
  TagEkf(const Calibration& calib, const FilterConfig& config);

  /// Use a known map (before the first frame; throws ConfigError otherwise). Its frame becomes ref.
  void loadMap(const TagMap& map, MapPriorMode mode);
  /// Put a tag into the state with a given pose and covariance, no cross-correlation (replaces an existing one).
  /// Requires an initialised filter, throws ConfigError otherwise. Used for priors and tests.
  void setTagPrior(int id, const Pose& T_ref_tag, const Mat6& covariance);
  /// Remove a tag from the state (marginalise its slot). Returns false if it is not in the state.
  bool removeTag(int id);

  /// Feed one IMU sample (non-decreasing time).
  void addImu(const ImuSample& s);
  /// Feed the detections of one frame at IMU-clock time t_imu_ns (raw distorted pixels).
  /// Throws RuntimeFailure if the covariance stops being positive definite.
  void addFrame(int64_t t_imu_ns, const std::vector<TagDetection>& dets);

  bool initialised() const { return initialised_; }
  /// Newest estimate (IMU rate, low latency).
  FilterState state() const;
  /// Estimate right after the last frame's updates.
  const FilterState& stateAtLastFrame() const { return last_frame_state_; }

  /// 6x6 covariance of T_ref_imu [dp; dth], at the newest IMU sample.
  Mat6 poseCovariance() const;
  /// 3x3 velocity covariance, at the newest IMU sample.
  Mat3 velocityCovariance() const;
  /// 17x17 IMU block at the newest IMU sample.
  ekf::Mat17 imuCovariance() const;
  /// Covariance of a tag in the state, std::nullopt if it is not estimated.
  std::optional<Mat6> tagCovariance(int id) const;
  /// Pose of a tag (estimated, fixed map or the reference tag).
  std::optional<Pose> tagPose(int id) const;
  /// Ids of the estimated tags, in slot order.
  const std::vector<int>& tagIds() const { return slots_; }
  /// Full covariance at the last frame (IMU block not yet propagated to the newest sample).
  const Eigen::MatrixXd& covarianceAtLastFrame() const { return P_; }
  int stateDim() const { return static_cast<int>(P_.rows()); }

  /// Reference tag id (-1 before it is chosen or with a map that has none).
  int referenceTagId() const { return ref_id_; }
  const std::vector<UpdateRecord>& lastUpdates() const { return last_updates_; }
  const FilterCounters& counters() const { return counters_; }
  const FilterConfig& config() const { return cfg_; }

  /// The map: reference tag (identity, zero covariance), fixed tags and estimated tags with covariances.
  TagMap map() const;

 private:
  struct TagInfo {
    int consecutive_rejections = 0;
    int times_seen = 0;
  };

  void propagateTo(int64_t t_ns, const Vec3& gyro, const Vec3& accel);
  void flushCovariance();
  /// anchor_limit: attitude-sigma limit of the anchor view (< 0: anchorLimit(t_ns))
  bool startUp(int64_t t_ns, const std::vector<TagDetection>& dets, bool with_other_tags = true,
               double anchor_limit = -1.0);
  /// best-determined eligible anchor of the frame below max_rot_sigma [rad]; records anchor_views / best sigma
  const TagDetection* chooseAnchor(int64_t t_ns, const std::vector<TagDetection>& dets, double max_rot_sigma,
                                   Pose* T_cam_tag, Mat6* Sigma);
  /// the attitude-sigma limit for an anchor at t_ns (init_anchor_max_rot_sigma, lifted after the wait)
  double anchorLimit(int64_t t_ns) const;
  bool accelWindow(int64_t t_ns, Vec3* a_mean, double* spread2) const;
  double gravitySigma(const Vec3& a_mean, double spread2) const;
  ekf::ImuNominal startGuess(const Pose& T_ref_anchor, const Pose& T_cam_anchor, const Vec3& a_mean) const;
  bool windowStartUp(int64_t t_ns, const std::vector<TagDetection>& dets);
  bool solveStartWindow(const std::map<int, Pose>& known, const ekf::ImuNominal& guess, double gravity_sigma,
                        ekf::ImuNominal* x_end, ekf::Mat17* P_end, double* cost = nullptr) const;
  bool initTag(const TagDetection& det, bool count_new);
  bool initTagFrom(const TagDetection& det, const Pose& T_cam_tag, const Mat6& Sigma, bool count_new);
  bool observeNewTag(const TagDetection& det);
  /// multi-view initialisation of a new tag from its kept views and this one (init_tag_window_s)
  bool initTagMultiView(const TagDetection& det, const std::vector<PnpSolution>& sols);
  bool pnpPose(const TagDetection& det, Pose* T_cam_tag, Mat6* cov, bool unambiguous_only = false) const;
  bool relocalise(const TagDetection& det, const std::vector<const TagDetection*>& frame);
  void handleRejections(const std::vector<const TagDetection*>& seen, bool any_accepted);
  double sizeOf(int id) const;
  bool cornersUsable(const TagDetection& det) const;
  bool updateTag(const TagDetection& det);
  int tagOffset(int id) const;
  int extrOffset() const { return ekf::kImuDim + 6 * static_cast<int>(slots_.size()); }
  /// start of the corner-offset states of tag id (after the extrinsics), -1 if it has none
  int cornerOffsetIndex(int id) const;
  /// start of the common shift/scale offset states (after the extrinsics, before the tags' offsets), -1 if none
  int commonOffsetIndex() const { return common_on_ ? extrOffset() + (cfg_.estimate_extrinsics ? 6 : 0) : -1; }
  /// corner sigma of one view alone (PnP, new-tag tests): white and correlated parts together [px]
  double singleViewSigma() const;
  /// corner-offset states per tag: 8 (corner_offset_model corners) or 6 (modes; 3 without rotation offsets)
  int offsetDim() const {
    if (cfg_.corner_offset_model != "modes") return 8;
    return cfg_.corner_offset_rotation_sigma_px > 0.0 ? 6 : 3;
  }
  /// stationary sigma [px] and correlation time [s] of offset state j (0..offsetDim()-1)
  double offsetSigma(int j) const;
  double offsetTime(int j) const;
  /// whether the corner model needs the tag's image-mode basis (ekf::cornerModeBasis)
  bool usesModeBasis() const;
  /// 8 x offsetDim() map from a tag's offset states to its corner coordinates, given the tag's mode basis Q at the
  /// prediction (unused for corner_offset_model corners)
  Eigen::MatrixXd offsetBasis(const Eigen::Matrix<double, 8, 6>& Q) const;
  /// 8 x 8 white corner covariance (sigma_px, sigma_shift_scale_px, sigma_rotation_px) given the mode basis Q [px^2]
  Eigen::MatrixXd cornerCovariance(const Eigen::Matrix<double, 8, 6>& Q) const;
  void addCornerOffsets(int id);
  /// add tag id's offset states for a view whose PnP T_cam_tag = C (covariance Sigma) made the 6 state rows at `row`
  /// through J_C: that block gets the view's model covariance and its cross-covariance with the new offsets
  void addViewOffsets(int id, const Pose& C, const Mat6& Sigma, const Mat6& J_C, int row);
  void decayCornerOffsets(int64_t t_ns);
  void applyCorrection(const Eigen::VectorXd& dx);
  void insertTagBlock(int id, const Pose& T, const Eigen::MatrixXd& P_row_prefix, const Mat6& P_tt);
  FilterState makeState() const;

  Calibration calib_;
  FilterConfig cfg_;
  ImuNoise noise_;

  bool initialised_ = false;
  int ref_id_ = -1;
  bool have_map_ = false;
  std::map<int, Pose> fixed_tags_;  // fixed-map tags (not in the state), ref tag included as identity
  std::map<int, double> fixed_sizes_;
  std::vector<TagMapEntry> pending_priors_;  // map tags with covariance, inserted at start-up

  int64_t t_ns_ = 0;  // time of the mean
  ekf::ImuNominal x_;
  Pose T_imu_cam_;
  std::map<int, Pose> tags_;   // estimated tags
  std::vector<int> slots_;     // slot order of tags_
  // corner-offset states (FilterConfig::corner_offset_sigma_px): offsetDim() per detected tag, after the extrinsics
  std::vector<int> offset_slots_;
  std::map<int, Eigen::VectorXd> offsets_;
  bool common_on_ = false;           // the common shift/scale offsets are in the state
  Vec3 common_ = Vec3::Zero();       // their mean [px]
  int64_t t_offsets_ns_ = -1;  // time the offsets were last decayed to
  std::map<int, TagInfo> info_;
  // a new tag whose two IPPE solutions no view has told apart yet: both candidate T_ref_tag [m], their 6x6
  // covariance and accumulated -2 log likelihood over the views since (see NEW TAG)
  struct TagHypothesis {
    Pose T_ref_tag;
    Mat6 cov = Mat6::Identity();
    double cost = 0.0;
  };
  std::map<int, std::vector<TagHypothesis>> pending_tags_;
  // views of a new tag kept for the multi-view initialisation (FilterConfig::init_tag_window_s): the IMU pose of
  // each such frame is a cloned state (6 dims at the end of the state, static), the view keeps its corners
  struct TagView {
    int64_t t_ns = 0;  // the frame, i.e. the clone it refers to
    std::array<Vec2, 4> corners_px;
  };
  std::map<int, std::vector<TagView>> tag_views_;
  struct Clone {
    int64_t t_ns = 0;
    Pose T_ref_imu;
  };
  std::vector<Clone> clones_;  // time order; state rows stateDim() - 6 (clones_.size() - k) for clone k
  int cloneIndex(int64_t t_ns) const;  // state row of the clone of frame t_ns, -1 if none
  void addClone();                     // clone the current IMU pose (at t_ns_)
  void pruneClones();                  // drop views older than the window and clones no view refers to
  void dropOldViews(std::vector<TagView>& views) const;  // views older than init_tag_window_s
  std::map<int, std::vector<Pose>> tag_view_seeds_;  // T_ref_tag of every basin the last multi-view fit found
  Eigen::MatrixXd P_;          // full covariance at the last flush
  ekf::Mat17 Phi_acc_ = ekf::Mat17::Identity();  // accumulated since the last flush
  // observability_constraint: the IMU state at which the last frame's updates were linearised (before them)
  std::optional<ekf::ImuNominal> x_lin_;
  // observability_constraint: the frame's known tags are all linearised at its prior; updateTag updates P and
  // accumulates the correction here, applied after the last one
  bool stacking_ = false;
  Eigen::VectorXd stack_dx_;
  ekf::Mat17 Q_acc_ = ekf::Mat17::Zero();

  std::vector<ImuSample> imu_buffer_;  // before start-up
  // frames of the batch start-up window (FilterConfig::startup_window_s), oldest first
  struct WindowFrame {
    int64_t t_ns = 0;
    std::vector<TagDetection> dets;
  };
  std::vector<WindowFrame> window_;
  double window_anchor_limit_ = 0.0;   ///< anchor limit in force when the start-up window opened
  int64_t first_anchor_view_ns_ = -1;  ///< first unambiguous view of an eligible anchor (start of the wait)
  int64_t last_anchor_count_ns_ = -1;  ///< frame time last counted in anchor_views (the window re-reads frames)
  std::optional<ImuSample> last_imu_;
  Vec3 last_rate_ = Vec3::Zero();

  FilterState last_frame_state_;
  std::vector<UpdateRecord> last_updates_;
  FilterCounters counters_;
};

}  // namespace tagvio
