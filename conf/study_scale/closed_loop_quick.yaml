# @package _global_
study:
  n_screens: 2
  n_steps: 50
