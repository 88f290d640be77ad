# @package _global_
# Fidelity experiment e: GS's small-phase error floor at the pupil edge. The model change tested: GS's
# pupil amplitude with a grey edge (system.pupil_edge=grey: each model pixel's area fraction inside the
# disk, integrated on the simulator's 4x finer grid, i.e. what the simulator's binning sees) against the
# binary pupil. eps on the full pupil and on the interior (4 px eroded), von Karman screens scaled to
# 0.05 ... 3 rad rms; the measurements come from the 4x finer simulator in both.
#   python -m pipeline -m +experiment=e_edge_floor
#   python -m pipeline collect results_dir=results/experiments/e_edge_floor/multirun
defaults:
  - override /study: dynamic_range
  - override /scale: quick
results_dir: results/experiments/e_edge_floor
cache_dir: results/experiments/.cache
study:
  levels: [0.05, 0.1, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0]
  n_screens: 4
hydra:
  sweeper:
    params:
      system.pupil_edge: binary,grey
