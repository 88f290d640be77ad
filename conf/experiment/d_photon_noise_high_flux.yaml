# @package _global_
# Fidelity experiment d: photon noise at high flux (paper: GS without unwrapping worse than linear and
# modulated; ours ~ linear), against the number of GS iterations.
#   python -m pipeline -m +experiment=d_photon_noise_high_flux
#   python -m pipeline collect results_dir=results/experiments/d_photon_noise_high_flux/multirun
defaults:
  - override /study: photon_noise
  - override /scale: quick
results_dir: results/experiments/d_photon_noise_high_flux
cache_dir: results/experiments/.cache
hydra:
  sweeper:
    params:
      study.gs_iterations: 5,25,200
