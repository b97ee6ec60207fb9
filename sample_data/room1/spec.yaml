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
# IMU biases at 0.9x the raw-sensor range of DESIGN §8 (docs/emulator.md, "Calibration"): with
# the full range a perfect model's zero-bias linear stage already errs 2.38 deg on average,
# above the paper's pi3 row on TUM-VI (1.80 deg +30 %, same IMU as its VGGT row).
imu: {noise: true, initial_bias: true, bias_walk: true, bias_scale: 0.9}
seeds: {motion: 0, imu: 1, scene: 1}
