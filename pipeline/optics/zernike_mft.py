"""A Zernike WFS with a finely sampled dot, by matrix Fourier transforms (N'Diaye et al. 2013; Soummer et al. 2007).

The detector field is ``Psi + (exp(i theta) - 1) L(Psi)``, ``L`` the pupil field
low-passed by the dot: its Fourier transform is evaluated only over the dot,
on ``n_dot`` samples across it (a matrix Fourier transform, separable in x and
y), and transformed back onto the pupil grid. The dot is a continuous disk
there, at any position relative to the PSF, independent of any FFT grid: what
a synthetic ZWFS bench is simulated with, never the reconstruction model.
Pure: arrays in, arrays out.
"""

from __future__ import annotations

import numpy as np


class ZernikeMFT:
    """The ZWFS's detector field on a pupil-plane grid, the dot sampled ``n_dot`` times across.

    Parameters
    ----------
    n_px : int
        Pixels across the (square) pupil-plane grid, which is also the detector plane.
    px_per_diameter : float
        Grid pixels per pupil diameter ``D``.
    theta : float
        The dot's phase delay, radians.
    dot_diameter : float
        lambda/D.
    dot_offset : (float, float)
        The dot's centre relative to the PSF (x, y), lambda/D.
    n_dot : int
        Focal samples across the dot.
    centre : (float, float)
        Grid position (x, y) of the optical axis' image (where a tilt-free beam's PSF is
        centred): any point works for the intensity, it only sets the field's phase origin.
    """

    def __init__(self, n_px: int, px_per_diameter: float, theta: float, dot_diameter: float,
                 dot_offset=(0.0, 0.0), n_dot: int = 128, centre=None):
        if not dot_diameter > 0 or not 0 < theta < 2 * np.pi:
            raise ValueError(f"dot: diameter must be > 0 and theta in (0, 2 pi), got {dot_diameter}, {theta}")
        c = (n_px - 1) / 2 if centre is None else centre
        cx, cy = (c, c) if np.isscalar(c) else c
        dx = 1.0 / px_per_diameter
        x = (np.arange(n_px) - cx) * dx
        y = (np.arange(n_px) - cy) * dx
        du = dot_diameter / n_dot
        local = (np.arange(n_dot) + 0.5) * du - dot_diameter / 2
        ux, uy = dot_offset[0] + local, dot_offset[1] + local
        self.ax = np.exp(-2j * np.pi * ux[:, None] * x[None, :])        # (n_dot, n_px)
        self.ay = np.exp(-2j * np.pi * uy[:, None] * y[None, :])
        lx, ly = np.meshgrid(local, local)
        self.dot = (np.hypot(lx, ly) <= dot_diameter / 2) * (dx * du) ** 2
        self.step = np.exp(1j * theta) - 1

    def field(self, pupil_field: np.ndarray) -> np.ndarray:
        """Detector field(s) of pupil field(s) (..., n_px, n_px) on the same grid."""
        e = np.asarray(pupil_field, np.complex128)
        f = self.ay @ e @ self.ax.T
        f *= self.dot
        low = self.ay.conj().T @ f @ self.ax.conj()
        return e + self.step * low

    def image(self, pupil_field: np.ndarray) -> np.ndarray:
        """Detector intensity ``|field|^2`` (..., n_px, n_px)."""
        d = self.field(pupil_field)
        return d.real**2 + d.imag**2
