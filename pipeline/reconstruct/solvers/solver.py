"""The interface every solver has, and the parts of it they share (the GS hand-off, unwrapping, frames).

A solver takes a :class:`~pipeline.reconstruct.measurement.Measurement` (detector frames with their unit,
flux and noise), the sensor model (through a
:class:`~pipeline.reconstruct.gs.GerchbergSaxton` on it, which carries the
model, the pupil amplitude, the FFT plan and the elementwise kernels) and
budgets in iteration-equivalents, and returns the pupil phase at each budget
with the cost it spent and a certificate of each frame
(:class:`~pipeline.reconstruct.solvers.costs.Solution`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.measurement import Measurement, as_measurement
from pipeline.reconstruct.fill import fill_unlit
from pipeline.reconstruct.solvers.certificate import certify_gs
from pipeline.reconstruct.solvers.costs import CERTIFICATE_COST, Solution, check_budgets
from pipeline.reconstruct.unwrap import unwrap_phase
from pipeline.optics.sensor import check_square


def tick(clock: dict | None, part: str, t0: float) -> float:
    """Add the seconds since ``t0`` (``time.perf_counter``) to ``clock[part]`` (no clock: nothing); the time now."""
    t = time.perf_counter()
    if clock is not None:
        clock[part] = clock.get(part, 0.0) + t - t0
    return t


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
    warm_starts : tuple
        The warm starts a loop's :meth:`frame` takes (:class:`pipeline.control.controllers.SolverController`):
        ``False`` (none), ``"predicted"`` (a detector phase given as ``start``), and, for a solver whose frame
        can return the detector phase it ended with, ``"detector"``.
    focal_plane : bool
        Whether :meth:`frame` takes a focal camera's amplitude (f-GS).
    """

    name = ""
    variable = ""
    unwraps = True
    warm_starts: tuple = (False, "predicted")
    focal_plane = False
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

    def solve(self, measurement: Measurement, budgets, start=None, certify: bool = True) -> Solution:
        """Pupil phases of a measurement's frames at each budget.

        Parameters
        ----------
        measurement : Measurement
            The frames (..., N, N) on the model's grid with their unit, flux, detector support, read noise
            and the model's floor (:mod:`pipeline.reconstruct.measurement`).
        budgets : int or sequence of int
            Iteration-equivalents (4 FFTs of the model's length = 1), >= 1.
        start : ndarray, shape (..., N, N) or (N, N), optional
            GS's first detector phase (a warm start); the solvers that hand off from GS pass it on.
        certify : bool
            Propagate each returned phase once more for its certificate (half an equivalent, counted in
            the cost): :mod:`pipeline.reconstruct.solvers.certificate`.

        Returns
        -------
        Solution
            ``phase`` (n_budgets, ..., P, P) float32 [rad], ``cost`` (n_budgets, ...) [iteration-equivalents]
            and, with ``certify``, the ``certificate`` of each. On pupil pixels no light crosses (vanes, gaps,
            an obstruction) the phase is the harmonic fill of the lit ones
            (:func:`~pipeline.reconstruct.fill.fill_unlit`), 0 outside the pupil's footprint.
        """
        b = check_budgets(budgets)
        n = self.model.n_fft
        meas = as_measurement(measurement)
        check_square(meas.frames, n, "measurement.frames")
        lead = meas.lead
        flat = meas.flat()
        starts = None if start is None else np.broadcast_to(check_square(start, n, "start"), meas.frames.shape
                                                             ).reshape((-1, n, n))
        phase, cost = self._solve(flat, b, starts)
        phase = fill_unlit(np.asarray(phase, np.float32), self.gs.inside)
        cost = np.asarray(cost, np.float64)
        cert = None
        if certify:
            cert = certify_gs(self.gs, phase.reshape((len(b),) + lead + phase.shape[-2:]), meas)
            cost = cost + CERTIFICATE_COST
        p = self.model.n_pupil
        return Solution(phase=phase.reshape((len(b),) + lead + (p, p)), cost=cost.reshape((len(b),) + lead),
                        budgets=tuple(b), certificate=cert)

    def frame(self, image: np.ndarray, budget: int, unit: str = "relative", photons=np.inf, read_noise: float = 0.0,
              start=None, clock: dict | None = None, return_start: bool = False, focal_amplitude=None,
              focal_support=None):
        """One closed-loop frame: the whole budget on the solve, no certificate.

        Parameters
        ----------
        image : ndarray (N, N)
            The frame on the model's grid.
        budget : int
            Iteration-equivalents.
        unit, photons, read_noise
            What the frame is (:class:`~pipeline.reconstruct.measurement.Measurement`'s).
        start : ndarray (N, N), optional
            The first detector phase (a warm start).
        clock : dict, optional
            Receives the seconds of each part (``"reconstruction"``; GS also ``"unwrap"``).
        return_start, focal_amplitude, focal_support
            The detector warm start's and f-GS's options, where the solver has them (:attr:`warm_starts`,
            :attr:`focal_plane`).

        Returns
        -------
        tuple
            (pupil phase (P, P) [rad], iteration-equivalents spent rounded up, the detector phase the solve
            ended with or None).
        """
        if focal_amplitude is not None:
            raise ValueError(f"focal_amplitude: the {self.name} solver has no focal-plane constraint (f-GS is "
                             "GS's)")
        if return_start:
            raise ValueError(f"return_start: the {self.name} solver does not keep its last detector phase")
        t0 = time.perf_counter()
        meas = Measurement(image, unit, photons=photons, read_noise=read_noise)
        sol = self.solve(meas, int(budget), start=start, certify=False)
        tick(clock, "reconstruction", t0)
        return sol.phase[0], int(math.ceil(float(sol.cost[0]))), None

    def _solve(self, meas: Measurement, budgets, starts):
        """(phase (n_budgets, B, P, P), cost (n_budgets, B)) of a flat measurement (B frames), the cost
        without the certificate's."""
        raise NotImplementedError

    # -- shared steps -------------------------------------------------------------------------------
    def gs_phases(self, frames, iterations, support, starts) -> np.ndarray:
        """GS's wrapped phases (len(iterations), B, P, P) at the given iteration counts (one run)."""
        return self.gs.reconstruct(frames, record_at=list(iterations), detector_support=support, start=starts)

    def unwrap(self, wrapped: np.ndarray) -> np.ndarray:
        """Unwrapped phases over the model's pupil (float32)."""
        return unwrap_phase(wrapped, self.model.pupil, self.unwrap_method).astype(np.float32)


__all__ = ["Solver"]
