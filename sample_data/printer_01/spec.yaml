# Synthetic twin of the paper's printer_01 (Indoor-Degraded): near-blank white walls and a
# copier and shelves with a periodic front (repetitive texture; the paper counts 50-60
# features per frame there), D455-like rig, figure-eight, image formation on.
name: printer_01
rig: d455
scene: printer
duration_s: 25.0
trajectory: {type: figure_eight, seed: 31, size_m: [0.7, 0.35], period_s: 4.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true}
calib_error: true
seeds: {motion: 31, imu: 31, scene: 31, image: 31}
