#pragma once
/// @file health.hpp
/// What a run's evidence says about its settings: the checks behind summary.json's `health` section and the named
/// warnings `tagvio run` prints (docs/architecture.md, "Run health"). Each check has a figure, the limit at which it
/// warns, and a warning that names the setting to change and the command that measures it.
#include <cstdint>
#include <deque>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "tagvio/core/geometry.hpp"

namespace tagvio {

/// The lag of the images behind their stamps, from rotation rates: cam0's rate between single-tag PnP attitudes of
/// one tag up to 0.4 s apart, turned into the IMU frame by the calibration's rotation, against the gyro's mean rate over
/// the same interval shifted by a lag, minimised over lags (and a constant gyro bias) by a scan plus a parabola.
/// Independent of the filter, so a wrong setting cannot hide in its estimate. Uses the first `max_seconds` of data.
class RateLagMeter {
 public:
  /// R_imu_cam: the calibration's camera-IMU rotation; max_lag_s: the scanned range (+-) [s].
  explicit RateLagMeter(const Mat3& R_imu_cam, double max_lag_s = 0.1, double max_seconds = 60.0);

  /// A gyro sample (IMU clock, non-decreasing) [rad/s].
  void addGyro(int64_t t_ns, const Vec3& gyro);
  /// Whether a view at t_ns would still be used (within max_seconds of the first gyro sample).
  bool accepts(int64_t t_ns) const {
    return t_first_ns_ >= 0 && static_cast<double>(t_ns - t_first_ns_) * 1e-9 <= max_seconds_;
  }
  /// cam0's view of tag `id` at frame time t_ns (IMU clock, the calibration's time shift applied): the candidate
  /// attitudes R_cam_tag of its PnP (the two planar solutions). The one closest to the tag's previous view is kept.
  void addView(int64_t t_ns, int id, const std::vector<Mat3>& R_cam_tag);

  struct Result {
    bool valid = false;  ///< enough rotation to tell: >= 50 rate pairs inside the gyro's span, rate RMS >= 0.2 rad/s
    double lag_s = 0.0;  ///< the images are this much later than their stamps say (add it to timeshift_cam_imu) [s]
    /// 1-sigma [s]: from the cost's curvature, the pairs' residual and their correlation, and a slowly varying error
    /// of vision's rates (0.002 rad/s) over the excitation
    double sigma_s = 0.0;
    long pairs = 0;        ///< rate pairs used (outliers removed)
    double residual_radps = 0.0;  ///< RMS of vision minus gyro rate at the lag [rad/s]
    double excitation_radps2 = 0.0;  ///< RMS change of the gyro rate the lag is read from [rad/s^2]
    /// The camera-IMU rotation that best maps vision's rates (camera frame) onto the gyro's at the lag, their
    /// means removed (Kabsch): valid when the rates turn about at least two axes (the second singular value of
    /// their cross-covariance at least a tenth of the first). rotation_error_deg: its angle from the
    /// calibration's [deg]. Unlike a filter with a prior on T_imu_cam it holds for any size of error.
    bool rotation_valid = false;
    Mat3 R_imu_cam_fit = Mat3::Identity();
    double rotation_error_deg = 0.0;
  };
  Result result() const;

 private:
  struct Rate {
    int64_t t0_ns, t1_ns;
    Vec3 w_imu;  ///< vision's mean rate over [t0, t1], IMU frame [rad/s]
  };
  /// cost at `lag`: sum of squared residuals with the mean difference (the gyro bias) removed, over `use`, vision's
  /// rates turned by `correction` (identity, or with a calibration rotation far off the rates' own fit at lag 0
  /// times the calibration's inverse, so that the lag is read from rates in the right frame)
  double cost(double lag_s, const std::vector<char>& use, const Mat3& correction,
              std::vector<double>* residuals = nullptr) const;
  /// the Kabsch fit of R_imu_cam from the pairs in `use` at `lag`; false if the rates turn about fewer than 2 axes
  bool fitRotation(double lag_s, const std::vector<char>& use, Mat3* R_imu_cam) const;
  /// integral of the gyro from its first sample to t [rad], linear between samples; the rate at t [rad/s]
  Vec3 integral(double t_s) const;
  Vec3 rate(double t_s) const;
  /// a pair's interval in seconds from the first gyro sample, shifted by `lag`; the gyro's mean rate over it
  std::pair<double, double> pairTimes(const Rate& r, double lag_s) const;
  Vec3 gyroMean(const Rate& r, double lag_s) const;

  Mat3 R_imu_cam_;
  double max_lag_s_, max_seconds_;
  int64_t t_first_ns_ = -1;
  std::vector<double> gyro_t_;  ///< sample times from the first sample [s]
  std::vector<Vec3> gyro_int_;  ///< the integral up to each sample [rad]
  std::vector<Vec3> gyro_w_;    ///< the samples [rad/s]
  Vec3 last_gyro_ = Vec3::Zero();
  std::map<int, std::deque<std::pair<int64_t, Mat3>>> history_;  ///< each tag's recent views (the chosen solution)
  std::vector<Rate> rates_;
};

/// The scale of the tag sizes against the IMU: cam0's positions from single-tag PnP (made with the configured
/// sizes) against the accelerometer's double integral between them (rotations from the PnP at a window's start,
/// the gyro from there), as visual-inertial alignment does: per window of up to 2 s of consecutive views of a tag
///   s (p_j - p_i) + (c_j - c_i) = v_i dt + g dt^2 / 2 + R_i a_ij,
/// p the camera in the tag frame, c = R_tag_cam p_cam_imu the lever arm, a_ij the preintegrated specific force in
/// the IMU frame at i; each window with its own velocity and gravity (an error of R_i times gravity grows as gravity
/// does and goes into it), the scale s shared; linear least squares, divided by s so that the PnP positions' noise
/// is on the measured side. s > 1: the tags are larger than configured. Uses the first `max_seconds` of data.
class SizeScaleMeter {
 public:
  /// T_imu_cam: the calibration's camera pose in the IMU frame.
  explicit SizeScaleMeter(const Pose& T_imu_cam, double max_seconds = 60.0);
  void addImu(int64_t t_ns, const Vec3& gyro, const Vec3& accel);
  /// Whether a view at t_ns would still be used (within max_seconds of the first IMU sample).
  bool accepts(int64_t t_ns) const {
    return t_first_ns_ >= 0 && static_cast<double>(t_ns - t_first_ns_) * 1e-9 <= max_seconds_;
  }
  /// cam0's view of tag `id` at frame time t_ns (IMU clock, `lag_s` later than the stamp says: set it before
  /// result() with setLag), its PnP solutions T_cam_tag (the one closest in rotation to the previous view is kept).
  void addView(int64_t t_ns, int id, const std::vector<Pose>& T_cam_tag);
  /// The images' lag behind their stamps (RateLagMeter), applied to the views' times.
  void setLag(double lag_s) { lag_s_ = lag_s; }

  struct Result {
    bool valid = false;    ///< >= 3 windows of >= 20 views, and the scale determined to 10 %
    double scale = 1.0;    ///< true tag size / configured [-]
    /// 1-sigma [-]: from the residual, and a slowly varying PnP position error (0.3 mm) over the excitation
    double sigma = 0.0;
    double excitation_m = 0.0;  ///< RMS of the motion the scale is read from (beyond each window's v, g) [m]
    long views = 0;        ///< views used (of every tag)
    int id = -1;           ///< the tag seen most often (named in the warning)
  };
  Result result() const;

 private:
  struct View {
    int64_t t_ns;
    Pose T_tag_cam;
  };
  Pose T_imu_cam_;
  double max_seconds_;
  double lag_s_ = 0.0;
  int64_t t_first_ns_ = -1;
  std::vector<int64_t> imu_t_;
  std::vector<Vec3> imu_w_, imu_a_;
  std::map<int, std::vector<View>> views_;
};

/// The IMU's white noise read from its own samples: for white noise of density N sampled every dt, the second
/// difference x[k+1] - 2 x[k] + x[k-1] has the standard deviation sqrt(6) N / sqrt(dt); smooth motion adds little to
/// it at IMU rates. Robust (1.4826 times the median absolute deviation) per axis, the median of the three axes;
/// only triples of evenly spaced samples. Motion and vibration can only raise the figure, a low-pass filter in the
/// IMU can only lower it. Uses the first `max_seconds` of data.
class ImuNoiseMeter {
 public:
  explicit ImuNoiseMeter(double max_seconds = 60.0) : max_seconds_(max_seconds) {}
  void add(int64_t t_ns, const Vec3& gyro, const Vec3& accel);

  struct Result {
    bool valid = false;         ///< >= 1000 second differences
    double gyro_density = 0.0;  ///< [rad/s/sqrt(Hz)]
    double accel_density = 0.0; ///< [m/s^2/sqrt(Hz)]
    long samples = 0;           ///< second differences used
  };
  Result result() const;

 private:
  double max_seconds_;
  int64_t t_first_ns_ = -1;
  int64_t t_ns_[2] = {-1, -1};   ///< the two previous samples' times, newest first
  Vec3 gyro_[2], accel_[2];
  std::vector<Vec3> d2_gyro_, d2_accel_;
  std::vector<double> spacing_s_;  ///< each second difference's sample spacing
};

/// One health check of a run.
struct HealthCheck {
  std::string name;     ///< gated_fraction, reinitialisation_rate, nis, time_lag, camera_imu_rotation, tag_family
  double value = 0.0;   ///< the measured figure (units in docs/architecture.md, "Run health")
  double limit = 0.0;   ///< it warns above this
  bool ok = true;
  std::string warning;  ///< when not ok: "WARNING: ..." naming the key to change and the command that measures it
  /// A symptom (gated updates, re-initialisations, NIS) rather than a measured cause (time lag, tag size, rotation,
  /// family): RunResult::warnings() prints a failed symptom only when no cause failed, which then explains it.
  bool symptom = false;
};

struct RunResult;
struct RunOptions;
struct Calibration;
/// The run's checks (docs/architecture.md, "Run health") from its counters and meters: their figures, limits and
/// warnings. `probed`: how many first images the family probe tried, `other_family`: the other family that found
/// the most tags there and how many ("" and 0 if none).
std::vector<HealthCheck> healthChecks(const RunResult& r, const RunOptions& o, size_t probed,
                                      const std::pair<std::string, long>& other_family, const Calibration& calib);

}  // namespace tagvio
