# Paper Fig. linearity_scatter (dynamic-range plot).
defaults:
  - dynamic_range_schema
  - _self_
name: dynamic_range
