"""Zernike modal basis on a sampled pupil (Noll ordering and normalisation).

The modes come from HCIpy's ``make_zernike_basis`` evaluated at this
package's pixel centres (:func:`pipeline.optics.pupil.pupil_coordinates`),
so a coefficient of 1 is 1 rad rms over the continuous unit disk. Piston
(Noll 1) is excluded by default.
"""

from __future__ import annotations

import numpy as np


class ZernikeBasis:
    """Zernike modes on an ``n_px``-across pupil.

    Parameters
    ----------
    n_modes : int
        Number of modes.
    n_px : int
        Pixels across the pupil diameter.
    first_noll : int
        Noll index of the first mode (2 excludes piston; SEAL: Noll 2-501).
    pupil : ndarray, optional
        ``(n_px, n_px)`` weights for projection; default the binary disk.
    dtype : numpy dtype
        Storage precision of the mode maps (float32 halves the memory of
        large high-resolution bases).
    diameter_px : float, optional
        Diameter of the disk the modes are defined on, in pixels (need not be
        an integer, e.g. a pupil diameter calibrated on a bench); default
        ``n_px``, the disk inscribed in the array.
    center_px : (float, float), optional
        Disk centre (x, y) in pixels from the array centre ``(n_px - 1) / 2``.

    Attributes
    ----------
    modes : ndarray, shape (n_modes, n_px, n_px)
        Mode maps in radians per unit coefficient, zero outside the disk.
    noll : ndarray of int
        Noll index of each mode.
    """

    def __init__(self, n_modes: int, n_px: int, first_noll: int = 2, pupil: np.ndarray | None = None,
                 dtype=np.float64, diameter_px: float | None = None, center_px: tuple[float, float] = (0.0, 0.0)):
        if int(n_modes) != n_modes or n_modes < 1:
            raise ValueError(f"n_modes: must be an integer >= 1, got {n_modes}")
        if int(n_px) != n_px or n_px < 2:
            raise ValueError(f"n_px: must be an integer >= 2, got {n_px}")
        if int(first_noll) != first_noll or first_noll < 1:
            raise ValueError(f"first_noll: must be an integer >= 1, got {first_noll}")
        d = float(n_px if diameter_px is None else diameter_px)
        if not d > 0:
            raise ValueError(f"diameter_px: must be > 0, got {diameter_px}")
        # Pixel centres in disk diameters: HCIpy's pupil grid when the disk fills the array.
        cx, cy = (float(c) for c in center_px)
        xs = (np.arange(n_px) - (n_px - 1) / 2 - cx) / d
        ys = (np.arange(n_px) - (n_px - 1) / 2 - cy) / d
        gx, gy = np.meshgrid(xs, ys)
        gx[(gx == 0) & (gy == 0)] = 1e-12   # HCIpy's radial recurrence divides by r^2 at the centre
        import hcipy   # here, not at module level: it takes ~2 s, and the CLI refuses bad input without it

        grid = hcipy.CartesianGrid(hcipy.UnstructuredCoords((gx.ravel(), gy.ravel())))
        basis = hcipy.make_zernike_basis(int(n_modes), 1.0, grid, starting_mode=int(first_noll))
        m = np.asarray(basis.transformation_matrix, dtype=dtype).T.reshape(int(n_modes), int(n_px), int(n_px))
        disk = (gx**2 + gy**2) <= 0.25
        m *= disk
        self.modes = m
        self.noll = np.arange(first_noll, first_noll + n_modes)
        self.n_px = int(n_px)
        if pupil is None:
            pupil = disk.astype(float)
        pupil = np.asarray(pupil, dtype=float)
        if pupil.shape != (n_px, n_px):
            raise ValueError(f"pupil: shape {pupil.shape} does not match n_px = {n_px}")
        self.weights = pupil
        self._gram = None

    def __len__(self) -> int:
        return self.modes.shape[0]

    def synthesize(self, coefficients: np.ndarray) -> np.ndarray:
        """Phase maps from coefficients.

        Parameters
        ----------
        coefficients : ndarray, shape (..., n_modes)
            Rad rms per mode.

        Returns
        -------
        ndarray, shape (..., n_px, n_px), radians.
        """
        c = np.asarray(coefficients)
        if c.shape[-1] != len(self):
            raise ValueError(f"coefficients: last axis must have {len(self)} entries, got {c.shape}")
        flat = self.modes.reshape(len(self), -1)
        return (c @ flat).reshape(c.shape[:-1] + (self.n_px, self.n_px))

    def project(self, phase: np.ndarray) -> np.ndarray:
        """Weighted least-squares coefficients of phase maps on the modes.

        Parameters
        ----------
        phase : ndarray, shape (..., n_px, n_px)
            Radians.

        Returns
        -------
        ndarray, shape (..., n_modes), rad rms.
        """
        phase = np.asarray(phase)
        if phase.shape[-2:] != (self.n_px, self.n_px):
            raise ValueError(f"phase: expected shape (..., {self.n_px}, {self.n_px}), got {phase.shape}")
        if self._gram is None:
            flat_modes = self.modes.reshape(len(self), -1)
            # The modes are only nearly orthogonal on pixels: solve the normal equations.
            self._gram = np.linalg.cholesky((flat_modes * self.weights.ravel()) @ flat_modes.T.astype(np.float64))
        flat = (phase * self.weights).reshape(phase.shape[:-2] + (-1,))
        rhs = flat @ self.modes.reshape(len(self), -1).T
        from scipy.linalg import cho_solve

        sol = cho_solve((self._gram, True), np.moveaxis(np.atleast_2d(rhs), -1, 0).reshape(len(self), -1))
        return np.moveaxis(sol.reshape((len(self),) + rhs.shape[:-1]), 0, -1)
