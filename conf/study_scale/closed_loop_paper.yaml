# @package _global_
study:
  n_screens: 10
  n_steps: 50
  controllers: [linear, gs, gs_warm, fgs]
