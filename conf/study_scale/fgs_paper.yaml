# @package _global_
study:
  d_over_r0: [8.0, 32.0]
  n_screens: 10
  record_at: [1, 2, 3, 5, 10, 25, 50, 100, 200, 500, 1000, 2000, 4000]
