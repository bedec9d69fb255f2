#pragma once
/// @file tag_init.hpp
/// New tags into the state (docs/filter.md, "New tags"): from one view by EKF augmentation of its PnP pose, after
/// the two planar-pose (IPPE) hypotheses have been told apart over several views, or for a far tag whose single
/// views are too poorly determined, by delayed initialisation over a window of views against cloned IMU poses.
#include <cstdint>
#include <map>
#include <vector>

#include "tagvio/core/camera_model.hpp"
#include "tagvio/core/sensor.hpp"
#include "tagvio/filter/corner_noise_model.hpp"
#include "tagvio/filter/state.hpp"
#include "tagvio/filter/tag_measurement.hpp"
#include "tagvio/frontend/pnp.hpp"

namespace tagvio::ekf {

/// The two planar-pose (IPPE) solutions of a tag are told apart when their -2 log likelihoods differ by more than
/// this (likelihood ratio 1000, = chi2_2(0.999)).
constexpr double kPnpDecisionChi2 = 13.82;

/// Options of the new-tag initialisation (YAML `filter: new_tags:`).
struct TagInitOptions {
  /// A new tag enters only when its PnP attitude sigma (RMS of 3 axes; one view or the multi-view fit) is below
  /// this [rad]; 1 rad sets no limit.
  double max_rot_sigma = 1.0;
  /// Multi-view window [s], within [0, 10]: a tag none of whose single views meets max_rot_sigma keeps its views of
  /// this long (their IMU poses cloned into the state) and enters by delayed initialisation once the fit meets it.
  /// 0 = single views only.
  double window_s = 0.0;
  /// IPPE solutions closer than this in RMS reprojection [px]: take the one facing the camera (re-initialisation).
  double pnp_ambiguity_px = 0.3;
};

/// RMS attitude sigma of a pose covariance (errors [dp; dθ]) over its 3 rotation axes [rad].
double attitudeSigma(const Mat6& P);

/// The PnP pose of one tag view: the lower-error IPPE solution, or within ambiguity_px the one whose face normal
/// points more towards the camera. With unambiguous_only, fails unless the other solution is less likely by
/// kPnpDecisionChi2 at sigma_px. Returns false if PnP fails.
bool tagPnpPose(const TagDetection& det, double size, const CameraModel& cam, double sigma_px, double ambiguity_px,
                bool unambiguous_only, Pose* T_cam_tag, Mat6* covariance);

/// Put tag `id` (edge `size` [m]) into the state at T_ref_tag = T_ref_imu * T_imu_cam * T_cam_tag by EKF
/// augmentation, e_T = A e_x + J_C e_C:
///   P_tt = A P A^T + J_C Sigma J_C^T,   P_tx = A P.
/// A holds the IMU pose and, if estimated, the extrinsics; with the Gauss-Markov corner model also the view's
/// offsets (the tag's own and the shared ones: the PnP pose inherits them), and Sigma is then the PnP covariance of
/// the model's white part. With estimated intrinsics the PnP (made with `cam` = s.x.camera()) depends on them
/// (pnpIntrinsicsJacobian), with an estimated tag size scale on it (pnpScaleJacobian); with an estimated time offset the view is of the IMU pose at the frame's true time
/// (poseAtFrame; `gyro`: the measured rate at the frame, whose bias-corrected norm also sets the blur term).
void augmentTag(EkfState& s, int id, const Pose& T_cam_tag, const Mat6& Sigma, const CameraModel& cam, double size,
                const CornerNoiseModel& noise, const Vec3& gyro = Vec3::Zero());

/// How a single-view PnP pose T_cam_tag (made with intrinsics cam) moves with an error of those intrinsics: e_C =
/// E e_k + (corner-noise terms), E = -G H_k with H_k the corners w.r.t. the intrinsics and G = (J^T J)^-1 J^T
/// (J: the corners w.r.t. T_cam_tag). 6 x cam.numIntrinsics(); empty if the tag is behind the camera.
Eigen::MatrixXd pnpIntrinsicsJacobian(const CameraModel& cam, const Pose& T_cam_tag, double size);

/// How a single-view PnP pose T_cam_tag moves with the estimated tag size scale s (the PnP made with the edge
/// s a): the translation grows with the size, d p / d s = p / s, the rotation does not. augmentTag and
/// seedImuPoseFromTag correlate their block with s by it.
Vec6 pnpScaleJacobian(const Pose& T_cam_tag, double scale);

/// Seed the IMU pose from a view of tag `id` at T_ref_tag (estimated in s or fixed):
///   T_ref_imu = T_ref_tag * T_cam_tag^-1 * T_imu_cam^-1,
/// with the covariance of that chain by augmentation, P_x. = Jx P, P_xx = Jx P Jx^T + J_C Sigma J_C^T (Jx: the tag
/// block if estimated, the extrinsics if estimated). The pose rows and columns of P must be zero: the old pose is
/// forgotten first (start-up, relocalisation). With estimated intrinsics, `E_k` (pnpIntrinsicsJacobian, empty:
/// none) correlates the pose with them, and an estimated tag size scale by pnpScaleJacobian. The time offset is not applied: the seeded pose is the camera's (its
/// error is v dt, a few mm at most, which the seeding's sigma covers).
void seedImuPoseFromTag(EkfState& s, int id, const Pose& T_ref_tag, const Pose& T_cam_tag, const Mat6& Sigma,
                        const Eigen::MatrixXd& E_k = Eigen::MatrixXd());

/// The IMU pose that view implies, and its covariance from the view alone (J_C Sigma J_C^T).
Pose imuPoseFromTag(const Pose& T_ref_tag, const Pose& T_cam_tag, const Pose& T_imu_cam, const Mat6& Sigma,
                    Mat6* covariance);

/// Decides when and how a tag that is not in the state enters it.
class TagInitialiser {
 public:
  /// The PnP and the hypothesis tests use the single-view sigma of `noise`.
  TagInitialiser(const CameraModel& cam, const TagInitOptions& options, const CornerNoiseModel& noise,
                 double chi2_gate)
      : cam_(cam), opt_(options), noise_(noise), gate_(chi2_gate) {}
  /// The corner-noise model in force (its scale is measured online).
  void setNoise(const CornerNoiseModel& noise) { noise_ = noise; }

  /// A usable view of a tag that is not in the state, at frame t_ns (s is at that frame), `gyro` the measured rate
  /// there [rad/s]. Returns true if the tag entered the state.
  /// `others`: the same tag in the other cameras' images of this frame (each with its camera): the two IPPE
  /// solutions of this view must explain them too before one view decides between them.
  bool observe(EkfState& s, int64_t t_ns, const TagDetection& det, double size, const Vec3& gyro = Vec3::Zero(),
               const std::vector<std::pair<const TagDetection*, const SecondaryCamera*>>& others = {});
  /// A view of a tag that is not in the state by another camera of the rig (s at that frame): while the tag's two
  /// IPPE hypotheses are pending, it scores them as a view of cam0 would (a second viewpoint per frame).
  void observeOtherCamera(const EkfState& s, const TagDetection& det, double size, const SecondaryCamera& other,
                          const Vec3& gyro = Vec3::Zero());
  /// Forget what is pending for tag `id` (it entered the state another way).
  void forget(int id);
  /// After a frame: drop views older than the window and the clones no view refers to.
  void prune(EkfState& s, int64_t t_ns);

 private:
  struct Hypothesis {
    Pose T_ref_tag;
    Mat6 cov = Mat6::Identity();
    double cost = 0.0;  ///< accumulated -2 log likelihood
  };
  struct View {
    int64_t t_ns = 0;  ///< the frame, i.e. the clone it refers to
    std::array<Vec2, 4> corners_px;
  };
  bool initialise(EkfState& s, const TagDetection& det, const Pose& T_cam_tag, const Mat6& Sigma, double size,
                  const Vec3& gyro);
  /// The camera: the state's estimate when it estimates the intrinsics, else the calibration's.
  const CameraModel& camera(const EkfState& s) const { return s.x.intrinsicsIndex() >= 0 ? s.x.camera() : cam_; }
  /// `sigma_px`: the single-view corner sigma of this view
  bool observeMultiView(EkfState& s, int64_t t_ns, const TagDetection& det, double size,
                        const std::vector<PnpSolution>& sols, double sigma_px);
  void dropOldViews(std::vector<View>& views, int64_t t_ns) const;
  /// -2 log likelihood of a view of a camera at T_imu_cam (J_E: its tangent w.r.t. cam0's) under hypothesis h:
  /// NIS + log det S, S = H_x P_xx H_x^T + H_t P_h H_t^T + H_e P_ee H_e^T + s2 I (a hypothesis behind the camera:
  /// 1e6, NIS infinite)
  static double viewCost(const Hypothesis& h, const TagDetection& det, double size, const CameraModel& cam,
                         const Pose& T_ref_imu, const Pose& T_imu_cam, const Mat6& J_E, const Mat6& P_xx,
                         const Mat6& P_ee, double s2, double* nis);

  CameraModel cam_;
  TagInitOptions opt_;
  CornerNoiseModel noise_;
  double gate_;
  std::map<int, std::vector<Hypothesis>> hypotheses_;  ///< both IPPE hypotheses of a tag not decided yet
  std::map<int, std::vector<View>> views_;             ///< kept views for the multi-view initialisation
  std::map<int, std::vector<Pose>> seeds_;             ///< basins of the last multi-view fit
};

}  // namespace tagvio::ekf
