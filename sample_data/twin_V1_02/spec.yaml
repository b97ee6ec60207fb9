# Full-length synthetic twin of EuRoC V1_02_medium: real (fast) motion, EuRoC rig, bright room
# (light 2), image formation on,
# the IMU biases of the ground-truth file, calibration error (registry, docs/simulation.md).
name: twin_V1_02
rig: euroc
scene: room
duration_s: 81.5
trajectory: {type: replay, gt_file: ../../../shared/data/euroc_gt/V1_02_medium.csv, start_s: 1.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true, light: 2.0}
calib_error: true
seeds: {motion: 0, imu: 72, scene: 72, image: 72}
