# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  modes: [6, 19]
  amplitude_max: 2.0
  n_amplitudes: 9
  n_iter: [1, 5, 20]
  gs_iterations: 5
  batch_size: 9
