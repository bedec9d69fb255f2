#pragma once
/// @file tag_ekf.hpp
/// TagEkf: the error-state EKF over IMU samples and AprilTag corners, with online 6-DoF tag poses. It ties the
/// parts together: the state (state.hpp), IMU propagation (propagation.hpp), the tag measurement model
/// (tag_measurement.hpp) and the gated update (update.hpp), new tags (tag_init.hpp) and the start-up
/// (startup.hpp). Frames, state and derivations: docs/filter.md.
///
/// The workspace frame `ref` is the frame of the reference tag (or of a loaded map); the reference tag is not in
/// the state (it is the identity by definition), which removes the gauge freedom of EKF-SLAM.
#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <set>
#include <vector>

#include <Eigen/Core>

#include "tagvio/core/sensor.hpp"
#include "tagvio/core/tag_map.hpp"
#include "tagvio/filter/filter_config.hpp"
#include "tagvio/filter/propagation.hpp"
#include "tagvio/filter/startup.hpp"
#include "tagvio/filter/state.hpp"
#include "tagvio/filter/tag_init.hpp"
#include "tagvio/filter/tag_measurement.hpp"
#include "tagvio/filter/update.hpp"

namespace tagvio {

/// Estimate at one time.
struct FilterState {
  int64_t t_ns = 0;               ///< IMU clock [ns]
  Pose T_ref_imu;                 ///< IMU pose in ref [m]
  Vec3 v_ref = Vec3::Zero();      ///< IMU velocity in ref [m/s]
  Vec3 body_rate = Vec3::Zero();  ///< gyro - b_g, in imu [rad/s]
  Vec3 accel_bias = Vec3::Zero(); ///< [m/s^2]
  Vec3 gyro_bias = Vec3::Zero();  ///< [rad/s]
  Vec3 g_ref = Vec3::Zero();      ///< gravity in ref [m/s^2]
  Pose T_imu_cam;                 ///< camera in imu (estimated or calibrated) [m]
  Eigen::MatrixXd extrinsics_cov;  ///< 6x6 covariance of T_imu_cam, tangent [dp; dtheta], when estimated, else empty
  CameraModel camera;             ///< intrinsics (estimated or calibrated)
  Eigen::VectorXd intrinsics_sigma;  ///< sigmas of camera.intrinsics() when estimated, else empty
  double time_offset_s = 0.0;     ///< camera-IMU time shift, t_imu = t_cam + shift (calibration + estimate) [s]
  double time_offset_sigma_s = -1.0;  ///< its sigma when estimated, else -1 [s]
  double tag_scale = 1.0;         ///< scale on every configured tag size (estimated, else 1) [-]
  double tag_scale_sigma = -1.0;  ///< its sigma when estimated, else -1 [-]
};

/// One tag update attempt.
struct UpdateRecord {
  int64_t t_ns = 0;
  int tag_id = -1;
  double nis = 0.0;            ///< r^T S^-1 r [-]
  bool accepted = false;       ///< passed the chi-square gate
  bool reinitialised = false;  ///< this detection re-initialised the tag
  Eigen::Matrix<double, 8, 1> innovation = Eigen::Matrix<double, 8, 1>::Zero();  ///< measured - predicted [px]
  int image_zone = 0;          ///< ring of the image its farthest corner lies in (TagEkf::imageZone)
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
  bool anchor_wait_expired = false;  ///< started from a view above the anchor limit (after the anchor wait)
  double corner_noise_scale = 1.0;   ///< factor on the corner-noise model in force (measured with `scale: auto`) [-]
  double corner_noise_px = 0.0;      ///< measured non-rigid corner sigma per coordinate, 0 if not measured [px]
  long corner_noise_views = 0;       ///< views whose PnP residual was measured for it
};

namespace ekf {
/// A view's PnP pose agrees with the estimate when their difference is within their combined covariance,
/// chi2_6(0.999): a lost-pose re-seed then keeps the mean and widens the pose, and an outvoted tag is not
/// re-initialised (its views are dropped).
constexpr double kViewAgreesChi2 = 22.46;
/// A tag taken out of the map comes back once its views have agreed with each other (kViewAgreesChi2, each
/// against the first of the run) for this long, doubled at each further time it is taken out [s].
constexpr double kReadmitAgreementS = 1.0;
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
  /// Feed the detections of one frame at IMU-clock time t_imu_ns (raw distorted pixels): of every camera of the
  /// rig taken at that time, each detection naming its camera (TagDetection::camera). cam0 is the primary camera:
  /// its views start the filter, bring new tags in and decide re-initialisations; the views of the other cameras
  /// update the pose and the tags already in the state (tags seen by any camera update the same state).
  /// Throws ConfigError for a camera the calibration does not have, RuntimeFailure if the covariance stops being
  /// positive definite.
  void addFrame(int64_t t_imu_ns, const std::vector<TagDetection>& dets);

  bool initialised() const { return initialised_; }
  /// Newest estimate (IMU rate, low latency).
  FilterState state() const;
  /// Estimate right after the last frame's updates.
  const FilterState& stateAtLastFrame() const { return last_frame_state_; }

  /// 6x6 covariance of T_ref_imu [dp; dθ], at the newest IMU sample.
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
  const std::vector<int>& tagIds() const { return s_.x.tagIds(); }
  /// Full covariance at the last frame (IMU block not yet propagated to the newest sample).
  const Eigen::MatrixXd& covarianceAtLastFrame() const { return s_.P; }
  int stateDim() const { return s_.dim(); }
  /// The state (mean, covariance and layout) at the last frame.
  const ekf::EkfState& ekfState() const { return s_; }

  /// Reference tag id (-1 before it is chosen or with a map that has none).
  int referenceTagId() const { return known_.reference_id; }
  const std::vector<UpdateRecord>& lastUpdates() const { return last_updates_; }
  const FilterCounters& counters() const;
  const FilterConfig& config() const { return cfg_; }
  /// Tags taken out of the state after update.max_tag_reinitialisations re-initialisations, in the order it first
  /// happened. While out, a tag's detections do not update; it comes back as a new tag once its views agree with
  /// each other for ekf::kReadmitAgreementS (doubled at each further removal): a tag outvoted for a while by bad
  /// detections returns, one whose views never agree (a wrong size as the camera moves, an id printed twice) not.
  const std::vector<int>& disabledTags() const { return disabled_; }
  /// Of disabledTags(), those out of the state now.
  std::vector<int> tagsOut() const;
  /// Ids detected twice or more in one frame (two printed tags share an id: those detections are not used).
  const std::set<int>& duplicatedIds() const { return duplicated_; }

  /// The map: reference tag (identity, zero covariance), fixed tags and estimated tags with covariances.
  TagMap map() const;

 private:
  struct TagInfo {
    int consecutive_rejections = 0;
    int times_seen = 0;
    int reinitialisations = 0;
    int removals = 0;  ///< times taken out of the state
    double side_px = ekf::CornerNoiseModel::kLargeTag;  ///< its last view's size in cam0 (tagSidePx)
  };
  /// A tag taken out of the state, on probation: the run of its views that agree with the first of the run.
  struct HeldOut {
    int64_t removed_ns = 0;          ///< when it was taken out
    bool has_first = false;
    Pose T_ref_tag;                  ///< the run's first view
    Mat6 cov = Mat6::Identity();     ///< its covariance
    int64_t since_ns = 0;            ///< the run's start
  };
  /// A view of a held-out tag (at the frame's state): true when the tag may enter again.
  bool probation(const TagDetection& det);
  double sizeOf(int id) const;
  bool cornersUsable(const TagDetection& det) const;
  bool known(int id) const { return s_.x.hasTag(id) || known_.fixed.count(id) > 0; }
  const Pose& fixedPose(int id) const;
  void start(const ekf::StartResult& r, const std::vector<TagDetection>& dets,
             const std::vector<TagDetection>& other_dets);
  void decayOffsets(int64_t t_ns);
  void addOffsets(const std::vector<TagDetection>& dets);
  void flushCovariance();
  void checkCovariance(int64_t t_ns);
  void measureCornerNoise(const std::vector<TagDetection>& dets);
  void setNoiseScale(double k);    ///< the scale and its running log
  void applyNoiseScale(double k);  ///< the scale into the noise model, the start-up and the new-tag tests
  void adaptNoiseScale();
  /// The ring of the image a detection's farthest corner lies in, by its distance from the principal point over
  /// the image corner's farthest from it: 0 below 0.5, 1 below 0.65, 2 below 0.8, 3 beyond (where a calibration's
  /// distortion model is least exact).
  int imageZone(const TagDetection& det) const;
  /// Gated updates in a row after which tag `id` is handled as lost (handleRejections).
  int rejectionLimit(int id) const;
  bool updateTag(const TagDetection& det);
  /// The detections of cam1, cam2, ... that update: of known tags, not disabled, one per camera and id.
  std::vector<const TagDetection*> usableOthers(const std::vector<TagDetection>& dets);
  /// `other_dets`: the other cameras' detections of the frame (the same tag there helps choose its pose)
  void newTag(const TagDetection& det, const std::vector<TagDetection>& other_dets = {});
  bool reinitialiseTag(const TagDetection& det);
  /// `frame`: the frame's detections of known tags, of every camera (they choose between the PnP's solutions)
  bool relocalise(const TagDetection& det, const std::vector<const TagDetection*>& frame);
  /// `seen`: cam0's detections of known tags; `others`: those of the other cameras
  void handleRejections(const std::vector<const TagDetection*>& seen, bool any_accepted,
                        const std::vector<const TagDetection*>& others);
  FilterState makeState() const;
  /// The measured rate at the mean's time (the last sample; at the start, the start's body rate plus the bias).
  Vec3 lastGyro() const { return last_imu_ ? last_imu_->gyro : Vec3(last_rate_ + s_.x.imu.bg); }

  Calibration calib_;
  FilterConfig cfg_;
  ekf::CornerNoiseModel noise_;
  ekf::CornerNoiseMeter meter_;
  double log_k2_ = 0.0;       ///< ln of the squared corner-noise scale (`scale: auto`)
  long scale_updates_ = 0;    ///< updates that adapted it
  /// `scale: auto`, once running: ln of the squared factor on the white corner noise of each outer image ring over
  /// the scale's (ring 0, the centre, keeps 1), and the updates that adapted it
  std::array<double, 4> log_zone_f2_{};
  std::array<long, 4> zone_updates_{};
  /// per camera: the distance from the principal point to the farthest image corner (imageZone)
  std::vector<double> zone_radius_px_;
  std::vector<ekf::SecondaryCamera> others_;  ///< cam1, cam2, ... (others_[k-1] is camera k)
  /// The camera of a detection of cam1, cam2, ... (det.camera > 0).
  const ekf::SecondaryCamera& secondary(const TagDetection& det) const {
    return others_[static_cast<size_t>(det.camera - 1)];
  }
  const CameraModel& cameraOf(const TagDetection& det) const {
    return det.camera > 0 ? secondary(det).camera : calib_.camera;
  }
  ekf::Propagator prop_;
  ekf::StartUp startup_;
  ekf::TagInitialiser tag_init_;

  bool initialised_ = false;
  ekf::KnownTags known_;
  std::map<int, double> fixed_sizes_;

  int64_t t_ns_ = 0;   ///< time of the mean
  int64_t t_offsets_ns_ = 0;  ///< time of the corner offsets' last decay
  ekf::EkfState s_;    ///< mean at t_ns_; covariance at the last frame (IMU block carried by prop_)
  std::map<int, TagInfo> info_;
  /// observability constraint: the IMU state at which P's rotation direction is N (the last corrected mean)
  std::optional<ekf::ImuNominal> x_lin_;
  /// the frame's known tags are all linearised at its prior: the accumulated correction, applied after the last
  std::optional<ekf::UpdateSequence> stack_;  ///< the frame's updates of known tags, while they run
  Eigen::VectorXd stack_dx_;

  std::optional<ImuSample> last_imu_;
  Vec3 last_rate_ = Vec3::Zero();
  std::vector<int> disabled_;
  std::map<int, HeldOut> held_out_;  ///< tags out of the state now
  std::set<int> duplicated_;
  FilterState last_frame_state_;
  int frames_to_full_check_ = 0;  ///< frames until checkCovariance next factorises the whole P
  std::vector<UpdateRecord> last_updates_;
  mutable FilterCounters counters_;
};

}  // namespace tagvio
