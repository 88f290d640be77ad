# @package _global_
system:
  name: tiny
  pupil_px: 24
  oversample: 2
  n_modes: 30
study:
  n_iter: 20
  record_at: [1, 5, 20]
  fit_max_nfev: 40
  synthetic:
    n_screens: 2
    focal_screens: 2
    d_over_r0: [4.0, 16.0]
    focal_camera_set: 16.0
    pupil:
      segments_across: 3
    z_amplitudes: [-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5]
