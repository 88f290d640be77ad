"""Closed-loop AO control: controllers that turn a sensor frame into DM commands, and an integrator loop.

A controller's ``measure(image)`` returns the commands that would *produce*
the measured residual, so the integrator subtracts ``gain`` times them:
``c_k = (1 - leak) c_{k-1} - gain * measure(frame_k)``, where the DM adds its
phase to the beam (residual = disturbance + DM phase). The DM's driver clips
what it is sent to its stroke; a command computed from frame ``k`` reaches
the mirror at frame ``k + delay``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from pipeline.optics.dm import DeformableMirror
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.reconstruct.solvers import NOISELESS_PHOTONS, Solver
from pipeline.reconstruct.unwrap import unwrap_phase


class CommandProjector:
    """Weighted least-squares projection of phase maps onto a DM's influence functions.

    Parameters
    ----------
    dm : DeformableMirror
        The mirror the loop believes in (the registered one), on the phase grid.
    weights : ndarray, shape (P, P)
        Pixel weights (the pupil).
    rcond : float
        Relative singular-value cut of the pseudo-inverse (actuators barely
        seen at the pupil's edge would otherwise get huge commands).
    """

    def __init__(self, dm: DeformableMirror, weights: np.ndarray, rcond: float = 1e-3):
        w = np.asarray(weights, float)
        if w.shape != (dm.n_px, dm.n_px):
            raise ValueError(f"weights: expected shape ({dm.n_px}, {dm.n_px}), got {w.shape}")
        self.dm = dm
        self.inside = w > 0
        self._sw = np.sqrt(w[self.inside])
        f = dm.influence_functions()[:, self.inside] * self._sw        # (n_commands, n_pixels)
        # piston is invisible to the sensor: fit the maps with piston removed on both sides
        f -= (f * self._sw).sum(axis=1, keepdims=True) * self._sw / w.sum()
        self.matrix = np.linalg.pinv(f.T, rcond=rcond)                # (n_commands, n_pixels)

    def __call__(self, phase: np.ndarray) -> np.ndarray:
        """Commands (..., n_commands) whose DM phase best fits ``phase`` (..., P, P) (radians)."""
        ph = np.asarray(phase, float)[..., self.inside] * self._sw
        ph -= (ph * self._sw).sum(axis=-1, keepdims=True) * self._sw / (self._sw**2).sum()
        return ph @ self.matrix.T


class LinearController:
    """Zonal linear control: command matrix (pseudo-inverse of a push-pull actuator interaction matrix)."""

    kind = "linear"

    def __init__(self, reconstructor: LinearReconstructor):
        self.reconstructor = reconstructor

    def reset(self) -> None:
        pass

    def measure(self, image: np.ndarray, focal_amplitude=None) -> tuple[np.ndarray, int]:
        """(commands, GS iterations spent = 0) for one detector frame."""
        return self.reconstructor.reconstruct(image), 0


@dataclass
class GSController:
    """GS (or f-GS) reconstruction of the residual phase, unwrapped, projected on the DM.

    Attributes
    ----------
    gs : GerchbergSaxton
    projector : CommandProjector
    unwrap : str
        Unwrapping method (:func:`pipeline.reconstruct.unwrap.unwrap_phase`).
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

    def measure(self, image: np.ndarray, focal_amplitude: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """(commands, GS iterations spent) for one detector frame (and, for f-GS, sqrt of the PSF)."""
        n_iter = self.schedule[min(self._k, len(self.schedule) - 1)]
        kw = {}
        if focal_amplitude is not None:
            kw = dict(focal_amplitude=focal_amplitude, focal_support=self.focal_support)
        wrapped, start = self.gs.reconstruct(image, n_iter=n_iter, start=self._start if self.warm else None,
                                             return_start=True, **kw)
        self._k += 1
        phase = unwrap_phase(wrapped, self.gs.model.pupil, self.unwrap)
        if self.warm == "detector":
            self._start = start
        elif self.warm == "predicted":
            self._estimate = phase
        return self.projector(phase), n_iter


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
    photons : float, optional
        Photons per frame the solver assumes (``ml``'s likelihood, ``raar``'s modulus band); default a
        noise-free frame's (:data:`~pipeline.reconstruct.solvers.NOISELESS_PHOTONS`); ``None``: each frame's
        sum (frames in photo-electrons).
    """

    solver: Solver
    projector: CommandProjector
    schedule: tuple = (25,)
    warm: bool | str = False
    photons: float | None = NOISELESS_PHOTONS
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
        sol = self.solver.solve(image, int(budget), start=start, photons=self.photons)
        return sol.phase[0], int(math.ceil(float(sol.cost[0])))

    def measure(self, image: np.ndarray, focal_amplitude: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """(commands, iteration-equivalents spent) for one detector frame."""
        if focal_amplitude is not None:
            raise ValueError(f"focal_amplitude: the {self.kind} controller has no focal-plane constraint (f-GS is "
                             "GSController's)")
        budget = self.schedule[min(self._k, len(self.schedule) - 1)]
        phase, spent = self.reconstruct(image, budget, self._start if self.warm else None)
        self._k += 1
        if self.warm == "predicted":
            self._estimate = phase.astype(np.float64)
        return self.projector(phase), spent


@dataclass(frozen=True)
class Integrator:
    """A (leaky) integrator and the DM driver's clipping.

    Attributes
    ----------
    gain : float
        Loop gain ``g``.
    leak : float
        ``l`` in ``c_k = (1 - l) c_{k-1} - g m_k``: 0 is a pure integrator; a
        small leak bleeds off what the sensor cannot see (e.g. saturated or
        unseen actuators winding up).
    stroke : float, optional
        The largest command the driver passes, ``|c| <= stroke`` (command
        units); None: an unlimited mirror.
    clip_integrator : bool
        Anti-windup by clamping: the integrator's own state is clipped to the
        stroke, so it never runs beyond what the mirror can do. Off: the state
        integrates freely and only the mirror's commands are clipped.
    """

    gain: float
    leak: float = 0.0
    stroke: float | None = None
    clip_integrator: bool = False

    def __post_init__(self):
        if not (math.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"gain: must be finite and > 0, got {self.gain!r}")
        if not 0 <= self.leak < 1:
            raise ValueError(f"leak: must be in [0, 1), got {self.leak!r}")
        if self.stroke is not None and not self.stroke > 0:
            raise ValueError(f"stroke: must be > 0 (or None: unlimited), got {self.stroke!r}")

    def update(self, state: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(new state, its change) after a measurement ``delta`` (the commands producing the residual)."""
        step = -self.gain * np.asarray(delta, float)
        if self.leak:
            step = step - self.leak * state
        new = state + step
        if self.clip_integrator and self.stroke is not None:
            new = self.clip(new)
            step = new - state
        return new, step

    def clip(self, commands: np.ndarray) -> np.ndarray:
        """What the driver sends the mirror: ``commands`` clipped to the stroke."""
        return commands if self.stroke is None else np.clip(commands, -self.stroke, self.stroke)

    def saturated(self, commands: np.ndarray) -> int:
        """Actuators at the stroke's limit (0 for an unlimited mirror)."""
        return 0 if self.stroke is None else int(np.count_nonzero(np.abs(commands) >= self.stroke))


def run_loop(disturbance, dm: DeformableMirror, sensor, controller, n_steps: int, gain,
             observe, focal_amplitude=None, delay: int = 1) -> dict:
    """An integrator closed loop on a static or evolving disturbance.

    Frame ``k`` sees ``disturbance(k) + dm.phase(applied_k)``; its
    measurement updates the integrator, whose (clipped) commands reach the
    mirror at frame ``k + delay``. With ``delay=1`` each frame sees the
    correction computed from the one before it.

    Parameters
    ----------
    disturbance : ndarray, shape (n, n), or callable(k) -> ndarray
        Phase to correct (radians) on the sensor's phase grid: one static
        map, or the map at frame ``k`` (e.g. a frozen-flow screen).
    dm : DeformableMirror
        The *true* mirror, on the same grid: what the commands really do.
    sensor
        ``image(phase)`` of the residual, the frames the controller sees.
    controller
        ``reset()`` and ``measure(image[, focal_amplitude]) -> (commands, iterations)`` (GS iterations, or a
        solver's iteration-equivalents); if it has
        ``applied(delta_commands)``, it is told each change of the mirror's commands before the
        next measurement (a warm start's prediction).
    n_steps : int
        Measurements made; the residual is observed before the first and after each.
    gain : float or Integrator
        The integrator (a float: a pure integrator of that gain, unlimited stroke).
    observe : callable(residual) -> dict of arrays
        What to record of each residual (e.g. its rms and Strehl).
    focal_amplitude : callable(residual) -> ndarray, optional
        f-GS: sqrt of the focal camera's image of the residual, on the model's focal grid.
    delay : int
        Frames from a measurement to its correction on the mirror (>= 1).

    Returns
    -------
    dict
        Every ``observe`` key stacked over ``n_steps + 1`` frames; ``iterations``
        (n_steps + 1,) GS iterations spent on each frame's measurement (0 before the first);
        ``seconds`` (n_steps + 1,) wall time of each measurement, reconstruction and
        integrator update; ``commands`` (n_steps + 1, n_commands) on the mirror at each
        frame (clipped); ``saturated`` (n_steps + 1,) actuators at the stroke's limit.
    """
    if int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f"n_steps: must be an integer >= 0, got {n_steps}")
    if int(delay) != delay or delay < 1:
        raise ValueError(f"delay: must be an integer >= 1, got {delay}")
    law = gain if isinstance(gain, Integrator) else Integrator(float(gain))
    at = disturbance if callable(disturbance) else (lambda k: disturbance)
    controller.reset()
    state = np.zeros(dm.n_commands)
    applied = law.clip(state)
    # computed, not yet on the mirror: (integrator state, its change)
    pending = deque((state, np.zeros(dm.n_commands)) for _ in range(int(delay) - 1))
    rec, its, secs, cmds, sat = [], [0], [0.0], [], []
    for k in range(int(n_steps) + 1):
        residual = at(k) + dm.phase(applied)
        rec.append(observe(residual))
        cmds.append(applied.copy())
        sat.append(law.saturated(applied))
        if k == n_steps:
            break
        t0 = time.perf_counter()
        fa = None if focal_amplitude is None else focal_amplitude(residual)
        delta, n_iter = controller.measure(sensor.image(residual), fa)
        state, step = law.update(state, delta)
        pending.append((state, step))
        now, change = pending.popleft()
        if law.stroke is not None:   # what the mirror really moved by
            now = law.clip(now)
            change = now - applied
        applied = now
        if hasattr(controller, "applied"):
            controller.applied(change)
        secs.append(time.perf_counter() - t0)
        its.append(int(n_iter))
    out = {k: np.stack([np.asarray(r[k]) for r in rec]) for k in rec[0]}
    out.update(iterations=np.asarray(its), seconds=np.asarray(secs), commands=np.stack(cmds),
               saturated=np.asarray(sat))
    return out


__all__ = ["CommandProjector", "LinearController", "GSController", "SolverController", "Integrator", "run_loop"]
