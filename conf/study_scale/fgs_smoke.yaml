# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  d_over_r0: [32.0]
  n_screens: 2
  record_at: [1, 5, 20]
