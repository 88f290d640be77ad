# A small system for tests and smoke runs: same physics, seconds instead of minutes.
defaults:
  - system_schema
  - _self_
name: tiny
pupil_px: 24
q: 4.0
oversample: 2
n_modes: 30
mask:
  kind: pyramid
  separation: 1.2
