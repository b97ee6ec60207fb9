# Synthetic twin of the paper's outdoor_04 (Outdoor, open sky: every method fails there):
# a few low buildings 50-90 m away, the camera pitched up 25 deg so the image is mostly sky,
# daylight, D455-like rig, figure-eight, image formation on.
name: outdoor_04
rig: d455
scene: open_sky
duration_s: 25.0
trajectory: {type: figure_eight, seed: 54, size_m: [0.8, 0.4], period_s: 4.0, pitch_deg: 25.0}
imu: {noise: true, initial_bias: true, bias_walk: true}
image: {enabled: true}
calib_error: true
seeds: {motion: 54, imu: 54, scene: 54, image: 54}
