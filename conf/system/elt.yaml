# An ELT-like vaned pupil in front of SEAL's nPWFS: a central obstruction of 0.28 D and 6 spider vanes
# 0.013 D wide (0.5 m on 39 m). Its ~800 segments' 4-mm gaps (1e-4 D) are far below a pixel: left out.
defaults:
  - system_schema
  - _self_
name: elt
pupil_px: 106
q: 4.0
oversample: 4
n_modes: 500
mask:
  kind: pyramid
  separation: 1.2
obstruction: 0.28
pupil:
  vanes: 6
  vane_width: 0.013
  vane_angle_deg: 0.0
wavelength: 635.0e-9
