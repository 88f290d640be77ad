# Paper Figs. noise_propag, noise_propag_modes.
defaults:
  - photon_noise_schema
  - _self_
name: photon_noise
