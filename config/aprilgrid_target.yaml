# Kalibr AprilGrid target: the 6 x 6 board of the `aprilgrid` scene and of the EuRoC imu_april recording
# (`tagvio calibrate --board`, `tagvio detect --board`). Tag ids row-major from the bottom-left tag.
target_type: 'aprilgrid'
tagCols: 6
tagRows: 6
tagSize: 0.088      # outer edge of a tag's black border [m]
tagSpacing: 0.3     # gap between tags / tagSize [-]
