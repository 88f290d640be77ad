# @package _global_
# Fidelity experiment b: GS after 4000 iterations vs f-GS after 1 (paper: GS no better), D/r0 = 32,
# two sets of screens (seeds) to show the scatter.
#   python -m pipeline -m +experiment=b_gs_4000
#   python -m pipeline collect results_dir=results/experiments/b_gs_4000/multirun
defaults:
  - override /study: fgs
  - override /scale: quick
results_dir: results/experiments/b_gs_4000
cache_dir: results/experiments/.cache
study:
  n_screens: 2
  record_at: [1, 2, 5, 10, 25, 100, 200, 500, 1000, 2000, 4000]
hydra:
  sweeper:
    params:
      seed: 0,1
