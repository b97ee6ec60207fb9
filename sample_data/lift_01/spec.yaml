# Synthetic twin of the paper's lift_01 (Indoor-Degraded, little visual information): a
# small lift cabin with brushed-metal walls, a control panel and a handrail, dim light,
# D455-like rig, a small figure-eight, image formation on.
name: lift_01
rig: d455
scene: lift
duration_s: 25.0
trajectory: {type: figure_eight, seed: 41, size_m: [0.4, 0.25], period_s: 3.5}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true}
calib_error: true
seeds: {motion: 41, imu: 41, scene: 41, image: 41}
