"""Controllers: what turns a sensor frame into DM commands.

A controller's ``measure(image)`` returns the commands that would *produce*
the measured residual (the integrator of :mod:`pipeline.control.loop`
subtracts a gain times them) and the GS iterations (or a solver's
iteration-equivalents) it spent; ``frame(image, n, ...)`` is the same
reconstruction without the controller's state (warm starts, schedule),
returned as a :class:`Frame`, and with a ``clock`` it says what each part of
it cost: what :func:`pipeline.control.timing.time_frame` times. Two kinds:
the linear command matrix, and a phase-retrieval solver (GS, f-GS, or any
of :data:`pipeline.reconstruct.solvers.SOLVERS`) projected on the DM.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from pipeline.control.projection import CommandProjector
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.reconstruct.measurement import UNITS
from pipeline.reconstruct.solvers import Solver
from pipeline.reconstruct.solvers.solver import tick

#: The parts of a frame a ``clock`` receives, seconds: the reconstruction (GS's iterations, a solver's solve
#: with its unwrapping, or the linear command matrix), the unwrapping of GS's phase, the projection on the DM.
PARTS = ("reconstruction", "unwrap", "projection")


class Frame(NamedTuple):
    """One frame's reconstruction, as every controller's ``frame`` returns it."""

    commands: np.ndarray                  # (n_commands,) the commands producing the measured residual
    phase: np.ndarray | None              # (P, P) the pupil phase [rad] projected (None: the linear controller)
    spent: int                            # GS iterations, or a solver's iteration-equivalents, rounded up
    detector_phase: np.ndarray | None     # the detector phase the solve ended with (asked for), else None


class LinearController:
    """Linear control: the command matrix (pseudo-inverse of a push-pull actuator interaction matrix)."""

    kind = "linear"

    def __init__(self, reconstructor: LinearReconstructor):
        self.reconstructor = reconstructor

    def reset(self) -> None:
        pass

    def frame(self, image: np.ndarray, n: int = 0, clock: dict | None = None) -> Frame:
        """One detector frame's commands (``n`` is ignored: no iteration)."""
        t0 = time.perf_counter()
        commands = self.reconstructor.reconstruct(image)
        tick(clock, "reconstruction", t0)
        return Frame(commands, None, 0, None)

    def measure(self, image: np.ndarray, focal_amplitude=None) -> tuple[np.ndarray, int]:
        """(commands, GS iterations spent = 0) for one detector frame."""
        return self.frame(image).commands, 0


@dataclass
class SolverController:
    """A phase-retrieval solver's reconstruction of the residual phase, projected on the DM.

    GS (the paper's loop; f-GS with ``focal_support``) and the solvers beyond it
    (:data:`pipeline.reconstruct.solvers.SOLVERS`: ``gs_qn``, ``raar``, ``ml``) alike: each frame is
    reconstructed within its schedule's budget (GS iterations; a solver's iteration-equivalents, 4 FFTs of the
    model's length = one GS iteration, so a loop of ``raar`` at 5 per frame costs what GS at 5 iterations per
    frame does), by the solver's :meth:`~pipeline.reconstruct.solvers.Solver.frame`: the whole budget on the
    solve, no certificate. The phase is continuous (unwrapped where the solver's variable is wrapped).

    Attributes
    ----------
    solver : pipeline.reconstruct.solvers.Solver
        Built over the system's GS (its model, pupil amplitude, FFT plan) with the loop's unwrapping.
    projector : CommandProjector
    schedule : sequence of int
        The budget at the k-th measurement since :meth:`reset` (the last entry repeats): ``(25,)`` is the
        paper's loop, ``(25, 10)`` spends 25 on the bootstrap step and 10 after.
    warm : {False, "detector", "predicted"}
        Warm start of each reconstruction after the first: ``"predicted"`` starts from the model's detector
        phase of the residual the loop expects now (the previous estimate plus the correction applied since,
        on the registered DM), which does not carry the previous residual over into the new estimate;
        ``"detector"`` (GS alone: the solver's :attr:`~pipeline.reconstruct.solvers.Solver.warm_starts`) from
        the detector phase the previous one ended with. ``False``: a flat wavefront's.
    focal_support : ndarray of bool, optional
        f-GS: where the focal camera measures, on the model's focal grid (a solver with a focal plane only).
    unit : {"relative", "photoelectrons", "model"}
        The loop frames' unit (:class:`~pipeline.reconstruct.measurement.Measurement`).
    photons : float, optional
        Photo-electrons per frame (``ml``'s likelihood, ``raar``'s modulus band); ``numpy.inf``: noise-free
        frames (the default); ``None``: each frame's sum (frames in photo-electrons).
    read_noise : float
        e- rms per pixel.
    kind : str, optional
        The controller's name in a study (default: the solver's, ``"fgs"`` for GS with a focal support).
    """

    solver: Solver
    projector: CommandProjector
    schedule: tuple = (25,)
    warm: bool | str = False
    focal_support: np.ndarray | None = None
    unit: str = "relative"
    photons: float | None = np.inf
    read_noise: float = 0.0
    kind: str | None = None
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
        if self.warm not in self.solver.warm_starts:
            raise ValueError(f"warm: a {self.solver.name} controller takes "
                             f"{' or '.join(map(repr, self.solver.warm_starts))}, got {self.warm!r}")
        if self.focal_support is not None and not self.solver.focal_plane:
            raise ValueError(f"focal_support: the {self.solver.name} solver has no focal-plane constraint "
                             "(f-GS is GS's)")
        if self.unit not in UNITS:
            raise ValueError(f"unit: unknown frame unit {self.unit!r}; choose from {UNITS}")
        if self.photons is not None and not self.photons > 0:
            raise ValueError(f"photons: must be > 0 (or None: each frame's sum), got {self.photons!r}")
        if self.kind is None:
            self.kind = "fgs" if self.focal_support is not None else self.solver.name

    def reset(self) -> None:
        self._start, self._estimate, self._k = None, None, 0

    def applied(self, commands: np.ndarray) -> None:
        """The loop applied ``commands`` (a change of DM commands) after the last measurement."""
        if self.warm == "predicted" and self._estimate is not None:
            model = self.solver.model
            expected = self._estimate + self.projector.dm.phase(commands) * model.pupil
            self._start = np.angle(model.detector_field(expected)).astype(model.real_dtype)

    def frame(self, image: np.ndarray, n: int, start: np.ndarray | None = None,
              focal_amplitude: np.ndarray | None = None, clock: dict | None = None,
              return_start: bool = False) -> Frame:
        """One frame at budget ``n`` from the detector phase ``start`` (None: a flat wavefront's); no state.
        ``return_start``: with the detector phase the solve ended with (the detector warm start's)."""
        kw = {} if focal_amplitude is None else dict(focal_amplitude=focal_amplitude, focal_support=self.focal_support)
        phase, spent, end = self.solver.frame(image, int(n), self.unit, self.photons, self.read_noise, start=start,
                                              clock=clock, return_start=return_start, **kw)
        t0 = time.perf_counter()
        commands = self.projector(phase)
        tick(clock, "projection", t0)
        return Frame(commands, phase, spent, end)

    def measure(self, image: np.ndarray, focal_amplitude: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """(commands, budget spent) for one detector frame (and, for f-GS, sqrt of the focal camera's image)."""
        budget = self.schedule[min(self._k, len(self.schedule) - 1)]
        out = self.frame(image, budget, self._start if self.warm else None, focal_amplitude,
                         return_start=self.warm == "detector")
        self._k += 1
        if self.warm == "detector":
            self._start = out.detector_phase
        elif self.warm == "predicted":
            self._estimate = out.phase.astype(np.float64)
        return out.commands, out.spent


__all__ = ["PARTS", "Frame", "LinearController", "SolverController"]
