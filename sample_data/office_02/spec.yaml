# Synthetic twin of the paper's office_02 (Indoor-Structured): as office_01, another office
# and a faster, wider figure-eight.
name: office_02
rig: d455
scene: office
duration_s: 25.0
trajectory: {type: figure_eight, seed: 22, size_m: [0.9, 0.4], period_s: 3.5}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true}
calib_error: true
seeds: {motion: 22, imu: 22, scene: 22, image: 22}
