# Full-length synthetic twin of EuRoC V1_03_difficult: real fast motion, EuRoC rig, indoor
# light 1 (auto exposure ~10 ms of the VI-Sensor's up to 16 ms): motion blur of several px,
# image formation on,
# the IMU biases of the ground-truth file, calibration error (registry, docs/simulation.md).
name: twin_V1_03
rig: euroc
scene: room
duration_s: 102.5
trajectory: {type: replay, gt_file: ../../../shared/data/euroc_gt/V1_03_difficult.csv, start_s: 1.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true, light: 1.0}
calib_error: true
seeds: {motion: 0, imu: 73, scene: 73, image: 73}
