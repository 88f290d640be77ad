"""HCIpy's non-modulated pyramid read into this package's reconstruction model.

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

What it cannot map it refuses in one line: a modulated pyramid, a grid that is not regular and square, output
pixels that are not a whole number of input pixels, a pupil that spans a fractional number of them.
"""

from __future__ import annotations

import numpy as np

from pipeline.basis.zernike import ZernikeBasis
from pipeline.hcipy_import import hcipy as _import_hcipy
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import bin_image
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.measurement import Measurement
from pipeline.reconstruct.solvers import build_solver
from pipeline.reconstruct.solvers.certificate import model_floor


class StoppedMask:
    """A focal mask seen through a field stop: ``inner``'s transmission where ``|f| <= radius`` (lambda/D) and,
    with ``square``, also ``|fx|, |fy| <= square``; 0 elsewhere."""

    def __init__(self, inner, radius: float, square: float | None = None):
        if not radius > 0 or (square is not None and not square > 0):
            raise ValueError(f"radius: a field stop needs a radius > 0 lambda/D, got {radius}")
        self.inner, self.radius, self.square = inner, float(radius), square

    def field(self, n: int, q: float, offset=(0.0, 0.0), dtype=np.complex64) -> np.ndarray:
        f = np.fft.fftfreq(n, 1.0 / n) / q                      # lambda/D, FFT order, the stop on the axis
        fx, fy = np.meshgrid(f, f)
        stop = np.hypot(fx, fy) <= self.radius
        if self.square is not None:
            stop &= (np.abs(fx) <= self.square) & (np.abs(fy) <= self.square)
        return (self.inner.field(n, q, offset=offset, dtype=dtype) * stop).astype(dtype)

    def at_wavelength(self, ratio: float) -> "StoppedMask":
        # the stop is a physical aperture: at ratio x the wavelength it spans 1 / ratio as many lambda/D
        sq = None if self.square is None else self.square / ratio
        return StoppedMask(self.inner.at_wavelength(ratio), self.radius / ratio, sq)


class Bridge:
    """This package's model of another simulator's sensor: its frames in, phases and certificates out.

    Attributes
    ----------
    model : FourierFilterModel
        The reconstruction model (its pupil on the other simulator's detector pixels).
    gs : GerchbergSaxton
        GS over it (every solver runs on it).
    basis : ZernikeBasis
        The modal basis on the model's pupil (``ml``, ``certified``).
    support : ndarray of bool, shape (n_fft, n_fft)
        The model's detector pixels the other simulator's window measures.
    k : int
        Input pixels per model pixel (the other simulator's pupil grid is ``k`` times finer).
    """

    def __init__(self, model: FourierFilterModel, window: tuple, rotate: bool, k: int, n_input: int,
                 n_modes: int, unwrap: str):
        self.model, self.k, self.unwrap = model, int(k), unwrap
        self.gs = GerchbergSaxton(model)
        self.basis = ZernikeBasis(int(n_modes), model.n_pupil, pupil=model.pupil, dtype=np.float32)
        self._window, self._rotate, self._n_input = window, rotate, int(n_input)
        n = model.n_fft
        self.support = np.zeros((n, n), bool)
        self.support[window] = True
        self._solvers: dict = {}

    @property
    def frame_shape(self) -> tuple:
        """The other simulator's detector, (rows, cols)."""
        return tuple(s.stop - s.start for s in self._window)

    def detector(self, frames) -> np.ndarray:
        """The other simulator's frames (..., rows, cols) or flattened (..., rows * cols) (an HCIpy ``power``) on
        the model's detector grid: oriented as the model's, zero outside its window."""
        a = np.asarray(frames, dtype=np.float64)
        rows, cols = self.frame_shape
        if a.shape[-1] == rows * cols and (a.ndim == 1 or a.shape[-2:] != (rows, cols)):
            a = a.reshape(a.shape[:-1] + (rows, cols))
        if a.shape[-2:] != (rows, cols):
            raise ValueError(f"frames: expected frames of {rows} x {cols} px (the simulator's detector), "
                             f"got shape {a.shape}")
        if self._rotate:
            a = a[..., ::-1, ::-1]
        out = np.zeros(a.shape[:-2] + (self.model.n_fft,) * 2)
        out[(Ellipsis,) + self._window] = a
        return out

    def calibrate(self, reference) -> None:
        """Tie the simulator's intensity scale to the model's with its flat-wavefront frame ``reference`` (one
        scale for every frame: a simulator's flux does not vary), and set the model's floor from it: how far
        the model's flat image is from the simulator's, the certificate's unit."""
        ref = self.detector(reference)
        flat = self.model.image(np.zeros((self.model.n_pupil,) * 2))
        self.scale = float(flat[self.support].sum() / ref[self.support].sum())
        self.floor = model_floor(ref, flat, self.support)

    def measurement(self, frames) -> Measurement:
        """Noiseless frames in the simulator's units as a measurement on the model's scale (:meth:`calibrate`),
        on the window they hold."""
        return Measurement(self.detector(frames) * self.scale, "model", photons=np.inf, support=self.support,
                           floor=self.floor)

    def solver(self, name: str, **options):
        """The solver ``name`` (:data:`pipeline.reconstruct.solvers.SOLVERS`) over this bridge's GS."""
        key = (name, tuple(sorted(options.items())))
        if key not in self._solvers:
            self._solvers[key] = build_solver(name, self.gs, unwrap=self.unwrap, basis=self.basis, options=options)
        return self._solvers[key]

    def solve(self, frames, solver: str = "gs", budget: int = 200, **options):
        """Reconstruct ``frames``: the solver's :class:`~pipeline.reconstruct.solvers.Solution` at ``budget``
        iteration-equivalents (``phase``: (1, frames, P, P) rad on the model's pupil grid; ``certificate``)."""
        return self.solver(solver, **options).solve(self.measurement(np.atleast_1d(frames)), [int(budget)])

    def to_model_grid(self, phase_input: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """A phase on the other simulator's pupil grid (..., n, n) or flattened, as the model sees it: its
        ``weights``-weighted mean (the aperture's amplitude) over each model pixel."""
        n, k = self._n_input, self.k
        ph = np.asarray(phase_input, dtype=np.float64).reshape(np.shape(phase_input)[:-1] + (n, n)) \
            if np.shape(phase_input)[-1] == n * n else np.asarray(phase_input, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64).reshape(n, n)
        num, den = bin_image(ph * w, k), bin_image(np.broadcast_to(w, ph.shape[-2:]), k)
        crop = (num.shape[-1] - self.model.n_pupil) // 2
        sl = (Ellipsis, slice(crop, crop + self.model.n_pupil), slice(crop, crop + self.model.n_pupil))
        return np.where(den[sl[1:]] > 0, num[sl] / np.maximum(den[sl[1:]], 1e-300), 0.0)


#: The model's least focal sampling, pixels per lambda/D. HCIpy's frames at its default q = 3 (64-px pupil, 0.5 rad
#: screens): interior eps 0.10-0.12 with a model at q = 4, 0.06-0.07 at q = 8.
MIN_Q = 8.0


def _square_regular(grid, what: str) -> tuple[int, float]:
    if not grid.is_regular or len(grid.dims) != 2 or grid.dims[0] != grid.dims[1] or \
            not np.isclose(grid.delta[0], grid.delta[1]):
        raise ValueError(f"interop.from_hcipy: the {what} grid must be regular and square")
    if not np.isclose(grid.x.min() + grid.x.max(), 0, atol=1e-9 * grid.delta[0]) or \
            not np.isclose(grid.y.min() + grid.y.max(), 0, atol=1e-9 * grid.delta[0]):
        raise ValueError(f"interop.from_hcipy: the {what} grid must be centred on the optical axis")
    return int(grid.dims[0]), float(grid.delta[0])


def _whole(x: float, what: str) -> int:
    n = int(round(x))
    if n < 1 or not np.isclose(x, n, rtol=1e-6):
        raise ValueError(f"interop.from_hcipy: {what} must be a whole number, got {x:.6g}")
    return n


def from_hcipy(optics, aperture, n_modes: int = 100, q: float | None = None, unwrap: str = "wls") -> Bridge:
    """The :class:`Bridge` of an HCIpy ``PyramidWavefrontSensorOptics`` (non-modulated).

    Parameters
    ----------
    optics : hcipy.PyramidWavefrontSensorOptics
        The sensor, as the user built it (its input and output grids, separation, wavelength and field stop
        are read from it).
    aperture : hcipy.Field or ndarray
        The pupil's amplitude on ``optics.input_grid``.
    n_modes : int
        Zernike modes of the model's basis (Noll 2 ...).
    q : float, optional
        The model's focal sampling, pixels per lambda/D; default HCIpy's own (the two then discretise the
        pyramid's edges alike) but at least :data:`MIN_Q` (a coarser HCIpy grid is further from the continuous
        sensor than a model at 8 is from it), raised where the model's detector would not hold the window.
    unwrap : str
        The solvers' unwrapping (:func:`pipeline.reconstruct.unwrap.unwrap_phase`).
    """
    hcipy = _import_hcipy()
    if isinstance(optics, hcipy.ModulatedPyramidWavefrontSensorOptics):
        raise ValueError("interop.from_hcipy: a modulated pyramid is not mapped (the non-modulated PWFS only)")
    if not isinstance(optics, hcipy.PyramidWavefrontSensorOptics):
        raise ValueError(f"interop.from_hcipy: cannot map a {type(optics).__name__} (a PyramidWavefrontSensorOptics "
                         "only)")
    n_in, d_in = _square_regular(optics.input_grid, "input")
    n_out, d_out = _square_regular(optics.output_grid, "output")
    try:
        wavelength, separation = float(optics._wavelength_0), float(optics._separation)
    except AttributeError:
        raise ValueError("interop.from_hcipy: this HCIpy's pyramid keeps no wavelength_0 or separation") from None
    focal_side = float(optics.focal_grid.delta[0] * optics.focal_grid.dims[0])
    diameter = 2 * wavelength * float(optics.num_airy) / focal_side     # its spatial_resolution = wavelength / D
    k = _whole(d_out / d_in, "the output pixel in input pixels")
    p = _whole(diameter / d_out, "the pupil diameter in output pixels")
    if n_in % k:
        raise ValueError(f"interop.from_hcipy: the input grid ({n_in} px) is not a whole number of output pixels")
    amp = np.abs(np.asarray(aperture, dtype=np.complex128)).reshape(n_in, n_in)
    binned = bin_image(amp, k) / k**2
    crop = (binned.shape[0] - p) // 2
    if crop < 0 or np.any(binned[:crop]) or np.any(binned[crop + p:]) or np.any(binned[:, :crop]) or \
            np.any(binned[:, crop + p:]):
        raise ValueError("interop.from_hcipy: the aperture reaches beyond its pupil diameter")
    pupil = binned[crop:crop + p, crop:crop + p]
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
    flat = hcipy.Wavefront(hcipy.Field(np.asarray(aperture, dtype=np.complex128).ravel(), optics.input_grid),
                           wavelength)
    bridge.calibrate(np.asarray(optics.forward(flat).power))     # the simulator's own flat frame
    return bridge


__all__ = ["Bridge", "StoppedMask", "from_hcipy"]
