# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  d_over_r0: [4.0, 8.0]
  n_steps: 12
  settle_steps: 6
  camera_px: 32
  gs:
    iterations_per_frame: [1, 5]
    bootstrap_steps: 3
  dm:
    actuators_across: 10
    pupil_actuators: 8.0
