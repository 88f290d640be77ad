# Paper section 4 (SEAL): a recording calibrated, fitted and replayed (study.recording=PATH, or a synthesised one).
defaults:
  - bench_replay_schema
  - _self_
name: bench_replay
