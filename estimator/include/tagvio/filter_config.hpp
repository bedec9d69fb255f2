#pragma once
/// @file filter_config.hpp
/// Parameters of the tag EKF (filter.hpp), read from the `filter:` section of a YAML file such as
/// config/vi_sensor.yaml. Every field carries its unit; the YAML keys are the field names.
#include <array>
#include <map>
#include <string>

namespace tagvio {

struct FilterConfig {
  // --- tags ---
  /// Id of the tag that defines the workspace frame "ref"; -1 = the first tag seen.
  int reference_tag_id = -1;
  /// Default tag size: outer edge of the black border [m].
  double default_tag_size = 0.088;
  /// Per-id tag sizes [m], overriding default_tag_size.
  std::map<int, double> tag_sizes;

  // --- measurement ---
  /// Standard deviation of one corner coordinate in the raw image [px].
  double sigma_px = 1.0;
  /// White corner noise in a tag's rigid image modes [px, per orthonormal mode coordinate] (cornerModeBasis in
  /// filter.hpp: common shift u, v and radial scale; the tag's rotations about its own axes with those removed):
  /// R = sigma_px^2 (I - Q Q^T) + sigma_shift_scale_px^2 Qs Qs^T + sigma_rotation_px^2 Qr Qr^T, so sigma_px is then
  /// the white noise of the two non-rigid modes. 0 = sigma_px (R = sigma_px^2 I8). Rendered corners are less
  /// noisy in the shift/scale modes than in the others (docs/montecarlo.md, "Corner-error modes").
  double sigma_shift_scale_px = 0.0;
  double sigma_rotation_px = 0.0;
  /// Chi-square gate on the NIS of one 8-row tag update (chi2_8(0.999) = 26.12).
  double chi2_threshold = 26.12;
  /// Consecutive gated updates of one tag after which it is re-initialised from PnP.
  int max_consecutive_rejections = 3;
  /// Gauss-Newton iterations of each tag update (iterated EKF: re-linearise the corners at the corrected pose and
  /// tag, covariance from the last linearisation; 1 = plain EKF) [-]
  int update_iterations = 1;
  /// Observability-constrained propagation (OC-EKF, filter.hpp): the attitude columns of the IMU transition
  /// between frames are solved so that it carries a rotation of the whole estimate about the reference from the
  /// last frame's linearisation point to this frame's, as the true system does. Needs update_iterations 1.
  /// Default on: without it a start from a small, far reference tag locks in (docs/accuracy.md, session 5) [-]
  bool observability_constraint = true;
  /// A new tag enters the state only when its PnP attitude sigma (RMS of 3 axes; one view, or the multi-view fit of
  /// init_tag_window_s) is below this: the single-view PnP of a far or small tag is far from Gaussian. Default
  /// 1 rad = off; config/vi_sensor.yaml sets 0.01 with a 1 s multi-view window (dense measurement-level Monte Carlo
  /// consistent, docs/results/README.md) [rad]
  double init_tag_max_rot_sigma = 1.0;
  /// Multi-view new-tag initialisation window [s]: a new tag none of whose single views meets
  /// init_tag_max_rot_sigma keeps its views of this long (their frames' IMU poses cloned into the state) and enters
  /// by delayed initialisation against those clones once the fit's attitude sigma meets the limit (filter.hpp, NEW
  /// TAG). 0 = single views only.
  double init_tag_window_s = 0.0;
  /// IPPE ambiguity: if the two solutions' reprojection RMS differ by less than this [px], the one whose face
  /// normal points more towards the camera is taken instead of the lower-error one.
  double pnp_ambiguity_px = 0.3;
  /// Corners must lie at least this far inside the image to be used [px].
  double image_margin_px = 2.0;
  /// Systematic inward bias of the detector's corners [px]: every corner is moved this far outward, along the
  /// direction from the detection's corner centroid to it, before any use (update, PnP). 0 = trust the detector.
  /// Measure it by a board PnP with the tag corners scaled by alpha about the tag centres: a pixel-constant bias b
  /// gives alpha = 1 - b Z / (f s) (Z depth, f focal length, s half the tag size), see docs/accuracy.md.
  double corner_bias_px = 0.0;
  /// Time-correlated part of the corner error [px]: with > 0, each corner coordinate of every detected tag gets a
  /// first-order Gauss-Markov offset state c (8 per tag, stationary sigma this value, correlation time
  /// corner_offset_time_s), the corners are predicted as project(...) + c, and sigma_px is the white part only.
  /// Rendered and real detector errors are correlated from frame to frame (the same geometry is seen again); a
  /// white model then averages them as if independent and the tag poses become overconfident. 0 = off.
  double corner_offset_sigma_px = 0.0;
  /// Correlation time of those offsets [s]: c <- exp(-dt / T) c between frames.
  double corner_offset_time_s = 0.4;
  /// Which corner-error modes the offsets span: "corners" = each of the 8 corner coordinates on its own (8 states
  /// per tag, corner_offset_sigma_px / _time_s each); "modes" = the 6 rigid image modes of the tag (cornerModeBasis),
  /// orthonormal coordinates [px]: the shift/scale three with corner_offset_sigma_px / _time_s, the rotation three
  /// with corner_offset_rotation_sigma_px / _time_s (0: no rotation offsets, 3 states per tag). Rendered corners
  /// are correlated from frame to frame mostly in the shift/scale modes (docs/montecarlo.md).
  std::string corner_offset_model = "corners";
  /// Shift/scale offsets of corner_offset_model modes per coordinate (u, v, scale): sigma [px] and correlation time
  /// [s]. When any sigma here is > 0 these replace corner_offset_sigma_px / _time_s for those three states
  /// (corner_offset_sigma_px > 0 still switches the offsets on).
  std::array<double, 3> corner_offset_shift_scale_sigmas_px{{0.0, 0.0, 0.0}};
  std::array<double, 3> corner_offset_shift_scale_times_s{{0.4, 0.4, 0.4}};
  /// Rotation-mode offsets of corner_offset_model modes: stationary sigma [px] and correlation time [s].
  double corner_offset_rotation_sigma_px = 0.0;
  double corner_offset_rotation_time_s = 0.4;
  /// Common shift/scale offset of corner_offset_model modes: 3 more states g shared by every tag of a frame, each
  /// tag's corners predicted as project(...) + B c_tag + Qs g (Qs its shift/scale basis), stationary sigma [px] and
  /// correlation time [s]. The detections' shift/scale errors of the tags in one frame correlate (the same camera
  /// pose, blur and resampling phase); independent offsets then over-predict the error of one tag relative to
  /// another. 0 = off.
  double corner_offset_common_sigma_px = 0.0;
  double corner_offset_common_time_s = 0.4;
  /// The common offsets per dimension (shift u, shift v, scale): sigma [px] and correlation time [s]. When any
  /// sigma here is > 0 these replace the two scalars above (the dimensions share their image cause unequally: on
  /// the table renders v and the scale are shared by the tags far more than u, docs/montecarlo.md).
  std::array<double, 3> corner_offset_common_sigmas_px{{0.0, 0.0, 0.0}};
  std::array<double, 3> corner_offset_common_times_s{{0.4, 0.4, 0.4}};
  /// Whether the common offsets are on, and their sigma / time of dimension j (0..2), from the fields above.
  bool commonOffsets() const;
  /// The shift/scale offsets' sigma / time of coordinate j (0..2) of corner_offset_model modes, from the fields
  /// above (the per-coordinate arrays when set, else corner_offset_sigma_px / _time_s).
  double shiftScaleOffsetSigma(int j) const;
  double shiftScaleOffsetTime(int j) const;
  double commonSigma(int j) const;
  double commonTime(int j) const;

  // --- IMU ---
  /// Multiplies the Kalibr noise densities of the calibration (1 = as calibrated) [-].
  double imu_noise_scale = 1.0;
  /// Window of accelerometer samples averaged for the initial gravity direction [s].
  double gravity_window_s = 0.2;

  // --- initial uncertainty ---
  /// Initial velocity standard deviation per axis [m/s].
  double init_sigma_velocity = 1.0;
  /// Initial accelerometer bias standard deviation per axis [m/s^2].
  double init_sigma_accel_bias = 0.1;
  /// Initial gyroscope bias standard deviation per axis [rad/s].
  double init_sigma_gyro_bias = 0.01;
  /// Lower bound of the initial gravity-direction standard deviation per tilt axis [rad].
  double init_sigma_gravity_min = 0.005;
  /// Standard deviation per horizontal axis of the mean motion acceleration over the gravity window [m/s^2]: the
  /// accelerometer mean is -g plus that acceleration, which tilts the gravity estimate by about it / g. The
  /// window is short (start-up is at the first usable frame), so a moving start (handheld) needs ~0.5; 0 for a
  /// start at rest. The measured deviation of |mean| from g is used when larger.
  double init_sigma_motion_accel = 0.5;
  /// Start-up waits for an anchor tag view whose PnP attitude sigma (RMS over the 3 axes) is below this [rad];
  /// the default 1 rad sets no requirement. 0.02 makes the dense scene's Monte Carlo pose ANEES 3x instead of 8x
  /// too large (docs/results/README.md) but needs a near, large anchor tag.
  double init_anchor_max_rot_sigma = 1.0;
  /// Longest wait for such a view [s], counted from the first unambiguous view of an eligible anchor tag; after it
  /// a view is accepted if its attitude sigma is at most 1.5x the best seen so far, the factor doubling with every
  /// further wait period (the filter then starts from about the best view the data offers, flagged in
  /// FilterCounters::anchor_wait_expired). 0 = wait for ever.
  double init_anchor_max_wait_s = 0.0;
  /// Batch start-up window [s]: the anchor's first usable view opens a window; when it has lasted this long, the
  /// IMU state at its start (pose, velocity, biases, gravity direction) is solved by Gauss-Newton over all corners of
  /// known tags in the window's frames, integrated with the window's IMU samples (filter.hpp, START-UP), and the
  /// EKF starts at the window's last frame with that solution's covariance. A single far or grazing tag's PnP
  /// attitude (tens of degrees off) is thereby never linearised into the state. 0 = start from the first view.
  double startup_window_s = 0.0;

  // --- camera-IMU extrinsics ---
  /// Estimate T_imu_cam online (adds 6 error-state dimensions).
  bool estimate_extrinsics = false;
  /// Initial extrinsic translation standard deviation per axis [m].
  double init_sigma_extrinsic_pos = 0.005;
  /// Initial extrinsic rotation standard deviation per axis [rad].
  double init_sigma_extrinsic_rot = 0.005;

  /// Tag size of `id` [m].
  double tagSize(int id) const {
    auto it = tag_sizes.find(id);
    return it == tag_sizes.end() ? default_tag_size : it->second;
  }
  /// Throws ConfigError if a value is out of range.
  void validate() const;
};

/// Parse a FilterConfig from YAML text. If the document has a top-level `filter:` map it is read from there
/// (other top-level keys belong to other components and are ignored), else the whole document is the filter map.
/// Missing keys keep their defaults. Throws InputError naming `source_name` (and the line) for malformed YAML,
/// an unknown key or a value of the wrong type; ConfigError for out-of-range values.
FilterConfig parseFilterConfig(const std::string& yaml_text, const std::string& source_name = "<string>");
/// Read and parse a file (see parseFilterConfig). Throws InputError if it cannot be read.
FilterConfig loadFilterConfig(const std::string& path);

}  // namespace tagvio
