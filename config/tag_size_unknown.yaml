# tagvio configuration for tags whose printed size is not known to better than a few percent: set
# filter.tags.default_size (and tags.sizes) to your best guess, and the filter estimates one scale on all of them
# from the IMU. Everything not set here keeps the library defaults (config/vi_sensor.yaml). Each difference and why:
#  - tag_size.estimate: the scale as a state (docs/filter.md, "Tag size from the IMU"). A wrong size scales the
#    whole map and trajectory, and only the accelerometer tells it.
#  - extrinsics.estimate: the views also tell the scale through the camera's lever arm about the IMU (the camera
#    moves by R t_imu_cam when the rig turns), so the calibration's millimetres of lever-arm error go into the scale.
#    On the real EuRoC recording with the extrinsics fixed the scale read 9 % off after 1 s of gentle motion (the
#    camera 13 cm off) and ended 0.57 % off the printed 88 mm at a sigma of 0.03 %; with them estimated it ends 0.20 %
#    off from a size configured 5 % too large.
# Measured (`tagvio validate ../shared/data/euroc_imu_april --config C`, C this file with tags.default_size 0.0924,
# 5 % too large; RealEurocTagSizeUnknown.* in tests/system/test_real_euroc.cpp): size found 87.83 mm, map 0.73 mm RMS
# against the board; the camera is up to 100 mm off the board PnP in the first seconds while the IMU corrects the
# 5 %, 18.3 mm RMS over the run (12.5 mm with the right size and the defaults).
# The scale cannot go with the windowed start-up or multi-view new tags, nor with a map (--map): the parser says so.

filter:
  tag_size:
    estimate: true
  extrinsics:
    estimate: true
