# @package _global_
study:
  amplitude_max: 3.0
  n_amplitudes: 25
  batch_size: 13
