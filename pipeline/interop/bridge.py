"""What every bridge shares: :class:`Bridge` (another simulator's frames in, phases and certificates out),
:class:`StoppedMask` (a focal mask behind a field stop) and the checks a geometry's numbers must pass."""

from __future__ import annotations

import dataclasses

import numpy as np

from pipeline.basis.zernike import ZernikeBasis
from pipeline.optics.pupil import bin_image
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.fill import footprint
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.measurement import Measurement
from pipeline.reconstruct.solvers import build_solver
from pipeline.reconstruct.solvers.certificate import model_floor

#: The model's least focal sampling where the other simulator approximates a continuous focal plane (HCIpy),
#: pixels per lambda/D. HCIpy's frames at its default q = 3 (64-px pupil, 0.5 rad screens): interior eps
#: 0.10-0.12 with a model at q = 4, 0.06-0.07 at q = 8.
MIN_Q = 8.0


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

    Parameters
    ----------
    model : FourierFilterModel
        The reconstruction model (its pupil on the other simulator's detector pixels).
    window : (slice, slice)
        The model's detector pixels the other simulator's detector holds.
    rotate : bool
        The other simulator's detector is the model's turned by 180 degrees.
    k : int
        Input pixels per model pixel (the other simulator's pupil grid is ``k`` times finer).
    n_input : int
        Pixels across the other simulator's pupil grid.
    n_modes : int
        Zernike modes of :attr:`basis`.
    unwrap : str
        The solvers' unwrapping (:func:`pipeline.reconstruct.unwrap.unwrap_phase`).
    phase_offset : ndarray, shape (P, P), optional
        The model-grid phase [rad] that stands for a flat wavefront (a simulator that samples its focal plane
        half a pixel off the axis is the model with that half-pixel tilt): the flat frame is calibrated there,
        the solvers start from it and it is subtracted from their phases.

    Attributes
    ----------
    gs : GerchbergSaxton
        GS over the model (every solver runs on it).
    basis : ZernikeBasis
        The modal basis on the model's pupil (``ml``, ``certified``).
    support : ndarray of bool, shape (n_fft, n_fft)
        The model's detector pixels the other simulator's window measures.
    """

    def __init__(self, model: FourierFilterModel, window: tuple, rotate: bool, k: int, n_input: int,
                 n_modes: int, unwrap: str, phase_offset: np.ndarray | None = None):
        self.model, self.k, self.unwrap = model, int(k), unwrap
        self.gs = GerchbergSaxton(model)
        self.basis = ZernikeBasis(int(n_modes), model.n_pupil, pupil=model.pupil, dtype=np.float32)
        self._window, self._rotate, self._n_input = window, rotate, int(n_input)
        n = model.n_fft
        self.support = np.zeros((n, n), bool)
        self.support[window] = True
        self.phase_offset = None if phase_offset is None else np.asarray(phase_offset, np.float64)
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

    def _flat_phase(self) -> np.ndarray:
        p = self.model.n_pupil
        return np.zeros((p, p)) if self.phase_offset is None else self.phase_offset

    def calibrate(self, reference) -> None:
        """Tie the simulator's intensity scale to the model's with its flat-wavefront frame ``reference`` (one
        scale for every frame: a simulator's flux does not vary), and set the model's floor from it: how far
        the model's flat image is from the simulator's, the certificate's unit."""
        ref = self.detector(reference)
        flat = self.model.image(self._flat_phase())
        self.scale = float(flat[self.support].sum() / ref[self.support].sum())
        self.floor = model_floor(ref, flat, self.support)

    def measurement(self, frames) -> Measurement:
        """Noiseless frames in the simulator's units as a measurement on the model's scale (:meth:`calibrate`),
        on the window they hold."""
        return Measurement(self.detector(frames) * self.scale, "model", photons=np.inf, support=self.support,
                           floor=self.floor)

    def solver(self, name: str, **options):
        """The solver ``name`` (:data:`pipeline.reconstruct.solvers.SOLVERS`) over this bridge's GS (its phases
        in the model's own frame: :meth:`solve` removes :attr:`phase_offset`)."""
        key = (name, tuple(sorted(options.items())))
        if key not in self._solvers:
            self._solvers[key] = build_solver(name, self.gs, unwrap=self.unwrap, basis=self.basis, options=options)
        return self._solvers[key]

    def solve(self, frames, solver: str = "gs", budget: int = 200, **options):
        """Reconstruct ``frames``: the solver's :class:`~pipeline.reconstruct.solvers.Solution` at ``budget``
        iteration-equivalents (``phase``: (1, frames, P, P) rad on the model's pupil grid; ``certificate``)."""
        meas = self.measurement(np.atleast_1d(frames))
        if self.phase_offset is None:
            return self.solver(solver, **options).solve(meas, [int(budget)])
        start = np.angle(self.model.detector_field(self.phase_offset))
        sol = self.solver(solver, **options).solve(meas, [int(budget)], start=start)
        shift = (self.phase_offset * footprint(self.model.pupil)).astype(np.float32)
        return dataclasses.replace(sol, phase=sol.phase - shift)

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


def whole(x: float, what: str, who: str) -> int:
    """``x`` as a positive whole number, or a ``ValueError`` from ``who`` naming ``what``."""
    n = int(round(x))
    if n < 1 or not np.isclose(x, n, rtol=1e-6):
        raise ValueError(f"{who}: {what} must be a whole number, got {x:.6g}")
    return n


def binned_pupil(amplitude: np.ndarray, k: int, p: int, who: str) -> np.ndarray:
    """The aperture's amplitude (n, n) averaged over ``k x k`` blocks and cropped to the centred ``p x p`` pupil
    box; a ``ValueError`` from ``who`` where light falls outside that box."""
    binned = bin_image(np.asarray(amplitude, np.float64), k) / k**2
    crop = (binned.shape[0] - p) // 2
    if crop < 0 or np.any(binned[:crop]) or np.any(binned[crop + p:]) or np.any(binned[:, :crop]) or \
            np.any(binned[:, crop + p:]):
        raise ValueError(f"{who}: the aperture reaches beyond its pupil diameter")
    return binned[crop:crop + p, crop:crop + p]


__all__ = ["Bridge", "MIN_Q", "StoppedMask", "binned_pupil", "whole"]
