"""Least-squares projection of phase maps onto a DM's influence functions, at the cost of its sparse product.

The commands ``c`` whose DM phase best fits a phase map ``phi`` (weighted,
piston-free on both sides) solve the normal equations ``G c = F phi`` with
``F`` the influence functions over the pupil (each one a Gaussian a few
pitches wide) and ``G = F F^T`` their Gram matrix (n_commands²). ``F phi`` is
a sparse product (the Gaussians cut where they fall below a fraction of their
peak) and ``G``'s pseudo-inverse is computed once: a frame costs a few percent
of the dense pseudo-inverse's product over every pupil pixel.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse

from pipeline.atmosphere import pupil_rms
from pipeline.optics.dm import DeformableMirror

#: Influence values below this fraction of the largest are left out of the per-frame product: the commands move
#: by about this much relative, times the Gram matrix's condition number.
INFLUENCE_CUT = 1e-10


class CommandProjector:
    """Weighted least-squares projection of phase maps onto a DM's influence functions.

    Parameters
    ----------
    dm : DeformableMirror
        The mirror the loop believes in (the registered one), on the phase grid.
    weights : ndarray, shape (P, P)
        Pixel weights (the pupil).
    rcond : float
        Relative singular-value cut of the pseudo-inverse of the influence functions (actuators barely seen at
        the pupil's edge would otherwise get huge commands); applied as ``rcond**2`` to the Gram matrix's
        eigenvalues, which are the singular values squared.
    cut : float
        :data:`INFLUENCE_CUT`.

    Notes
    -----
    The normal equations square the influence functions' condition number ``k``: the commands carry a relative
    rounding error of about ``1e-16 k**2`` (and ``cut * k`` from the cut Gaussians), against ``1e-16 k`` for the
    dense pseudo-inverse. For the well-conditioned mirrors of a loop (the actuators within the pupil plus a
    margin) both are far below any loop's noise; ``tests/control/test_projection.py`` checks them against
    the dense pseudo-inverse.
    """

    def __init__(self, dm: DeformableMirror, weights: np.ndarray, rcond: float = 1e-3, cut: float = INFLUENCE_CUT):
        w = np.asarray(weights, float)
        if w.shape != (dm.n_px, dm.n_px):
            raise ValueError(f"weights: expected shape ({dm.n_px}, {dm.n_px}), got {w.shape}")
        if not 0 < rcond < 1:
            raise ValueError(f"rcond: must be in (0, 1), got {rcond!r}")
        if not 0 <= cut < 1:
            raise ValueError(f"cut: must be in [0, 1), got {cut!r}")
        self.dm = dm
        self.inside = w > 0
        self._sw = np.sqrt(w[self.inside])
        self._total = float(w.sum())
        f = dm.influence_functions()[:, self.inside] * self._sw        # (n_commands, n_pixels)
        # piston is invisible to the sensor: the maps are fitted with piston removed on both sides, so F and
        # G take the piston-removed influence functions F - a sw^T / W with a = F sw
        self._a = f @ self._sw
        gram = f @ f.T - np.outer(self._a, self._a) / self._total
        self._gram_inverse = np.linalg.pinv(gram, rcond=rcond**2, hermitian=True)
        f[np.abs(f) < cut * np.abs(f).max()] = 0.0
        self._f = scipy.sparse.csr_matrix(f)

    @property
    def n_commands(self) -> int:
        return int(self._a.size)

    def __call__(self, phase: np.ndarray) -> np.ndarray:
        """Commands (..., n_commands) whose DM phase best fits ``phase`` (..., P, P) (radians)."""
        ph = np.asarray(phase, float)[..., self.inside] * self._sw
        flat = ph.reshape(-1, ph.shape[-1])
        rhs = np.asarray(self._f @ flat.T).T - np.outer(flat @ self._sw, self._a) / self._total
        return (rhs @ self._gram_inverse).reshape(ph.shape[:-1] + (self.n_commands,))


    def on(self, xp):
        """This projection on the array module ``xp`` (NumPy, or CuPy on a GPU): a callable from a flat phase
        map (P*P,) on ``xp`` to the commands (n_commands,) on ``xp``; the same arithmetic."""
        if xp is np:
            sparse = scipy.sparse
        else:
            import cupyx.scipy.sparse as sparse   # noqa: PLC0415 -- only where a GPU is
        inside = xp.asarray(np.flatnonzero(self.inside.ravel()))
        sw, a, ginv = (xp.asarray(v) for v in (self._sw, self._a, self._gram_inverse))
        f, total = sparse.csr_matrix(self._f), self._total

        def project(flat_phase):
            ph = flat_phase[inside] * sw
            return ginv @ (f @ ph - a * (ph @ sw) / total)
        return project


class FittingError:
    """A DM's fitting error: the rms of what its best fit leaves of a phase map.

    The fit is made on the reconstruction's grid (as a loop's projection is), the residual taken on the
    fine grid the phase lives on: what the mirror cannot correct, whatever the sensor.

    Parameters
    ----------
    dm : DeformableMirror
        The mirror, on the fine grid (its geometry and driven actuators).
    to_model : callable(fine phase) -> model-grid phase
        The fine grid's phase on the reconstruction's grid (e.g. ``System.fine_to_model``).
    model_weights : ndarray, shape (p, p)
        The reconstruction grid's pupil (the fit's weights).
    pupil : ndarray, shape (P, P)
        The fine grid's pupil (the residual's weights).
    """

    def __init__(self, dm: DeformableMirror, to_model: Callable, model_weights: np.ndarray, pupil: np.ndarray):
        self.dm, self.to_model, self.pupil = dm, to_model, pupil
        model_dm = DeformableMirror(dm.geometry, np.shape(model_weights)[-1], dm.actuators)
        self.projector = CommandProjector(model_dm, model_weights)

    def __call__(self, phase: np.ndarray) -> float:
        """rms (rad, piston removed) of ``phase`` (P, P) minus the mirror's best fit of it."""
        commands = self.projector(self.to_model(phase))
        return float(pupil_rms(phase - self.dm.phase(commands), self.pupil))


__all__ = ["CommandProjector", "FittingError", "INFLUENCE_CUT"]
