# EuRoC/ASL sensor.yaml for cam0, written by tagvio (body frame = IMU frame)
sensor_type: camera
comment: cam0
T_BS:
  cols: 4
  rows: 4
  data: [0.014865542982048563, -0.99988092969828402, 0.0041402967942069744, -0.021640145497499999, 
         0.99955724900816945, 0.014967213324960649, 0.025715529947981965, -0.064676986768000003, 
         -0.025774436697419818, 0.003756188357946983, 0.99966072717795129, 0.0098107305894900004, 
         0, 0, 0, 1]
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.29599999999999, 367.21499999999997, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [0, 0, 0, 0]
# tagvio extension: t_imu = t_cam + timeshift_cam_imu [s]
timeshift_cam_imu: 0
