# @package _global_
# A 48-pixel pupil (SEAL's sampling per lambda/D, half its pupil): three masks' interaction matrices
# and 16 amplitudes in the main job's time budget.
system:
  name: seal48
  pupil_px: 48
  oversample: 4
  n_modes: 100
study:
  amplitudes: [-3.0, -2.0, -1.5, -1.0, -0.75, -0.5, -0.25, -0.1, 0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0]
  n_screens: 4
  noise_draws: 10
  batch_size: 4
