# @package _global_
# The SEAL system; budgets 5 ... 2000 iteration-equivalents, 3 masks, 10 screens per amplitude: every solver on
# all 10 up to 400, GS (the reference) to 2000 on the first 4 (what costs half the study's time on all of them).
study:
  n_screens: 10
  reference_screens: 4
  noise_draws: 20
  batch_size: 2
