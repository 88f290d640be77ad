"""GS reconstruction of non-modulated pyramid wavefront sensor signals.

The numerical core (pure numpy/scipy/hcipy, arrays in and out):

- :mod:`pipeline.optics`: pupils, focal masks, the nPWFS / modulated / binned
  high-resolution sensors, the focal-plane camera, polychromatic light;
- :mod:`pipeline.basis`: the Zernike basis;
- :mod:`pipeline.atmosphere`, :mod:`pipeline.noise`: phase screens, photon noise;
- :mod:`pipeline.reconstruct`: linear, GS and f-GS reconstructors, phase
  unwrapping, error metrics.

The campaign layer (:mod:`pipeline.campaign`, :mod:`pipeline.cli`, the
studies in :mod:`studies`) runs studies as dask graphs into zarr stores.
"""

__version__ = "0.1.0"
