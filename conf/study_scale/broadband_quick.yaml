# @package _global_
study:
  n_amplitudes: 11
  n_screens: 2
