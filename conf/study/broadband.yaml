# Paper Figs. Z19_broadband, convergence_broadband (550-800 nm, 50 samples, model at 675 nm).
defaults:
  - broadband_schema
  - _self_
name: broadband
