# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  masks: [pyramid, zernike]
  budgets: [2, 6]
  amplitudes: [0.5]
  n_screens: 2
  reference_screens: 1   # GS to the largest budget on screen 0 only (the batch's two runs)
  photons: [1.0e4]
  noise_draws: 3
  noise_budget: 4
  batch_size: 2
  mask_amplitudes:
    zernike: [0.2]
