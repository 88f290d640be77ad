# @package _global_
study:
  d_over_r0: [32.0]
  n_screens: 2
  record_at: [1, 2, 5, 10, 25, 100, 200, 500, 1000]
