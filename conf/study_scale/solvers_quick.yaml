# @package _global_
# A 48-pixel pupil (SEAL's sampling per lambda/D, half its pupil; the sensors study's quick system):
# three masks, four budgets up to 400, three amplitudes, in the main job's time budget.
system:
  name: seal48
  pupil_px: 48
  oversample: 4
  n_modes: 100
study:
  budgets: [5, 25, 100, 400]
  amplitudes: [0.5, 1.5, 2.5]
  mask_amplitudes:
    zernike: [0.1, 0.3, 0.5]
  n_screens: 3
  photons: [1.0e4, 1.0e8]
  noise_draws: 8
  batch_size: 3
