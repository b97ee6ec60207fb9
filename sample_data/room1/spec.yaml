# Synthetic sample: the real TUM-VI room1 motion (30 s of it) replayed with the TUM-VI 512
# rig in a simulated textured room. Rendered on demand into render/ (ffinit_core.sim).
name: room1
rig: tumvi
scene: room
duration_s: 30.0
trajectory:
  type: replay
  gt_file: room1_motion.csv
  start_s: 1.0
# IMU: the TUM-VI rig's noise densities and residual biases (the calibration registry,
# ffinit_core/world; docs/simulation.md). Noise-free images, no calibration error: the
# tests' idealized sample.
imu: {noise: true, initial_bias: true, bias_walk: true}
seeds: {motion: 0, imu: 1, scene: 1}
