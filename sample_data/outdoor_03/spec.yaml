# Synthetic twin of the paper's outdoor_03 (Outdoor): distant buildings (15-70 m), a wide
# ground and open sky, daylight, D455-like rig, figure-eight, image formation on.
name: outdoor_03
rig: d455
scene: outdoor_far
duration_s: 25.0
trajectory: {type: figure_eight, seed: 53, size_m: [0.8, 0.4], period_s: 4.0, pitch_deg: 9}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true}
calib_error: true
seeds: {motion: 53, imu: 53, scene: 53, image: 53}
