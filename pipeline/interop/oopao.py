"""OOPAO's non-modulated pyramid read into this package's reconstruction model.

``bridge = from_oopao(wfs)`` takes an OOPAO ``Pyramid`` (``modulation=0``) and builds the
:class:`~pipeline.optics.sensor.FourierFilterModel` that sees what its camera sees; ``bridge.solve(frames,
"raar", 200)`` reconstructs OOPAO's own camera frames (``wfs.cam.frame``) with any solver. Nothing here imports
OOPAO: the geometry is read from the object. The correspondence:

* OOPAO propagates its telescope's pupil (``R`` px) zero-padded to ``N`` px with an FFT, multiplies by its
  mask, transforms back and bins the ``N x N`` intensity by ``k = R / nSubap`` onto its camera: the model's pupil
  is the camera's pixel (the pupil amplitude averaged over ``k x k`` blocks, ``nSubap`` px across) and its FFT
  grid the camera itself (``N / k`` px: OOPAO's focal sampling ``q = N / R`` and its periodic detector, whose
  halo wraps round, both kept);
* OOPAO's mask ``-(nSubap + sep)/2 * k * (|x| + |y|)`` (x: 2 pi / N per focal pixel) is the focal phase
  ``-2 pi (S / 2)(|fx| + |fy|)`` of a pyramid of separation ``S = (nSubap + sep) / nSubap`` pupil diameters;
  both propagate back with an inverse transform (no turn);
* with ``psfCentering`` (OOPAO's default) its focal samples sit half a pixel off the PSF and the apex in both
  axes: the model's are on the PSF, so the model takes the half-pixel tilt as its flat wavefront
  (:attr:`~pipeline.interop.bridge.Bridge.phase_offset`) and its apex half a pixel the other way.

What it cannot map it refuses in one line: a modulated pyramid, a rotated, shifted or rooftopped mask, a
spatial filter, detector binning, a telescope pupil that is not a whole number of pixels per subaperture.
"""

from __future__ import annotations

import numpy as np

from pipeline.interop.bridge import Bridge, binned_pupil, whole
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import bin_image
from pipeline.optics.sensor import FourierFilterModel

WHO = "interop.from_oopao"


def _refuse_unmapped(wfs) -> None:
    if getattr(wfs, "tag", None) != "pyramid" or not hasattr(wfs, "nSubap") or not hasattr(wfs, "telescope"):
        raise ValueError(f"{WHO}: cannot map a {type(wfs).__name__} (an OOPAO Pyramid only)")
    if float(wfs.modulation) != 0 or getattr(wfs, "user_modulation_path", None) is not None:
        raise ValueError(f"{WHO}: a modulated pyramid is not mapped (modulation={wfs.modulation}; "
                         "the non-modulated PWFS only)")
    for key in ("rooftop", "theta_rotation"):
        if float(getattr(wfs, key, 0) or 0) != 0:
            raise ValueError(f"{WHO}: {key}={getattr(wfs, key)} is not mapped (the nominal pyramid only)")
    if getattr(wfs, "old_mask", False):
        raise ValueError(f"{WHO}: old_mask=True is not mapped")
    if not np.array_equal(np.asarray(wfs.m), np.asarray(wfs.initial_m)):
        raise ValueError(f"{WHO}: a mask moved by apply_shift_wfs is not mapped (the nominal pyramid only)")
    if getattr(wfs, "spatialFilter", None) is not None:
        raise ValueError(f"{WHO}: a spatial filter is not mapped")
    if int(getattr(wfs, "binning", 1)) != 1 or int(getattr(wfs.cam, "binning", 1)) != 1:
        raise ValueError(f"{WHO}: detector binning is not mapped (binning={wfs.binning})")


def from_oopao(wfs, n_modes: int = 100, unwrap: str = "wls", reference=None) -> Bridge:
    """The :class:`~pipeline.interop.bridge.Bridge` of an OOPAO ``Pyramid`` with ``modulation=0``.

    Parameters
    ----------
    wfs : OOPAO.Pyramid.Pyramid
        The sensor, calibrated as OOPAO builds it (its telescope, source, mask and camera are read from it).
    n_modes : int
        Zernike modes of the model's basis (Noll 2 ...).
    unwrap : str
        The solvers' unwrapping (:func:`pipeline.reconstruct.unwrap.unwrap_phase`).
    reference : ndarray, shape (nSubap * N / R,) * 2, optional
        A flat-wavefront camera frame in the units of the frames to come; default OOPAO's own noiseless
        reference (``wfs.referencePyramidFrame`` binned onto the camera, times its quantum efficiency).

    Returns
    -------
    Bridge
        ``solve(frames, solver, budget)`` on ``wfs.cam.frame``-shaped frames; phases [rad] at the source's
        wavelength on the camera's pupil pixels (``to_model_grid`` bins OOPAO's ``R``-px phases the same way).
    """
    _refuse_unmapped(wfs)
    tel = wfs.telescope
    r, nsub, n = int(tel.resolution), int(wfs.nSubap), int(wfs.resolution)
    k = whole(r / nsub, "the telescope's resolution in pixels per subaperture", WHO)
    cam = whole(n / k, "the padded grid in camera pixels", WHO)
    if int(wfs.cam.resolution) != cam:
        raise ValueError(f"{WHO}: the camera ({wfs.cam.resolution} px) is not the padded grid binned by {k} "
                         f"({cam} px)")
    corner = whole((n // 2 - r // 2) / k + 1, "the pupil's corner in camera pixels", WHO) - 1
    intensity = np.broadcast_to(np.asarray(wfs.src.intensity, np.float64), (r, r)) * np.asarray(tel.pupil, float)
    if not intensity.max() > 0:
        raise ValueError(f"{WHO}: the telescope's pupil receives no light")
    amplitude = np.sqrt(intensity / intensity.max())
    pupil = binned_pupil(amplitude, k, nsub, WHO)
    q = cam / nsub
    centred = bool(wfs.psfCentering)
    apex = -0.5 / q if centred else 0.0
    mask = FocalMask.pyramid((nsub + float(wfs.n_pix_separation)) / nsub)
    if mask.phase(np.array(1.0), np.array(1.0)) > 0:     # OOPAO's sign: -2 pi (S / 2)(|fx| + |fy|)
        mask = FocalMask(-np.asarray(mask.tilts))
    model = FourierFilterModel(pupil, mask, n_fft=cam, apex_offset=(apex, apex))
    if model.offset != corner:
        raise ValueError(f"{WHO}: the pupil sits at camera pixel {corner}, not centred as the model needs "
                         f"({model.offset}): an odd margin")
    offset = None
    if centred:
        yy, xx = np.mgrid[0:nsub, 0:nsub] + model.offset
        offset = -np.pi * (xx + yy) / cam                # half a focal pixel in x and y, rad
    window = (slice(0, cam), slice(0, cam))
    bridge = Bridge(model, window, rotate=False, k=k, n_input=r, n_modes=n_modes, unwrap=unwrap,
                    phase_offset=offset)
    if reference is None:
        reference = bin_image(np.asarray(wfs.referencePyramidFrame, np.float64), k) * float(
            getattr(wfs.cam, "QE", 1.0))
    bridge.calibrate(reference)
    return bridge


__all__ = ["from_oopao"]
