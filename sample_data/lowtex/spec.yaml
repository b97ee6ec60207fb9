# Synthetic sample: a degraded (low-texture) room, handheld motion, TUM-VI 512 rig.
name: lowtex
rig: tumvi
scene: lowtex
duration_s: 12.0
trajectory: {type: handheld, seed: 3}
imu: {noise: true, initial_bias: true, bias_walk: true}
seeds: {motion: 3, imu: 3, scene: 3}
