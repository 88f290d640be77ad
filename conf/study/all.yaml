# Every study in turn, one folder each under results_dir.
defaults:
  - study_schema
  - _self_
name: all
