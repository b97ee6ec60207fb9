# Synthetic twin of the paper's lift_02 (Indoor-Degraded): as lift_01, another cabin and
# motion.
name: lift_02
rig: d455
scene: lift
duration_s: 25.0
trajectory: {type: figure_eight, seed: 42, size_m: [0.45, 0.25], period_s: 3.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true}
calib_error: true
seeds: {motion: 42, imu: 42, scene: 42, image: 42}
