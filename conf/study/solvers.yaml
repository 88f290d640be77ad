# Beyond the paper: phase-retrieval solvers compared at equal cost (iteration-equivalents).
defaults:
  - solvers_schema
  - _self_
name: solvers
