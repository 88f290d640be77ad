# The SEAL testbed's nPWFS (UC Santa Cruz), as simulated in the paper.
defaults:
  - system_schema
  - _self_
name: seal
pupil_px: 106
q: 4.0
oversample: 4
n_modes: 500
mask:
  kind: pyramid
  separation: 1.2
wavelength: 635.0e-9
