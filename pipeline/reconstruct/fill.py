"""The phase on pupil pixels that no light crosses (spider vanes, segment gaps, missing segments, an obstruction).

No measurement constrains the phase where the pupil's amplitude is zero, so
a zonal solver returns there whatever its iterations left. The fill replaces
it by the **harmonic interpolation** of the lit pixels' phase: on the unlit
pixels of the pupil's footprint (the convex hull of the lit pixels) the
discrete Laplace equation (4-neighbour stencil, no flux through the
footprint's edge), the lit pixels fixed. It is the smoothest continuation
(the minimiser of the squared gradient over the footprint; a tilt across an
enclosed obstruction is continued exactly), and it changes no lit pixel.
Outside the footprint the phase is 0. A disk pupil (its footprint is itself)
is left exactly as it is.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import splu
from skimage.morphology import convex_hull_image

_PLANS: dict = {}


class _FillPlan:
    """The footprint, the unlit pixels and the factorised Laplacian over them, for one pupil."""

    def __init__(self, lit: np.ndarray):
        self.lit = lit
        self.footprint = convex_hull_image(lit, offset_coordinates=False) | lit
        self.unknown = self.footprint & ~lit
        self.lu = None
        if not self.unknown.any():
            return
        idx = -np.ones(lit.shape, np.int64)
        iy, ix = np.nonzero(self.unknown)
        idx[iy, ix] = np.arange(iy.size)
        rows, cols, vals = [], [], []
        self._known = []          # (unknown row, lit flat index) pairs: the right-hand side's couplings
        ny, nx = lit.shape
        diag = np.zeros(iy.size)
        for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            jy, jx = iy + dy, ix + dx
            ok = (jy >= 0) & (jy < ny) & (jx >= 0) & (jx < nx)
            ok[ok] = self.footprint[jy[ok], jx[ok]]
            diag += ok
            r = np.nonzero(ok)[0]
            other = idx[jy[r], jx[r]]
            free = other >= 0
            rows.append(r[free])
            cols.append(other[free])
            vals.append(-np.ones(int(free.sum())))
            self._known.append((r[~free], jy[r[~free]] * nx + jx[r[~free]]))
        rows.append(np.arange(iy.size))
        cols.append(np.arange(iy.size))
        vals.append(diag)
        a = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(iy.size, iy.size)).tocsc()
        # Every unlit component of the footprint touches a lit pixel (the hull is the lit pixels' own), so the
        # Laplacian with those pixels fixed is nonsingular.
        self.lu = splu(a)
        self.iy, self.ix = iy, ix

    def __call__(self, phase: np.ndarray) -> np.ndarray:
        out = np.where(self.footprint, phase, 0).astype(phase.dtype, copy=False)
        if self.lu is None:
            return out
        flat = out.reshape((-1,) + out.shape[-2:])
        for k in range(flat.shape[0]):
            f = flat[k].reshape(-1).astype(np.float64)
            b = np.zeros(self.iy.size)
            for r, j in self._known:
                np.add.at(b, r, f[j])
            flat[k][self.iy, self.ix] = self.lu.solve(b)
        return flat.reshape(out.shape)


def _plan(pupil: np.ndarray) -> _FillPlan:
    lit = np.asarray(pupil) > 0
    key = (lit.shape, lit.tobytes())
    if key not in _PLANS:
        if len(_PLANS) > 16:
            _PLANS.clear()
        _PLANS[key] = _FillPlan(lit)
    return _PLANS[key]


def footprint(pupil: np.ndarray) -> np.ndarray:
    """The pupil's footprint: the convex hull of its lit pixels (bool)."""
    return _plan(pupil).footprint.copy()


def fill_unlit(phase: np.ndarray, pupil: np.ndarray) -> np.ndarray:
    """``phase`` (..., P, P) [rad] with its unlit footprint pixels filled harmonically and 0 outside the footprint.

    Parameters
    ----------
    phase : ndarray, shape (..., P, P)
        A phase on the pupil grid; its values on lit pixels (``pupil > 0``) are kept.
    pupil : ndarray, shape (P, P)
        The pupil's amplitude (or transmission).

    Returns
    -------
    ndarray
        A new array of ``phase``'s dtype.
    """
    phase = np.asarray(phase)
    if phase.shape[-2:] != np.shape(pupil):
        raise ValueError(f"phase: expected (..., {np.shape(pupil)[0]}, {np.shape(pupil)[1]}), got {phase.shape}")
    return _plan(pupil)(phase.copy())


__all__ = ["fill_unlit", "footprint"]
