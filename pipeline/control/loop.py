"""The closed loop: an integrator around a controller (:mod:`pipeline.control.controllers`).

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
from dataclasses import dataclass

import numpy as np

from pipeline.optics.dm import DeformableMirror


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


def run_loop(disturbance, dm: DeformableMirror, sensor, controller, n_steps: int, integrator,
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
    integrator : Integrator or float
        The control law (a float: a pure integrator of that gain, unlimited stroke).
    observe : callable(residual) -> dict of arrays
        What to record of each residual (e.g. a :class:`pipeline.control.observer.LoopObserver`: its rms,
        Strehl and long exposure).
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
    law = integrator if isinstance(integrator, Integrator) else Integrator(float(integrator))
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


__all__ = ["Integrator", "run_loop"]
