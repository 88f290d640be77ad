"""Zernike modal basis on a sampled pupil (Noll ordering and normalisation).

The modes come from HCIpy's ``make_zernike_basis`` evaluated at this
package's pixel centres (:func:`pipeline.optics.pupil.pupil_coordinates`),
so a coefficient of 1 is 1 rad rms over the continuous unit disk. Piston
(Noll 1) is excluded by default.
"""

from __future__ import annotations

import numpy as np

from scipy.linalg import cho_solve

from pipeline.hcipy_import import hcipy as import_hcipy

#: Relative eigenvalue cutoff of the projection's Gram matrix: below ``RCOND * largest`` a
#: combination of modes is not seen by the support (an annulus, vanes, missing segments) and is
#: left out of the least squares (its coefficients are the minimum-norm ones).
RCOND = 1e-6


def radial_order(noll) -> np.ndarray:
    """Radial order ``n`` of Noll indices ``j`` (>= 1): ``n (n + 1) / 2 < j <= (n + 1)(n + 2) / 2``."""
    j = np.asarray(noll, dtype=np.int64)
    n = np.ceil((-3 + np.sqrt(9 + 8 * (j - 1.0))) / 2).astype(np.int64)
    n = np.maximum(n, 0)
    # Guard the float square root at triangular numbers.
    n -= ((n * (n + 1)) // 2 >= j).astype(np.int64)
    n += (((n + 1) * (n + 2)) // 2 < j).astype(np.int64)
    return n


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
        hcipy = import_hcipy()   # on first use: the CLI refuses bad input without it

        grid = hcipy.CartesianGrid(hcipy.UnstructuredCoords((gx.ravel(), gy.ravel())))
        disk = (gx**2 + gy**2) <= 0.25
        m = np.empty((int(n_modes), int(n_px), int(n_px)), dtype=dtype)
        # A few modes at a time: HCIpy holds each mode twice in float64 while it builds a basis
        # (2 GB of peak memory for 500 modes on SEAL's 424-px simulator pupil, for a 343 MB result).
        step = max(1, int(2**22 // (n_px * n_px)))
        for k in range(0, int(n_modes), step):
            n = min(step, int(n_modes) - k)
            part = hcipy.make_zernike_basis(n, 1.0, grid, starting_mode=int(first_noll) + k).transformation_matrix
            m[k:k + n] = np.asarray(part).T.reshape(n, int(n_px), int(n_px)) * disk
        self.modes = m
        self.noll = np.arange(first_noll, first_noll + n_modes)
        self.n_px = int(n_px)
        if pupil is None:
            pupil = disk.astype(float)
        pupil = np.asarray(pupil, dtype=float)
        if pupil.shape != (n_px, n_px):
            raise ValueError(f"pupil: shape {pupil.shape} does not match n_px = {n_px}")
        self.weights = pupil
        self._solver = None

    def __len__(self) -> int:
        return self.modes.shape[0]

    def _pixel_blocks(self, size: int = 16384):
        """Slices of pixels: products with float32 modes run in float64 a block at a time, never
        with a float64 copy of the whole basis (719 MB for 500 modes on a 424-px pupil)."""
        n = self.n_px * self.n_px
        return [slice(i, min(i + size, n)) for i in range(0, n, size)]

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

        On any support (an annulus, vanes, missing segments, a few pixels) it returns the
        minimum-norm least-squares solution: modes the weights cannot tell apart share their
        coefficient (see :data:`RCOND` and :attr:`n_supported`); it never raises on a rank-deficient
        support.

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
        modes = self.modes.reshape(len(self), -1)
        flat = (phase * self.weights).reshape(phase.shape[:-2] + (-1,))
        rhs = np.zeros(flat.shape[:-1] + (len(self),), dtype=np.result_type(flat.dtype, np.float64))
        for cols in self._pixel_blocks():
            rhs += flat[..., cols] @ modes[:, cols].T.astype(np.float64)
        b = np.moveaxis(np.atleast_2d(rhs), -1, 0).reshape(len(self), -1)
        kind, a, w = self._normal_equations()
        if kind == "cholesky":
            sol = cho_solve((a, True), b)
        else:   # the support cannot carry every mode: minimum-norm solution on the modes it sees
            sol = a @ ((a.T @ b) / w[:, None])
        return np.moveaxis(sol.reshape((len(self),) + rhs.shape[:-1]), 0, -1)

    @property
    def n_supported(self) -> int:
        """How many independent mode combinations the weights carry (the Gram matrix's rank at
        :data:`RCOND`); ``len(self)`` on a full disk."""
        kind, a, w = self._normal_equations()
        return len(self) if kind == "cholesky" else int(w.size)

    def _normal_equations(self):
        """The factorised Gram matrix of the weighted modes: Cholesky where it is well conditioned
        (the modes are only nearly orthogonal on pixels), else its eigenvectors above the cutoff."""
        if self._solver is None:
            modes = self.modes.reshape(len(self), -1)
            w = self.weights.ravel()
            g = np.zeros((len(self), len(self)))
            for cols in self._pixel_blocks():
                b = modes[:, cols].astype(np.float64)
                g += (b * w[cols]) @ b.T
            lam, vec = np.linalg.eigh(g)
            keep = lam > RCOND * max(lam[-1], np.finfo(float).tiny)
            if keep.all():
                try:
                    self._solver = ("cholesky", np.linalg.cholesky(g), None)
                except np.linalg.LinAlgError:
                    pass
            if self._solver is None:
                self._solver = ("eigen", vec[:, keep], lam[keep])
        return self._solver
