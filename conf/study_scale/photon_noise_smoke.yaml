# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  photons: [1.0e3, 1.0e6]
  n_realizations: 6
  gs_iterations: 5
