# @package _global_
# A 48-px pupil and a 12-actuator DM (4 px per actuator): the loop's dynamics in about a minute.
system:
  pupil_px: 48
  n_modes: 100
study:
  d_over_r0: [8.0, 16.0]
  n_steps: 100
  settle_steps: 40
  dm:
    actuators_across: 16
    pupil_actuators: 12.0
