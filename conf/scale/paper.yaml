# the paper's statistics (hours)
defaults:
  - scale_schema
  - _self_
name: paper
