# @package _global_
study:
  n_screens: 2
  record_at: [1, 2, 3, 5, 10, 25, 50, 100, 200, 500, 1000]
  batch_size: 2
