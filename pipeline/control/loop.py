"""Closed-loop AO control: controllers that turn a sensor frame into DM commands, and an integrator loop.

A controller's ``measure(image)`` returns the commands that would *produce*
the measured residual, so the integrator subtracts ``gain`` times them:
``c_k = c_{k-1} - gain * measure(frame_k)``, where the DM adds its phase to the
beam (residual = disturbance + DM phase).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.optics.dm import DeformableMirror
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import LinearReconstructor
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


def run_loop(disturbance: np.ndarray, dm: DeformableMirror, sensor, controller, n_steps: int, gain: float,
             observe, focal_amplitude=None) -> dict:
    """An integrator closed loop on a static disturbance.

    Parameters
    ----------
    disturbance : ndarray, shape (n, n)
        Phase to correct (radians) on the sensor's phase grid.
    dm : DeformableMirror
        The *true* mirror, on the same grid: what the commands really do.
    sensor
        ``image(phase)`` of the residual, the frames the controller sees.
    controller
        ``reset()`` and ``measure(image[, focal_amplitude]) -> (commands, iterations)``; if it has
        ``applied(delta_commands)``, it is told each command change (a warm start's prediction).
    n_steps : int
        Corrections applied; the residual is observed before the first and after each.
    gain : float
        Integrator gain.
    observe : callable(residual) -> dict of arrays
        What to record of each residual (e.g. its rms and Strehl).
    focal_amplitude : callable(residual) -> ndarray, optional
        f-GS: sqrt of the focal camera's image of the residual, on the model's focal grid.

    Returns
    -------
    dict
        Every ``observe`` key stacked over ``n_steps + 1`` residuals; ``iterations``
        (n_steps + 1,) GS iterations spent on each step (0 before the first);
        ``seconds`` (n_steps + 1,) wall time of each step's measurement,
        reconstruction and command update; ``commands`` (n_steps + 1, n_commands).
    """
    if int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f"n_steps: must be an integer >= 0, got {n_steps}")
    controller.reset()
    c = np.zeros(dm.n_commands)
    rec, its, secs, cmds = [], [0], [0.0], [c.copy()]
    for k in range(int(n_steps) + 1):
        residual = disturbance + dm.phase(c)
        rec.append(observe(residual))
        if k == n_steps:
            break
        t0 = time.perf_counter()
        fa = None if focal_amplitude is None else focal_amplitude(residual)
        delta, n_iter = controller.measure(sensor.image(residual), fa)
        step = -gain * np.asarray(delta, float)
        c = c + step
        if hasattr(controller, "applied"):
            controller.applied(step)
        secs.append(time.perf_counter() - t0)
        its.append(int(n_iter))
        cmds.append(c.copy())
    out = {k: np.stack([np.asarray(r[k]) for r in rec]) for k in rec[0]}
    out.update(iterations=np.asarray(its), seconds=np.asarray(secs), commands=np.stack(cmds))
    return out


__all__ = ["CommandProjector", "LinearController", "GSController", "run_loop"]
