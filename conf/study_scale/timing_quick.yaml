# @package _global_
# Medians of fewer rounds than the default (paper-faithful) settings: the ratios move by a few %.
study:
  fft_repeats: 12
  gs_repeats: 3
  gs_iterations: 15
  throughput_seconds: 2.0
