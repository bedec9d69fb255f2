# Online calibration: the recommended configuration (config/vi_sensor.yaml, the library defaults) plus the camera
# intrinsics [fx fy cx cy distortion] and the camera-IMU time offset as filter states (docs/filter.md, "Online
# calibration"). Use it when the calibration is doubtful: a focal length or a time offset a few per mille or
# milliseconds off. The estimates and their sigmas are in states.csv (per frame) and summary.json (at the end).
filter:
  startup:
    window_s: 0.5               # the time offset needs the velocity at the start: the batch window estimates it [s]
  intrinsics:
    estimate: true
  time_offset:
    estimate: true
