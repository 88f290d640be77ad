# @package _global_
# Fidelity experiment a: f-GS after one iteration (paper: ~3x lower error than GS at D/r0 = 32).
# Swept: the PSF camera's sampling (SEAL's 2.3 x Nyquist vs 4.6), the screens projected on the 500 modes or
# not, and the error of the unwrapped vs the wrapped estimate. The summary reports eps after 1 and 2 iterations
# (one iteration = one full pupil -> detector -> pupil loop) and their ratio at every recorded iteration.
#   python -m pipeline -m +experiment=a_fgs_first_iteration
#   python -m pipeline collect results_dir=results/experiments/a_fgs_first_iteration/multirun
defaults:
  - override /study: fgs
  - override /scale: quick
results_dir: results/experiments/a_fgs_first_iteration
cache_dir: results/experiments/.cache
study:
  n_screens: 4
  record_at: [1, 2, 3, 5, 10, 25]
hydra:
  sweeper:
    params:
      study.camera_sampling: 2.3,4.6
      study.project_screens: true,false
      system.unwrap: wls,none
