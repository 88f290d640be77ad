# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  rms_max: 1.5
  rms_step: 0.5
  n_screens: 2
  batch_size: 2
