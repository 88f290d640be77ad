# @package _global_
study:
  n_screens: 10
  record_at: [1, 2, 3, 5, 7, 10, 15, 20, 25, 35, 50, 70, 100, 150, 200, 300, 500, 700, 1000, 1500, 2000, 3000, 4000]
  batch_size: 2
