# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  d_over_r0: 8.0
  n_screens: 2
  n_steps: 6
  report_step: 3
  camera_px: 32
  dm:
    actuators_across: 10
    pupil_actuators: 8.0
