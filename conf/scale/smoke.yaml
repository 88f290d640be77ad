# seconds: the CI end-to-end run (study_scale/<study>_smoke.yaml also shrinks the system)
defaults:
  - scale_schema
  - _self_
name: smoke
