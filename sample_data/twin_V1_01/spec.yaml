# Full-length synthetic twin of EuRoC V1_01_easy: the real ground-truth trajectory
# (../shared/data, read in place), the EuRoC cam0 + IMU rig (20 Hz), a bright room (light 2:
# short auto exposure), image formation on,
# the IMU biases of the ground-truth file, calibration error (registry, docs/simulation.md).
name: twin_V1_01
rig: euroc
scene: room
duration_s: 143.0
trajectory: {type: replay, gt_file: ../../../shared/data/euroc_gt/V1_01_easy.csv, start_s: 1.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true, light: 2.0}
calib_error: true
seeds: {motion: 0, imu: 71, scene: 71, image: 71}
