# @package _global_
# The SEAL system; budgets 5 ... 2000 iteration-equivalents, 20 screens per amplitude, 3 masks.
study:
  n_screens: 20
  noise_draws: 20
  batch_size: 2
