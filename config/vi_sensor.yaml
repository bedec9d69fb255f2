# tagvio default configuration for the Skybotix VI-Sensor (the sensor of the RCARS paper and of EuRoC).
# Each component reads its own top-level section; unknown keys inside a section are rejected.

# Tag EKF (estimator/include/tagvio/filter_config.hpp)
filter:
  # --- tags ---
  reference_tag_id: -1          # id of the tag defining the workspace frame "ref"; -1 = first tag seen [-]
  default_tag_size: 0.088       # outer edge of the black border [m]
  tag_sizes: {}                 # per-id sizes overriding the default, e.g. {3: 0.16, 7: 0.05} [m]
  # --- measurement ---
  sigma_px: 1.0                 # standard deviation of one corner coordinate in the raw image [px]
  chi2_threshold: 26.12         # gate on the NIS of one 8-row tag update; chi2_8(0.999) = 26.12 [-]
  max_consecutive_rejections: 3 # gated updates in a row after which a tag is re-initialised from PnP [-]
  update_iterations: 3          # Gauss-Newton iterations of each tag update (iterated EKF; 1 = plain EKF, the library default) [-]
  observability_constraint: false  # OC-EKF transition: no information from the IMU along a rotation of everything about the reference (library default true; needs update_iterations 1; this file starts from a well-determined anchor, where the iterated update passes the dense Monte Carlo, docs/accuracy.md session 5) [-]
  init_tag_max_rot_sigma: 0.01  # a new tag enters the state only when its PnP attitude sigma (one view, or the multi-view fit below) is below this [rad]
  init_tag_window_s: 1.0         # multi-view new-tag initialisation over the tag's views of the last this many seconds, their IMU poses cloned into the state (0 = single views only) [s]
  pnp_ambiguity_px: 0.3         # IPPE solutions closer than this in RMS reprojection: take the one facing the camera [px]
  image_margin_px: 2.0          # corners closer than this to the image border are not used [px]
  corner_bias_px: 0.0           # detector's inward corner bias, undone by moving corners outward (0.22 on real EuRoC, docs/accuracy.md) [px]
  corner_offset_sigma_px: 0.0   # time-correlated part of the corner error as Gauss-Markov offset states, 8 per tag; sigma_px is then the white part (0 = off) [px]
  corner_offset_time_s: 0.4     # correlation time of those offsets [s]
  # --- IMU ---
  imu_noise_scale: 1.0          # factor on the calibrated Kalibr noise densities [-]
  gravity_window_s: 0.2         # accelerometer window averaged for the initial gravity direction [s]
  # --- initial uncertainty ---
  init_sigma_velocity: 1.0      # initial velocity sigma per axis [m/s]
  init_sigma_accel_bias: 0.1    # initial accelerometer bias sigma per axis [m/s^2]
  init_sigma_gyro_bias: 0.01    # initial gyroscope bias sigma per axis [rad/s]
  init_sigma_gravity_min: 0.005 # floor of the initial gravity-direction sigma per tilt axis [rad]
  init_sigma_motion_accel: 0.5  # mean motion acceleration over the gravity window, sigma per axis (0: start at rest) [m/s^2]
  init_anchor_max_rot_sigma: 0.02  # start-up waits for an anchor PnP with attitude sigma (RMS of 3 axes) below this [rad]
  init_anchor_max_wait_s: 0.0   # after this long without such a view, accept one within 1.5x (doubling per further wait) of the best sigma seen (0 = wait for ever; a far anchor can give metres of error, docs/accuracy.md) [s]
  startup_window_s: 1.0         # batch start-up: solve the start state over this first window of known-tag views (0 = single view) [s]
  # --- camera-IMU extrinsics ---
  estimate_extrinsics: false    # estimate T_imu_cam online (6 more error-state dimensions) [-]
  init_sigma_extrinsic_pos: 0.005  # initial extrinsic translation sigma per axis [m]
  init_sigma_extrinsic_rot: 0.005  # initial extrinsic rotation sigma per axis [rad]
