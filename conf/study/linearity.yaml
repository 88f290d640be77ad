# Paper Figs. linearityCurves, linearityCurves_iterations.
defaults:
  - linearity_schema
  - _self_
name: linearity
modes: [6, 19, 150, 490]
