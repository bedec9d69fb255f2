# tagvio configuration for the Skybotix VI-Sensor (the sensor of the RCARS paper and of EuRoC): the recommended
# settings. Every value here equals the library default (tests/filter/test_filter_config.cpp proves it), so this
# file is the readable list of them; copy it to start a configuration of your own. Each component reads its own
# top-level section; unknown sections and keys are rejected with file and line. Derivations: docs/filter.md.

filter:
  tags:
    reference_id: -1            # id of the tag defining the workspace frame "ref"; -1 = the first tag seen [-]
    default_size: 0.088         # outer edge of the black border [m]
    sizes: {}                   # per-id sizes overriding the default, e.g. {3: 0.16, 7: 0.05} [m]
  update:
    sigma_px_per_radps: 0.0     # corner noise growth with the body rate (motion blur): sigma^2 += (this * |w|)^2 [px/(rad/s)]; `tagvio validate` measures it
    chi2_threshold: 42.32       # gate on the NIS of one 8-row tag update: the 99.9 % point of the default corner model's calibrated views [-]
    max_consecutive_rejections: 3  # gated updates in a row after which a tag is re-initialised (or the pose re-seeded), at least [-]
    rejections_per_view: 0.1    # an estimated tag's limit: this times its accepted updates, if more [-]
    max_tag_reinitialisations: 3  # a tag re-initialised this often is inconsistent (wrong size, loose, id printed twice): out for good [-]
    image_margin_px: 2.0        # corners closer than this to the image border are not used [px]
    corner_bias_px: 0.0         # detector's inward corner bias, undone by moving corners outward (config/euroc_aprilgrid.yaml measures it) [px]
  new_tags:
    max_rot_sigma: 1.0          # a new tag enters when its PnP attitude sigma (RMS of 3 axes) is below this; 1 = no limit [rad]
    window_s: 0.0               # multi-view initialisation over the last this many seconds of views (0 = single views) [s]
    pnp_ambiguity_px: 0.3       # IPPE solutions closer than this in RMS reprojection: take the one facing the camera [px]
  imu:
    noise_scale: 1.0            # factor on the calibrated Kalibr noise densities [-]
  startup:
    gravity_window_s: 0.2       # accelerometer window averaged for the initial gravity direction [s]
    sigma_velocity: 1.0         # initial velocity sigma per axis [m/s]
    sigma_accel_bias: 0.1       # initial accelerometer bias sigma per axis [m/s^2]
    sigma_gyro_bias: 0.01       # initial gyroscope bias sigma per axis [rad/s]
    sigma_gravity_min: 0.005    # floor of the initial gravity-direction sigma per tilt axis [rad]
    sigma_motion_accel: 0.5     # mean motion acceleration over the gravity window, sigma per axis (0: start at rest) [m/s^2]
    anchor_max_rot_sigma: 1.0   # start at an anchor view whose PnP attitude sigma is below this; 1 = no limit [rad]
    anchor_max_wait_s: 0.0      # after this long, accept a view within 1.5x (doubling per period) of the best seen (0 = wait for ever) [s]
    window_s: 0.0               # batch start-up over this first window of anchor views (0 = start from one view) [s]
  extrinsics:
    estimate: false             # estimate T_imu_cam online (6 more error-state dimensions) [-]
    sigma_pos: 0.005            # initial extrinsic translation sigma per axis [m]
    sigma_rot: 0.005            # initial extrinsic rotation sigma per axis [rad]
  intrinsics:
    estimate: false             # estimate [fx fy cx cy distortion...] online (4 + coefficients more dimensions) [-]
    sigma_focal_px: 5.0         # initial sigma of fx and fy [px]
    sigma_center_px: 5.0        # initial sigma of cx and cy [px]
    sigma_distortion: 0.01      # initial sigma of each distortion coefficient [-]
  time_offset:
    estimate: false             # estimate a correction to timeshift_cam_imu online (1 more dimension) [-]
    sigma_s: 0.01               # its initial sigma [s]
  tag_size:
    estimate: false             # estimate one scale on every tag's size online, observable through the IMU (needs startup.window_s and new_tags.window_s 0) [-]
    sigma: 0.1                  # initial sigma of that scale [-]
  corner_noise:
    # AprilTag's corner errors are not white (docs/filter.md, "Corner noise"): each tag's quad carries slowly varying
    # shift/scale/rotation offsets, partly shared by the tags of a frame, plus the detector's mean shift. The model's
    # shape below is `tagvio montecarlo calibrate-noise --scene table --motion handheld --frames 400` on renders of
    # this rig; its size is measured online (scale: auto): before the start from the single-tag PnP residuals of the
    # first views against pnp_residual_px, then from the updates' NIS. `tagvio run` prints the scale it reached.
    model: gauss_markov         # white: R = update.sigma_px^2 I8 | gauss_markov: the lists below
    scale: auto                 # factor on every sigma below (and on update.sigma_px): a number, or auto [-]
    pnp_residual_px: 0.0525     # single-tag PnP residual sigma per coordinate of the calibrated views (scale 1) [px]
    white_px: [0.047095, 0.0611248, 0.0665474]              # white sigma of shift/scale, rotation, non-rigid modes [px]
    tag_sigma_px: [0.0285808, 0.0177637, 0.00789724, 0.0210479]  # each tag's Gauss-Markov offsets: shift u, shift v, scale, rotation [px]
    tag_time_s: [0.360133, 0.411152, 2.1737, 0.359383]     # and their correlation times [s]
    shared_sigma_px: [0.0639588, 0.0317367, 0.0338428]     # offsets shared by the tags of a frame (with the mean shift): shift u, shift v, scale [px]
    shared_time_s: [20, 15.7415, 2.17747]                  # and their correlation times [s]
    camera_offset_correlation: 0.7  # a stereo rig: correlation of cam1's offsets with cam0's (their per-tag corner biases on blurred stereo renders, tools/stereo_corner_bias.py) [-]
    # tags small in the image: g = 1 / (1 + (side / small_tag_side_px)^small_tag_exponent), side the mean quad edge;
    # their corners move inward and scatter (tools/small_tag_noise.py fits these on renders of tags 12-100 px wide)
    small_tag_side_px: 16.8     # side at which g = 1/2 (about 2 px per cell of a tag36h11's 8-cell border square) [px]
    small_tag_exponent: 7.1     # steepness of g [-]
    small_tag_white_px: 0.36    # white sigma per corner coordinate at g = 1 [px]
    small_tag_scale_px: 0.80    # scale-mode sigma (twice the inward shift of each corner) at g = 1 [px]

detector:
  family: tag36h11              # tag36h11 | tag25h9 | tag16h5 | aprilgrid (Kalibr's two-cell border), or a list such as [tag36h11, tag25h9]: the k-th family's ids are offset by k * 1000
  quad_decimate: 2.0            # AprilTag quad_decimate (2 is more robust under blur than 1) [-]
  quad_sigma: 0.0               # Gaussian blur before quad detection [px]
  refine_edges: true            # AprilTag refine_edges [-]
  subpixel_edges: false         # re-fit each border edge as a blurred step, corners at the lines' intersections [-]
  threads: 1                    # AprilTag worker threads inside one detector [-]
  max_hamming: 1                # reject detections that corrected more bits than this [-]
  min_decision_margin: 20.0     # reject weaker detections [-]
  max_edge_offset_px: 1.5       # drop a detection whose quad edge is this far from the image's edge at 2 of 7 samples (0: no check) [px]
  grid_spacing: 0.3             # aprilgrid only: gap between tags / tag size; finds tags the grid's squares merge with (0: one pass) [-]
