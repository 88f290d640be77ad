# minutes: the README main job, SEAL system
defaults:
  - scale_schema
  - _self_
name: quick
