# Paper Figs. convergence / convergence_comparison / convergence_phases.
defaults:
  - convergence_schema
  - _self_
name: convergence
d_over_r0: [1.0, 4.0, 8.0, 32.0]
project_screens: true
