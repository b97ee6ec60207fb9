# Synthetic twin of the paper's outdoor_02 (Outdoor): distant buildings (15-70 m), a wide
# ground and open sky, daylight, D455-like rig, figure-eight, image formation on.
name: outdoor_02
rig: d455
scene: outdoor_far
duration_s: 25.0
trajectory: {type: figure_eight, seed: 52, size_m: [0.8, 0.4], period_s: 4.0, pitch_deg: 6}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true}
calib_error: true
seeds: {motion: 52, imu: 52, scene: 52, image: 52}
