# @package _global_
study:
  photons: [1.0e2, 8.0e3, 1.0e4, 1.0e6, 1.0e8]
  n_realizations: 20
