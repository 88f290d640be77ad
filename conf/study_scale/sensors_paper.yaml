# @package _global_
# The SEAL system of the paper's studies; the default amplitudes, +-0.05 ... +-3 rad rms (32).
study:
  n_screens: 10
  noise_draws: 20
  batch_size: 5
