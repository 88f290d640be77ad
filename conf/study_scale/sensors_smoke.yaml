# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  amplitudes: [-1.0, 0.5, 1.0]
  n_screens: 2
  photons: [1.0e4, 1.0e6]
  noise_draws: 3
  batch_size: 2
