# Paper Fig. SEAL_psfs, in simulation: a static D/r0 = 32 screen corrected by an integrator.
defaults:
  - closed_loop_schema
  - _self_
name: closed_loop
