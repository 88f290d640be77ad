"""HCIpy's non-modulated pyramid and Zernike WFS read into this package's reconstruction model.

``bridge = from_hcipy(optics, aperture)`` takes an HCIpy ``PyramidWavefrontSensorOptics`` and the aperture
(a ``Field`` on its input grid) and builds the :class:`~pipeline.optics.sensor.FourierFilterModel` that sees
what it sees; ``bridge.solve(frames, "raar", 200)`` reconstructs HCIpy's own frames (its ``power``) with any
solver. The correspondence (also checked in ``tests/optics/hcipy_reference.py``):

* the model's pupil pixel is HCIpy's output pixel: the aperture is area-averaged onto it (the output pixel a
  whole number ``k`` of input pixels), the pupil ``D / output pixel`` pixels across;
* HCIpy's pyramid surface ``-sep / (2 (n - 1)) (|x| + |y|)`` is the focal phase ``-2 pi (sep / 2 D)(|fx| +
  |fy|)`` (fx in lambda/D): a symmetric pyramid of separation ``sep / D`` with that sign;
* HCIpy's focal field ends at its spatial filter (a disk of radius ``num_airy`` lambda/D, inside a square grid
  of half-side ``num_airy``); where that cuts the model's own field (half-side ``P / 2``) the model's mask
  carries the same stop (:class:`StoppedMask`);
* HCIpy propagates focal -> detector with a forward transform, the model with an inverse one: HCIpy's detector is
  the model's rotated by 180 degrees;
* HCIpy's detector window (its output grid) sits centred in the model's larger one: the measurement's support,
  the light outside it (the halo) unmeasured.

Its ``ZernikeWavefrontSensorOptics`` is the model's :class:`~pipeline.optics.mask.ZernikeDot` (the phase and
angular diameter of its dot, at the wavefronts' wavelength the caller gives) on its input grid, no turn.

What it cannot map it refuses in one line: a modulated pyramid, a grid that is not regular and square, output
pixels that are not a whole number of input pixels, a pupil that spans a fractional number of them.
"""

from __future__ import annotations

import numpy as np

from pipeline.hcipy_import import hcipy as _import_hcipy
from pipeline.interop.bridge import MIN_Q, Bridge, StoppedMask, binned_pupil, whole
from pipeline.optics.mask import FocalMask, ZernikeDot
from pipeline.optics.sensor import FourierFilterModel

WHO = "interop.from_hcipy"


def _square_regular(grid, what: str) -> tuple[int, float]:
    if not grid.is_regular or len(grid.dims) != 2 or grid.dims[0] != grid.dims[1] or \
            not np.isclose(grid.delta[0], grid.delta[1]):
        raise ValueError(f"interop.from_hcipy: the {what} grid must be regular and square")
    if not np.isclose(grid.x.min() + grid.x.max(), 0, atol=1e-9 * grid.delta[0]) or \
            not np.isclose(grid.y.min() + grid.y.max(), 0, atol=1e-9 * grid.delta[0]):
        raise ValueError(f"interop.from_hcipy: the {what} grid must be centred on the optical axis")
    return int(grid.dims[0]), float(grid.delta[0])


def from_hcipy(optics, aperture, n_modes: int = 100, q: float | None = None, unwrap: str = "wls",
               wavelength: float | None = None, pupil_diameter: float | None = None) -> Bridge:
    """The :class:`Bridge` of an HCIpy ``PyramidWavefrontSensorOptics`` (non-modulated) or
    ``ZernikeWavefrontSensorOptics``.

    Parameters
    ----------
    optics : hcipy.PyramidWavefrontSensorOptics or hcipy.ZernikeWavefrontSensorOptics
        The sensor, as the user built it (its grids, the pyramid's separation, wavelength and field stop, the
        Zernike dot's phase and angular diameter are read from it).
    aperture : hcipy.Field or ndarray
        The pupil's amplitude on ``optics.input_grid``.
    n_modes : int
        Zernike modes of the model's basis (Noll 2 ...).
    q : float, optional
        The model's focal sampling, pixels per lambda/D; default HCIpy's own pyramid grid (the two then
        discretise the pyramid's edges alike) but at least :data:`~pipeline.interop.bridge.MIN_Q` (a coarser
        HCIpy grid is further from the continuous sensor than a model at 8 is from it), raised where the
        model's detector would not hold the window. A Zernike WFS: :data:`~pipeline.interop.bridge.MIN_Q`.
    unwrap : str
        The solvers' unwrapping (:func:`pipeline.reconstruct.unwrap.unwrap_phase`).
    wavelength : float, optional
        A Zernike WFS only (its object keeps no wavelength): the wavefronts' wavelength, in the unit of its
        ``reference_wavelength`` (metres in most scripts). A pyramid's is read from it.
    pupil_diameter : float, optional
        A Zernike WFS only: the pupil diameter given to it (grid units); default the aperture's lit extent.
    """
    hcipy = _import_hcipy()
    if isinstance(optics, hcipy.ZernikeWavefrontSensorOptics):
        return _zernike(hcipy, optics, aperture, n_modes, q, unwrap, wavelength, pupil_diameter)
    if isinstance(optics, hcipy.ModulatedPyramidWavefrontSensorOptics):
        raise ValueError(f"{WHO}: a modulated pyramid is not mapped (the non-modulated PWFS only)")
    if not isinstance(optics, hcipy.PyramidWavefrontSensorOptics):
        raise ValueError(f"{WHO}: cannot map a {type(optics).__name__} (a PyramidWavefrontSensorOptics or "
                         "ZernikeWavefrontSensorOptics only)")
    return _pyramid(hcipy, optics, aperture, n_modes, q, unwrap)


def _pyramid(hcipy, optics, aperture, n_modes, q, unwrap) -> Bridge:
    n_in, d_in = _square_regular(optics.input_grid, "input")
    n_out, d_out = _square_regular(optics.output_grid, "output")
    try:
        wavelength, separation = float(optics._wavelength_0), float(optics._separation)
    except AttributeError:
        raise ValueError(f"{WHO}: this HCIpy's pyramid keeps no wavelength_0 or separation") from None
    focal_side = float(optics.focal_grid.delta[0] * optics.focal_grid.dims[0])
    diameter = 2 * wavelength * float(optics.num_airy) / focal_side     # its spatial_resolution = wavelength / D
    k = whole(d_out / d_in, "the output pixel in input pixels", WHO)
    p = whole(diameter / d_out, "the pupil diameter in output pixels", WHO)
    if n_in % k:
        raise ValueError(f"{WHO}: the input grid ({n_in} px) is not a whole number of output pixels")
    pupil = binned_pupil(np.abs(np.asarray(aperture, dtype=np.complex128)).reshape(n_in, n_in), k, p, WHO)
    q = max(wavelength / diameter / float(optics.focal_grid.delta[0]), MIN_Q) if q is None else float(q)
    n_fft = max(int(round(q * p)), n_out)
    n_fft += (n_fft - n_out) % 2                          # the window centred on the model's detector
    mask = FocalMask.pyramid(separation / diameter)
    if mask.phase(np.array(1.0), np.array(1.0)) > 0:     # HCIpy's sign: -2 pi (sep / 2)(|fx| + |fy|)
        mask = FocalMask(-np.asarray(mask.tilts))
    stop = getattr(optics.spatial_filter, "apodization", 1)
    radius = float(optics.num_airy)
    if not np.isscalar(stop) or radius < p / 2:          # a stop inside the model's field: the model has it too
        mask = StoppedMask(mask, radius if not np.isscalar(stop) else np.inf, square=radius)
    model = FourierFilterModel(pupil, mask, n_fft=n_fft)
    start = (n_fft - n_out) // 2
    window = (slice(start, start + n_out), slice(start, start + n_out))
    bridge = Bridge(model, window, rotate=True, k=k, n_input=n_in, n_modes=n_modes, unwrap=unwrap)
    bridge.calibrate(_flat_frame(hcipy, optics, aperture, wavelength))
    return bridge


def _zernike(hcipy, optics, aperture, n_modes, q, unwrap, wavelength, pupil_diameter) -> Bridge:
    """HCIpy's ZWFS: ``out = in - F^-1 (1 - exp(i theta)) D F in``, a forward then a backward Fraunhofer
    propagation (no turn), the detector its input grid; the dot is the model's :class:`ZernikeDot` with the
    area-weighted rim (HCIpy samples the dot finely)."""
    if wavelength is None or not np.isfinite(wavelength) or wavelength <= 0:
        raise ValueError(f"{WHO}: a ZernikeWavefrontSensorOptics keeps no wavelength: pass wavelength= (its "
                         f"wavefronts', > 0), got {wavelength}")
    n_in, d_in = _square_regular(optics.input_grid, "input")
    amp = np.abs(np.asarray(aperture, dtype=np.complex128)).reshape(n_in, n_in)
    if pupil_diameter is None:
        lit = np.flatnonzero(amp.any(axis=0) | amp.any(axis=1))
        pupil_diameter = (lit[-1] - lit[0] + 1) * d_in if lit.size else 0.0
    p = whole(float(pupil_diameter) / d_in, "the pupil diameter in input pixels", WHO)
    if (n_in - p) % 2:
        raise ValueError(f"{WHO}: the pupil ({p} px) does not sit centred on the {n_in}-px grid (their "
                         "difference must be even)")
    try:
        dot = optics.phase_dot.phase
        focal_length = float(getattr(optics.prop, "focal_length", 1.0))
    except AttributeError:
        raise ValueError(f"{WHO}: this HCIpy's Zernike WFS keeps no phase_dot or prop") from None
    theta = float(np.max(np.asarray(dot)))
    side = float(dot.grid.delta[0] * dot.grid.dims[0]) / focal_length       # the dot's diameter, radians
    diameter = side * float(pupil_diameter) / float(wavelength)              # lambda/D at the wavefronts'
    pupil = binned_pupil(amp, 1, p, WHO)
    q = MIN_Q if q is None else float(q)
    n_fft = max(int(round(q * p)), n_in)
    n_fft += (n_fft - n_in) % 2
    model = FourierFilterModel(pupil, ZernikeDot(theta, diameter, rim="area"), n_fft=n_fft)
    start = (n_fft - n_in) // 2
    window = (slice(start, start + n_in), slice(start, start + n_in))
    bridge = Bridge(model, window, rotate=False, k=1, n_input=n_in, n_modes=n_modes, unwrap=unwrap)
    bridge.calibrate(_flat_frame(hcipy, optics, aperture, wavelength))
    return bridge


def _flat_frame(hcipy, optics, aperture, wavelength) -> np.ndarray:
    """The simulator's own frame of a flat wavefront."""
    flat = hcipy.Wavefront(hcipy.Field(np.asarray(aperture, dtype=np.complex128).ravel(), optics.input_grid),
                           wavelength)
    return np.asarray(optics.forward(flat).power)


__all__ = ["Bridge", "StoppedMask", "from_hcipy"]
