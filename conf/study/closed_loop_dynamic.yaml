# Beyond the paper: the closed loop on frozen-flow turbulence, with loop delay and GS iterations per frame.
defaults:
  - closed_loop_dynamic_schema
  - _self_
name: closed_loop_dynamic
