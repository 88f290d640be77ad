# The paper's section 3.1: FFT and GS-iteration cost, throughput on this machine.
defaults:
  - timing_schema
  - _self_
name: timing
