# Paper Figs. GS_psf_convergence, GS_psf_phases.
defaults:
  - fgs_schema
  - _self_
name: fgs
