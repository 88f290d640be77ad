"""Bridges to the simulators users already run: their sensor objects read into this package's reconstruction
model, their frames turned into measurements, any solver run on them.

- :func:`pipeline.interop.hcipy.from_hcipy`: HCIpy's ``PyramidWavefrontSensorOptics`` and
  ``ZernikeWavefrontSensorOptics``;
- :func:`pipeline.interop.oopao.from_oopao`: OOPAO's ``Pyramid`` (non-modulated; OOPAO is the ``interop`` extra).

What they share (:class:`~pipeline.interop.bridge.Bridge`) is in :mod:`pipeline.interop.bridge`.

A bridge reads the geometry from the object (pupil sampling, separation, focal sampling and field stop,
orientation, the detector window) and refuses in one line what it cannot map. The frames stay the other
simulator's: nothing here re-simulates them, so a reconstruction's error on them is a real model error (its
certificate says how well the model explains each frame).
"""
