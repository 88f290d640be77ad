# A Keck-like segmented pupil in front of SEAL's nPWFS: hexagonal segments 7 across (the 36-segment tiling, cut by
# the disk), a central obstruction of 0.24 D, 6 spider vanes. A stand-in, not Keck's exact outline; its gaps are
# widened to 0.004 D (4 cm on 10 m, ~2 simulator pixels) so that the simulator resolves them.
defaults:
  - system_schema
  - _self_
name: keck
pupil_px: 106
q: 4.0
oversample: 4
n_modes: 500
mask:
  kind: pyramid
  separation: 1.2
obstruction: 0.24
pupil:
  segments_across: 7
  gap: 0.004
  vanes: 6
  vane_width: 0.0025
  vane_angle_deg: 30.0
wavelength: 635.0e-9
