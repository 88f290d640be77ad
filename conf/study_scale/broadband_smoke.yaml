# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  n_wavelengths: 5
  n_amplitudes: 5
  n_iter: [1, 5, 20]
  n_screens: 2
  record_at: [1, 5, 20]
  noll: 19
