"""The interface every solver has, and the parts of it they share (the GS hand-off, unwrapping, frames).

A solver takes detector images, the sensor model (through a
:class:`~pipeline.reconstruct.gs.GerchbergSaxton` on it, which carries the
model, the pupil amplitude, the FFT plan and the elementwise kernels) and
budgets in iteration-equivalents, and returns the pupil phase at each budget
with the cost it spent (:class:`~pipeline.reconstruct.solvers.base.Solution`).
"""

from __future__ import annotations

import numpy as np

from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.solvers.base import Solution, check_budgets
from pipeline.reconstruct.unwrap import unwrap_phase
from pipeline.optics.sensor import check_square


class Solver:
    """Base of the solvers: construction checks and the frame loop.

    Parameters
    ----------
    gs : GerchbergSaxton
        GS on the reconstruction model (its pupil amplitude and FFT plan are the solver's).
    unwrap : {"wls", "wls_fast", "skimage", "none"}
        How a wrapped-phase variable is unwrapped (:func:`pipeline.reconstruct.unwrap.unwrap_phase`).
    basis : pipeline.basis.zernike.ZernikeBasis, optional
        Modes on the model's pupil grid (the modal solvers need them).

    Attributes
    ----------
    name : str
        The registry name.
    variable : str
        What the solver optimises.
    unwraps : bool
        Whether its phase goes through unwrapping.
    """

    name = ""
    variable = ""
    unwraps = True
    #: Options and their defaults (``SOLVERS[name](gs, ..., **options)``); subclasses extend it.
    defaults: dict = {}

    def __init__(self, gs: GerchbergSaxton, unwrap: str = "wls", basis=None, **options):
        if not isinstance(gs, GerchbergSaxton):
            raise ValueError(f"gs: expected a GerchbergSaxton on the model, got {type(gs).__name__}")
        unknown = sorted(set(options) - set(self.defaults))
        if unknown:
            raise ValueError(f"solver.{self.name}.{unknown[0]}: unknown option; "
                             f"{self.name} takes {sorted(self.defaults) or 'none'}")
        self.gs = gs
        self.model = gs.model
        self.unwrap_method = unwrap
        self.basis = basis
        self.options = {**self.defaults, **options}
        self._check_options()

    def _check_options(self) -> None:
        """Refuse impossible option values, naming ``solver.<name>.<option>``."""

    def _refuse(self, option: str, why: str):
        raise ValueError(f"solver.{self.name}.{option}: {why}, got {self.options[option]!r}")

    def solve(self, images: np.ndarray, budgets, detector_support=None, start=None, photons=None) -> Solution:
        """Pupil phases of ``images`` at each budget.

        Parameters
        ----------
        images : ndarray, shape (..., N, N)
            Detector intensities on the model's grid (any linear unit; photo-electrons for ``ml``).
        budgets : int or sequence of int
            Iteration-equivalents (4 FFTs of the model's length = 1), >= 1.
        detector_support : ndarray of bool, shape (N, N), optional
            Measured pixels (see :meth:`GerchbergSaxton.reconstruct`).
        start : ndarray, shape (..., N, N) or (N, N), optional
            GS's first detector phase (a warm start); the solvers that hand off from GS pass it on.
        photons : float or ndarray, optional
            Photons per frame, for the solvers whose cost is a likelihood (ignored by the others);
            default the frame's sum (images in photo-electrons).

        Returns
        -------
        Solution
            ``phase`` (n_budgets, ..., P, P) float32 [rad] and ``cost`` (n_budgets, ...) [iteration-equivalents].
        """
        b = check_budgets(budgets)
        n = self.model.n_fft
        images = check_square(np.asarray(images), n, "images")
        lead = images.shape[:-2]
        frames = images.reshape((-1, n, n))
        starts = None if start is None else np.broadcast_to(check_square(start, n, "start"), images.shape
                                                             ).reshape((-1, n, n))
        flux = None if photons is None else np.broadcast_to(np.asarray(photons, float), lead).reshape(-1)
        if flux is not None and not np.all(flux > 0):
            raise ValueError("photons: must be > 0 (photons per frame)")
        phase, cost = self._solve(frames, b, detector_support, starts, flux)
        p = self.model.n_pupil
        return Solution(phase=np.asarray(phase, np.float32).reshape((len(b),) + lead + (p, p)),
                        cost=np.asarray(cost, np.float64).reshape((len(b),) + lead), budgets=tuple(b))

    def _solve(self, frames, budgets, support, starts, flux):
        """(phase (n_budgets, B, P, P), cost (n_budgets, B)) of frames (B, N, N)."""
        raise NotImplementedError

    # -- shared steps -------------------------------------------------------------------------------
    def gs_phases(self, frames, iterations, support, starts) -> np.ndarray:
        """GS's wrapped phases (len(iterations), B, P, P) at the given iteration counts (one run)."""
        return self.gs.reconstruct(frames, record_at=list(iterations), detector_support=support, start=starts)

    def unwrap(self, wrapped: np.ndarray) -> np.ndarray:
        """Unwrapped phases over the model's pupil (float32)."""
        return unwrap_phase(wrapped, self.model.pupil, self.unwrap_method).astype(np.float32)


__all__ = ["Solver"]
