# Full-length synthetic twin of TUM-VI room1: the real motion-capture trajectory
# (../shared/data, read in place), the TUM-VI 512 rig (camera, IMU noise, 20 Hz), auto exposure
# of a few ms, image formation on, the TUM-VI residual IMU biases and calibration error
# (registry, docs/simulation.md).
name: twin_room1
rig: tumvi
scene: room
duration_s: 139.0
trajectory: {type: replay, gt_file: ../../../shared/data/tumvi_gt/dataset-room1_512_16.csv, start_s: 1.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true, light: 1.0}
calib_error: true
seeds: {motion: 0, imu: 61, scene: 61, image: 61}
