# @package _global_
study:
  sizes: [64, 128]
  fft_repeats: 3
  fft_calls: 2
  gs_repeats: 1
  gs_iterations: 2
  batches: [1, 2]
  throughput_seconds: 0.2
  pupil_px: 24
