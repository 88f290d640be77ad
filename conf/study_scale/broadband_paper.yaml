# @package _global_
study:
  n_amplitudes: 41
  n_screens: 10
  record_at: [1, 2, 5, 10, 25, 50, 100, 200, 500, 1000, 2000]
