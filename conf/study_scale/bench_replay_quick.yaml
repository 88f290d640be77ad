# @package _global_
study:
  synthetic:
    n_screens: 3
    focal_screens: 2
