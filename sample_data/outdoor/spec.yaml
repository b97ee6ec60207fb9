# Synthetic sample: outdoor (ground, buildings, sky without depth), handheld, TUM-VI 512 rig.
name: outdoor
rig: tumvi
scene: outdoor
duration_s: 12.0
trajectory: {type: handheld, seed: 5}
imu: {noise: true, initial_bias: true, bias_walk: true}
seeds: {motion: 5, imu: 5, scene: 5}
