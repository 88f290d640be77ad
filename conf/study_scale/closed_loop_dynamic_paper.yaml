# @package _global_
# SEAL's system and DM, its stroke and a zonal matrix measured as on the bench (as closed_loop's paper scale,
# which shares the registration and the matrix through the cache).
study:
  d_over_r0: [16.0, 32.0]
  n_steps: 200
  settle_steps: 50
  im_photons: 1.0e8
  im_frames: 10
  dm:
    stroke: 14.84
