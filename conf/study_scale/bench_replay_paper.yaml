# @package _global_
study:
  synthetic:
    n_screens: 10
    focal_screens: 10
