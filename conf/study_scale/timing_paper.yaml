# @package _global_
study:
  fft_repeats: 100
  gs_repeats: 15
  gs_iterations: 30
  throughput_seconds: 10.0
