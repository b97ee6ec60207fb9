# Full-length synthetic twin of TUM-VI room3: real motion, TUM-VI 512 rig, image formation on
# (as twin_room1).
name: twin_room3
rig: tumvi
scene: room
duration_s: 139.0
trajectory: {type: replay, gt_file: ../../../shared/data/tumvi_gt/dataset-room3_512_16.csv, start_s: 1.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true, light: 1.0}
calib_error: true
seeds: {motion: 0, imu: 63, scene: 63, image: 63}
