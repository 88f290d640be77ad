# @package _global_
# SEAL as it is: the BMC's stroke (+-1.5 um of wavefront = +-14.84 rad at 635 nm: pipeline/control/loop_system.py SEAL_STROKE)
# and a zonal matrix measured as a bench measures it: 1e8 photons per frame (the paper's high flux, photon_noise),
# 10 frames averaged per push and per pull.
study:
  n_screens: 10
  n_steps: 50
  controllers: [linear, gs, gs_warm, fgs]
  im_photons: 1.0e8
  im_frames: 10
  dm:
    stroke: 14.84
