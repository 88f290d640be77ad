# @package _global_
study:
  rms_max: 3.0
  rms_step: 0.1
  n_screens: 100
  batch_size: 5
