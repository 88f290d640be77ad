"""Deformable mirror: Gaussian influence functions on a square actuator grid.

Actuator ``(i, j)`` (row ``i`` along y, column ``j`` along x, flattened
row-major) of an ``n_across x n_across`` grid sits at::

    (x, y) = shift + R(rotation) @ ((j - c, i - c) * pitch),   c = (n_across - 1) / 2

in pupil diameters, pupil centre at the origin (the coordinates of
:func:`pipeline.optics.pupil.pupil_coordinates`, so the same mirror drives
grids of any sampling). Its influence is an isotropic Gaussian
``gain * exp(-r**2 / (2 sigma**2))`` with ``sigma`` set by the coupling (the
influence one pitch away), so a command is radians of phase at the actuator's
centre, and the whole surface is separable: ``phase = Gy.T @ diag(c) @ Gx``,
two small matrix products, with no per-actuator map stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pipeline.optics.pupil import pupil_coordinates


@dataclass(frozen=True)
class DMGeometry:
    """Where a DM's actuators land in the pupil, and their influence.

    Attributes
    ----------
    n_across : int
        Actuators across the (square) grid; SEAL's BMC Kilo DM: 32.
    pitch : float
        Actuator spacing, pupil diameters (SEAL: 1/24, 24 actuators across the pupil).
    shift : (float, float)
        (x, y) of the grid centre relative to the pupil centre, pupil diameters.
    rotation : float
        Grid rotation, degrees (counter-clockwise, x towards y).
    coupling : float
        Influence of an actuator at its neighbour's centre, in (0, 1).
    gain : float
        Phase at an actuator's centre per unit command (1: commands in radians).
    """

    n_across: int = 32
    pitch: float = 1 / 24
    shift: tuple = (0.0, 0.0)
    rotation: float = 0.0
    coupling: float = 0.15
    gain: float = 1.0

    def __post_init__(self):
        checks = [("n_across", int(self.n_across) == self.n_across and self.n_across >= 1, "an integer >= 1"),
                  ("pitch", self.pitch > 0, "> 0"), ("coupling", 0 < self.coupling < 1, "in (0, 1)"),
                  ("gain", self.gain != 0 and math.isfinite(self.gain), "finite and non-zero"),
                  ("shift", len(self.shift) == 2 and all(math.isfinite(v) for v in self.shift), "a finite (x, y)"),
                  ("rotation", math.isfinite(self.rotation), "finite")]
        for key, ok, what in checks:
            if not ok:
                raise ValueError(f"{key}: must be {what}, got {getattr(self, key)!r}")
        object.__setattr__(self, "shift", (float(self.shift[0]), float(self.shift[1])))

    @property
    def sigma(self) -> float:
        """Gaussian width of an influence function, pupil diameters."""
        return self.pitch / math.sqrt(2 * math.log(1 / self.coupling))

    @property
    def n_actuators(self) -> int:
        return int(self.n_across) ** 2

    def positions(self) -> np.ndarray:
        """Actuator centres, shape (n_actuators, 2): (x, y) in pupil diameters, row-major."""
        n = int(self.n_across)
        c = (n - 1) / 2
        i, j = np.divmod(np.arange(n * n), n)
        u, v = (j - c) * self.pitch, (i - c) * self.pitch
        t = math.radians(self.rotation)
        x = self.shift[0] + math.cos(t) * u - math.sin(t) * v
        y = self.shift[1] + math.sin(t) * u + math.cos(t) * v
        return np.stack([x, y], axis=1)

    def central_actuator(self) -> int:
        """Index of the actuator nearest the grid centre (``(n//2, n//2)``)."""
        n = int(self.n_across)
        return (n // 2) * n + n // 2

    def misregistered(self, scale: float = 1.0, shift_pitches=(0.0, 0.0), rotation: float = 0.0,
                      gain: float | None = None) -> "DMGeometry":
        """This grid as it lands misaligned: pitch times ``scale``, moved by ``shift_pitches``
        (x, y) of the new pitch, turned by ``rotation`` degrees more; ``gain`` replaced if given."""
        pitch = self.pitch * float(scale)
        return replace(self, pitch=pitch, rotation=self.rotation + float(rotation),
                       shift=(self.shift[0] + shift_pitches[0] * pitch, self.shift[1] + shift_pitches[1] * pitch),
                       gain=self.gain if gain is None else float(gain))

    def rescaled(self, scale: float, shift_pitches=(0.0, 0.0), rotation: float = 0.0) -> "DMGeometry":
        """The same mirror believed ``scale`` times larger (moved, turned): a registration error.

        The influence keeps its physical width, so its coupling (influence one
        pitch away) changes with the pitch: ``c' = c ** (scale ** 2)``.
        """
        pitch = self.pitch * float(scale)
        return replace(self, pitch=pitch, rotation=self.rotation + float(rotation),
                       shift=(self.shift[0] + shift_pitches[0] * self.pitch,
                              self.shift[1] + shift_pitches[1] * self.pitch),
                       coupling=math.exp(math.log(self.coupling) * (pitch / self.pitch) ** 2))

    def with_sigma(self, sigma: float) -> "DMGeometry":
        """The same grid with influence width ``sigma`` (pupil diameters)."""
        return replace(self, coupling=math.exp(-self.pitch**2 / (2 * sigma**2)))


def waffle(n_across: int) -> np.ndarray:
    """Checkerboard commands ``(-1)**(i + j)`` over a whole grid, shape (n_across**2,)."""
    i, j = np.divmod(np.arange(int(n_across) ** 2), int(n_across))
    return np.where((i + j) % 2 == 0, 1.0, -1.0)


def actuators_in_pupil(geometry: DMGeometry, margin: float = 0.5) -> np.ndarray:
    """Indices of the actuators whose centre lies within ``0.5 + margin * pitch`` of the pupil centre."""
    r = np.hypot(*geometry.positions().T)
    return np.flatnonzero(r <= 0.5 + margin * geometry.pitch)


class DeformableMirror:
    """A DM's phase on an ``n_px``-across pupil grid.

    Parameters
    ----------
    geometry : DMGeometry
    n_px : int
        Pixels across the pupil grid (pupil diameter = ``n_px`` pixels).
    actuators : array of int, optional
        The actuators this mirror is driven by (commands follow their order);
        default all of the grid. The others stay at rest.
    dtype : numpy float dtype
        Of the phase maps.
    """

    def __init__(self, geometry: DMGeometry, n_px: int, actuators=None, dtype=np.float64):
        self.geometry = geometry
        self.n_px = int(n_px)
        all_ = np.arange(geometry.n_actuators)
        self.actuators = all_ if actuators is None else np.asarray(actuators, dtype=int)
        if self.actuators.ndim != 1 or self.actuators.size == 0 or not np.isin(self.actuators, all_).all():
            raise ValueError(f"actuators: expected indices in [0, {geometry.n_actuators}), got {actuators!r}")
        self.positions = geometry.positions()[self.actuators]
        x = pupil_coordinates(self.n_px)[0][0]
        s2 = 2 * geometry.sigma**2
        g = math.sqrt(abs(geometry.gain))
        # gain split over the two factors (its sign on x): gain * gx * gy
        gx = np.exp(-(x[None] - self.positions[:, :1]) ** 2 / s2)
        self._gx = (math.copysign(g, geometry.gain) * gx).astype(dtype)
        self._gy = (g * np.exp(-(x[None] - self.positions[:, 1:]) ** 2 / s2)).astype(dtype)

    @property
    def n_commands(self) -> int:
        return int(self.actuators.size)

    def phase(self, commands: np.ndarray) -> np.ndarray:
        """Phase (radians) of commands of shape (..., n_commands) -> (..., n_px, n_px)."""
        c = np.asarray(commands, dtype=self._gx.dtype)
        if c.shape[-1:] != (self.n_commands,) or not np.all(np.isfinite(c)):
            raise ValueError(f"commands: expected finite values of shape (..., {self.n_commands}), got {c.shape}")
        return np.matmul(self._gy.T * c[..., None, :], self._gx)

    def influence_functions(self) -> np.ndarray:
        """Every actuator's phase per unit command, shape (n_commands, n_px, n_px)."""
        return self._gy[:, :, None] * self._gx[:, None, :]


__all__ = ["DMGeometry", "DeformableMirror", "waffle", "actuators_in_pupil"]
