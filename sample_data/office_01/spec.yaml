# Synthetic twin of the paper's self-collected office_01 (Indoor-Structured): a D455-like
# rig (30 Hz RGB, 200 Hz consumer IMU) waved in a figure-eight for 25 s in a deep,
# cluttered office, with image formation (auto exposure, blur, sensor noise).
name: office_01
rig: d455
scene: office
duration_s: 25.0
trajectory: {type: figure_eight, seed: 21, size_m: [0.7, 0.35], period_s: 4.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true}
calib_error: true
seeds: {motion: 21, imu: 21, scene: 21, image: 21}
