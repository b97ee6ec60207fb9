# Synthetic twin of the paper's printer_02 (Indoor-Degraded): as printer_01, another room
# and a faster figure-eight.
name: printer_02
rig: d455
scene: printer
duration_s: 25.0
trajectory: {type: figure_eight, seed: 32, size_m: [0.8, 0.4], period_s: 3.5}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true}
calib_error: true
seeds: {motion: 32, imu: 32, scene: 32, image: 32}
