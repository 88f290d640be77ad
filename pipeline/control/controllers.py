"""Controllers: what turns a sensor frame into DM commands.

A controller's ``measure(image)`` returns the commands that would *produce*
the measured residual (the integrator of :mod:`pipeline.control.loop`
subtracts a gain times them) and the GS iterations (or a solver's
iteration-equivalents) it spent; ``frame(image, n, ...)`` is the same
reconstruction without the controller's state (warm starts, schedule), and
with a ``clock`` it says what each part of it cost: what
:func:`pipeline.control.timing.time_frame` times.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.control.projection import CommandProjector
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.reconstruct.measurement import UNITS, Measurement
from pipeline.reconstruct.solvers import Solver
from pipeline.reconstruct.unwrap import unwrap_phase

#: The parts of a frame a ``clock`` receives, seconds: the reconstruction (GS's iterations, a solver's solve
#: with its unwrapping, or the linear command matrix), the unwrapping of GS's phase, the projection on the DM.
PARTS = ("reconstruction", "unwrap", "projection")


def _tick(clock, part, t0):
    """Add the seconds since ``t0`` to ``clock[part]`` (no clock: nothing); the time now."""
    t = time.perf_counter()
    if clock is not None:
        clock[part] = clock.get(part, 0.0) + t - t0
    return t


class LinearController:
    """Linear control: the command matrix (pseudo-inverse of a push-pull actuator interaction matrix)."""

    kind = "linear"

    def __init__(self, reconstructor: LinearReconstructor):
        self.reconstructor = reconstructor

    def reset(self) -> None:
        pass

    def frame(self, image: np.ndarray, n: int = 0, clock: dict | None = None) -> np.ndarray:
        """Commands of one detector frame (``n`` is ignored: no iteration)."""
        t0 = time.perf_counter()
        commands = self.reconstructor.reconstruct(image)
        _tick(clock, "reconstruction", t0)
        return commands

    def measure(self, image: np.ndarray, focal_amplitude=None) -> tuple[np.ndarray, int]:
        """(commands, GS iterations spent = 0) for one detector frame."""
        return self.frame(image), 0


@dataclass
class GSController:
    """GS (or f-GS) reconstruction of the residual phase, unwrapped, projected on the DM.

    Attributes
    ----------
    gs : GerchbergSaxton
    projector : CommandProjector
    unwrap : str
        Unwrapping method (:func:`pipeline.reconstruct.unwrap.unwrap_phase`); ``"wls_fast"`` is ``"wls"``'s
        minimiser at a fraction of its cost on a closed-loop residual.
    schedule : sequence of int
        GS iterations at the k-th measurement since :meth:`reset` (the last
        entry repeats): ``(25,)`` is the paper's loop, ``(25, 10)`` spends 25 on
        the bootstrap step and 10 after.
    warm : {False, "detector", "predicted"}
        Warm start of each reconstruction after the first: ``"detector"``
        starts from the detector phase the previous one ended with;
        ``"predicted"`` from the model's detector phase of the residual the
        loop expects now (the previous estimate plus the correction applied
        since, on the registered DM), which does not carry the previous
        residual over into the new estimate. ``False``: a flat wavefront's.
    focal_support : ndarray of bool, optional
        f-GS: where the focal camera measures, on the model's focal grid.
    """

    gs: GerchbergSaxton
    projector: CommandProjector
    unwrap: str = "wls"
    schedule: tuple = (25,)
    warm: bool | str = False
    focal_support: np.ndarray | None = None
    kind: str = "gs"
    _start: np.ndarray | None = field(default=None, repr=False)
    _estimate: np.ndarray | None = field(default=None, repr=False)
    _k: int = field(default=0, repr=False)

    def __post_init__(self):
        self.schedule = tuple(int(v) for v in self.schedule)
        if not self.schedule or min(self.schedule) < 1:
            raise ValueError(f"schedule: needs iteration counts >= 1, got {self.schedule}")
        if self.warm not in (False, "detector", "predicted"):
            raise ValueError(f"warm: must be False, 'detector' or 'predicted', got {self.warm!r}")

    def reset(self) -> None:
        self._start, self._estimate, self._k = None, None, 0

    def applied(self, commands: np.ndarray) -> None:
        """The loop applied ``commands`` (a change of DM commands) after the last measurement."""
        if self.warm == "predicted" and self._estimate is not None:
            expected = self._estimate + self.projector.dm.phase(commands) * self.gs.model.pupil
            f = self.gs.model.detector_field(expected)
            self._start = np.angle(f).astype(self.gs.model.real_dtype)

    def frame(self, image: np.ndarray, n: int, start: np.ndarray | None = None,
              focal_amplitude: np.ndarray | None = None, clock: dict | None = None, return_start: bool = False):
        """(commands, unwrapped pupil phase [rad], detector phase GS ended with, or None without
        ``return_start``) of one frame at ``n`` iterations from ``start`` (None: a flat wavefront's); no state."""
        kw = {}
        if focal_amplitude is not None:
            kw = dict(focal_amplitude=focal_amplitude, focal_support=self.focal_support)
        t0 = time.perf_counter()
        out = self.gs.reconstruct(image, n_iter=int(n), start=start, return_start=return_start, **kw)
        wrapped, end = out if return_start else (out, None)
        t0 = _tick(clock, "reconstruction", t0)
        phase = unwrap_phase(wrapped, self.gs.model.pupil, self.unwrap)
        t0 = _tick(clock, "unwrap", t0)
        commands = self.projector(phase)
        _tick(clock, "projection", t0)
        return commands, phase, end

    def measure(self, image: np.ndarray, focal_amplitude: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """(commands, GS iterations spent) for one detector frame (and, for f-GS, sqrt of the PSF)."""
        n_iter = self.schedule[min(self._k, len(self.schedule) - 1)]
        commands, phase, start = self.frame(image, n_iter, self._start if self.warm else None, focal_amplitude,
                                            return_start=self.warm == "detector")
        self._k += 1
        if self.warm == "detector":
            self._start = start
        elif self.warm == "predicted":
            self._estimate = phase
        return commands, n_iter


@dataclass
class SolverController:
    """A phase-retrieval solver's reconstruction of the residual phase, projected on the DM.

    The solvers beyond GS (:data:`pipeline.reconstruct.solvers.SOLVERS`: ``gs_qn``, ``raar``, ``ml``) as
    controllers: each frame is reconstructed within a budget of iteration-equivalents (4 FFTs of the
    model's length = one GS iteration), so a loop of ``raar`` at 5 per frame costs what GS at 5 iterations
    per frame does. The solver's phase is continuous already (unwrapped where its variable is wrapped).

    Attributes
    ----------
    solver : pipeline.reconstruct.solvers.Solver
        Built over the system's GS (its model, pupil amplitude, FFT plan, unwrapping).
    projector : CommandProjector
    schedule : sequence of int
        Budget, in iteration-equivalents, at the k-th measurement since :meth:`reset` (the last entry
        repeats), as :attr:`GSController.schedule`.
    warm : {False, "predicted"}
        ``"predicted"``: each reconstruction after the first starts from the model's detector phase of the
        residual the loop expects now (the previous estimate plus the correction applied since), GS's
        ``predicted`` start; the solvers that hand off from GS pass it on. A solver's last detector phase
        is not kept, so GS's ``"detector"`` start has no counterpart here.
    unit : {"relative", "photoelectrons", "model"}
        The loop frames' unit (:class:`~pipeline.reconstruct.measurement.Measurement`).
    photons : float, optional
        Photo-electrons per frame (``ml``'s likelihood, ``raar``'s modulus band); ``numpy.inf``: noise-free
        frames (the default); ``None``: each frame's sum (frames in photo-electrons).
    read_noise : float
        e- rms per pixel.

    The loop spends every equivalent of a frame's budget on the solve: no certificate is computed.
    """

    solver: Solver
    projector: CommandProjector
    schedule: tuple = (25,)
    warm: bool | str = False
    unit: str = "relative"
    photons: float | None = np.inf
    read_noise: float = 0.0
    _start: np.ndarray | None = field(default=None, repr=False)
    _estimate: np.ndarray | None = field(default=None, repr=False)
    _k: int = field(default=0, repr=False)

    def __post_init__(self):
        if not isinstance(self.solver, Solver):
            raise ValueError(f"solver: expected a pipeline.reconstruct.solvers.Solver, got "
                             f"{type(self.solver).__name__}")
        self.schedule = tuple(int(v) for v in self.schedule)
        if not self.schedule or min(self.schedule) < 1:
            raise ValueError(f"schedule: needs budgets >= 1 iteration-equivalent, got {self.schedule}")
        if self.warm not in (False, "predicted"):
            raise ValueError(f"warm: a {self.solver.name} controller takes False or 'predicted', got {self.warm!r}")
        if self.unit not in UNITS:
            raise ValueError(f"unit: unknown frame unit {self.unit!r}; choose from {UNITS}")
        if self.photons is not None and not self.photons > 0:
            raise ValueError(f"photons: must be > 0 (or None: each frame's sum), got {self.photons!r}")

    @property
    def kind(self) -> str:
        return self.solver.name

    def reset(self) -> None:
        self._start, self._estimate, self._k = None, None, 0

    def applied(self, commands: np.ndarray) -> None:
        """The loop applied ``commands`` (a change of DM commands) after the last measurement."""
        if self.warm == "predicted" and self._estimate is not None:
            model = self.solver.model
            expected = self._estimate + self.projector.dm.phase(commands) * model.pupil
            self._start = np.angle(model.detector_field(expected)).astype(model.real_dtype)

    def reconstruct(self, image: np.ndarray, budget: int, start: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """(pupil phase (P, P) float32 [rad], iteration-equivalents spent, rounded up) of one frame; no state."""
        meas = Measurement(image, self.unit, photons=self.photons, read_noise=self.read_noise)
        sol = self.solver.solve(meas, int(budget), start=start, certify=False)
        return sol.phase[0], int(math.ceil(float(sol.cost[0])))

    def frame(self, image: np.ndarray, n: int, start: np.ndarray | None = None, clock: dict | None = None):
        """(commands, pupil phase [rad], iteration-equivalents spent) of one frame within ``n``; no state."""
        t0 = time.perf_counter()
        phase, spent = self.reconstruct(image, n, start)
        t0 = _tick(clock, "reconstruction", t0)
        commands = self.projector(phase)
        _tick(clock, "projection", t0)
        return commands, phase, spent

    def measure(self, image: np.ndarray, focal_amplitude: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """(commands, iteration-equivalents spent) for one detector frame."""
        if focal_amplitude is not None:
            raise ValueError(f"focal_amplitude: the {self.kind} controller has no focal-plane constraint (f-GS is "
                             "GSController's)")
        budget = self.schedule[min(self._k, len(self.schedule) - 1)]
        commands, phase, spent = self.frame(image, budget, self._start if self.warm else None)
        self._k += 1
        if self.warm == "predicted":
            self._estimate = phase.astype(np.float64)
        return commands, spent


__all__ = ["PARTS", "LinearController", "GSController", "SolverController"]
