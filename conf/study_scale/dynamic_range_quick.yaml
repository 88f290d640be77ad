# @package _global_
study:
  rms_max: 3.0
  rms_step: 0.25
  n_screens: 4
  batch_size: 4
