# Full-length synthetic twin of TUM-VI room2: real motion, TUM-VI 512 rig, image formation on
# (as twin_room1).
name: twin_room2
rig: tumvi
scene: room
duration_s: 142.0
trajectory: {type: replay, gt_file: ../../../shared/data/tumvi_gt/dataset-room2_512_16.csv, start_s: 1.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true, light: 1.0}
calib_error: true
seeds: {motion: 0, imu: 62, scene: 62, image: 62}
