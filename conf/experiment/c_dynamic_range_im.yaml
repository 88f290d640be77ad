# @package _global_
# Fidelity experiment c: the dynamic-range ratio (paper ~3, ours 5-7) against how the linear nPWFS's
# interaction matrix is built: on the measuring simulator (as a bench measures its own) or on the
# reconstruction model, with push-pull amplitudes of 0.01 and 0.1 rad rms.
#   python -m pipeline -m +experiment=c_dynamic_range_im
#   python -m pipeline collect results_dir=results/experiments/c_dynamic_range_im/multirun
defaults:
  - override /study: dynamic_range
  - override /scale: quick
results_dir: results/experiments/c_dynamic_range_im
cache_dir: results/experiments/.cache
hydra:
  sweeper:
    params:
      system.linear_im_on: simulator,model
      system.push_pull: 0.01,0.1
# The push-pull amplitudes are what this experiment varies: its matrices are push-pulls (not their derivative limit).
system:
  im_method: push_pull
