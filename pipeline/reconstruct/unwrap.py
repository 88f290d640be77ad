"""Two-dimensional phase unwrapping on a weighted pupil.

The main method is weighted least-squares unwrapping (Ghiglia & Romero 1994,
JOSA A 11, 107).  It finds the phase ``phi`` minimising

.. math::

    E(\\phi) = \\sum_{\\langle i,j \\rangle} w_{ij}
               \\left(\\phi_i - \\phi_j - W(\\psi_i - \\psi_j)\\right)^2

over horizontally and vertically neighbouring pixel pairs, where ``psi`` is
the wrapped phase and ``W`` wraps to (-pi, pi].  The normal equations are a
weighted discrete Poisson equation with Neumann boundaries.  They are solved
by conjugate gradient preconditioned with the unweighted Neumann Laplacian,
which a type-2 DCT inverts exactly.
"""

from typing import NamedTuple

import numpy as np
import scipy.fft
import scipy.sparse
import scipy.sparse.linalg
from scipy import ndimage
from scipy.sparse.csgraph import connected_components
from skimage.restoration import unwrap_phase as _sk_unwrap_phase

__all__ = ["unwrap_phase", "no_solve_unwrapping", "pupil_links", "pupil_regions"]

_METHODS = ("wls", "wls_fast", "skimage", "none")
#: Pixels below this fraction of the largest weight do not connect regions of the pupil.
REGION_LEVEL = 0.3
#: How far across a cut (pixels) a region's edge is compared with its placed neighbours.
REGION_REACH_PX = 8.0


class UnwrapInfo(NamedTuple):
    """How a ``"wls"`` unwrapping ended, per problem (``unwrap_phase(..., return_info=True)``).

    Attributes
    ----------
    converged : ndarray of bool, shape (...)
        The relative residual reached ``tol`` (always True for ``"skimage"`` and ``"none"``).
    residual : ndarray of float64, shape (...)
        Relative residual of the normal equations of the returned iterate, ``||b - A phi|| / ||b||``
        (0 where ``b = 0``; NaN for the methods that solve no equations).
    """

    converged: np.ndarray
    residual: np.ndarray


def unwrap_phase(wrapped, pupil, method="wls", *, tol=1e-9, max_iter=500, return_info=False):
    """Unwrap a (batch of) wrapped phase map(s) over a pupil.

    Parameters
    ----------
    wrapped : array_like, shape (..., P, P)
        Wrapped phase, radians.  Values are expected in (-pi, pi]; any finite
        real values are accepted and rewrapped to (-pi, pi] first.  Leading
        dimensions are independent problems.
    pupil : array_like, shape (P, P)
        Pixel weights, dimensionless, >= 0: a binary pupil or a grey
        amplitude.  Pixels with zero weight are ignored and set to 0 in the
        output.
    method : {"wls", "wls_fast", "skimage", "none"}, optional
        ``"wls"``: weighted least squares solved by DCT-preconditioned
        conjugate gradient (default). ``"wls_fast"``: the same minimiser at a
        fraction of the cost (a twentieth on a closed-loop frame without a
        wrapped link, the common case; a quarter with one): no solve without
        a wrapped link, a direct solve elsewhere (see Notes).  ``"skimage"``: path-following
        unwrapping with :func:`skimage.restoration.unwrap_phase` on the
        masked image, one image at a time.  ``"none"``: no unwrapping, only
        rewrapping and piston removal.
    tol : float, optional
        ``"wls"`` only: stop when the relative residual of the normal
        equations ``||b - A phi||_2 / ||b||_2`` falls below ``tol``
        (dimensionless, > 0).
    max_iter : int, optional
        ``"wls"`` only: maximum number of conjugate-gradient iterations
        (>= 1).  If the tolerance is not reached, the iterate with the
        smallest residual is returned without raising; ``return_info``
        says which problems did not converge.
    return_info : bool, optional
        Also return an :class:`UnwrapInfo` (convergence and residual per
        problem).

    Returns
    -------
    numpy.ndarray of float64, shape (..., P, P)
        Unwrapped phase, radians, with the piston (mean over the pupil
        weighted by ``pupil``) removed and 0 where ``pupil == 0``. With
        ``return_info``, a pair of it and an :class:`UnwrapInfo`.

    Raises
    ------
    ValueError
        If an argument is invalid; the message names the argument.

    Notes
    -----
    Pair weights for ``"wls"`` are ``w_ij = min(w_i, w_j)**2`` with the
    pupil first scaled to a maximum of 1 (Ghiglia & Romero's choice: pupil
    values are amplitudes, their squares are least-squares weights).  For a
    binary pupil this keeps exactly the pairs with both pixels inside.

    The normal matrix is singular: constants on every connected region of
    the pupil, and every zero-weight pixel, are in its null space.  The
    preconditioner is applied with its constant mode set to zero, so the
    iteration stays in the complement of the global constant, and since the
    right-hand side is in the range of the matrix the (consistent) singular
    system is solved without special treatment.

    A pupil cut into regions (spider vanes, missing segments: pixels of weight
    below :data:`REGION_LEVEL` of the largest) leaves each region's piston
    undetermined by the gradients. Each region is then put back on the
    wrapped phase (the constant that makes it equal to ``wrapped`` modulo
    2 pi in the weighted mean), and its multiple of 2 pi is the one that
    continues the regions already placed, largest first, across the cut
    (the median difference to their nearest pixels within
    :data:`REGION_REACH_PX`). A connected pupil is left exactly as solved.

    ``"wls_fast"`` solves the same equations without iterating. Where no
    link's difference leaves (-pi, pi] -- on the map as given, or recentred on
    its weighted circular mean -- the map itself has zero residual: it is
    the exact minimiser, returned as it is. Elsewhere the normal equations
    are solved directly, with what is computed once per pupil and kept: a
    binary pupil through the capacitance matrix of the links it cuts in its
    bounding box's Neumann Laplacian (two DCTs and a small dense product per
    frame), a grey one by sparse LU factors (one pixel of each connected part
    pinned to 0). Both are minimisers of the same energy, unique up to
    a constant per connected part: after the regions are joined and the
    piston removed, ``"wls_fast"`` and ``"wls"`` agree to ``"wls"``'s
    tolerance (``tol`` and ``max_iter`` do not apply to ``"wls_fast"``).
    """
    if not isinstance(method, str) or method not in _METHODS:
        raise ValueError(f"method must be one of {_METHODS}, got {method!r}")
    psi, w = _check_inputs(wrapped, pupil)
    if not np.isfinite(tol) or tol <= 0:
        raise ValueError(f"tol must be a finite number > 0, got {tol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")

    psi = _wrap(psi)
    inside = w > 0
    lead = psi.shape[:-2]
    info = UnwrapInfo(np.ones(lead, bool), np.full(lead, np.nan))
    if not inside.any():
        phi = np.zeros(psi.shape, dtype=np.float64)
        return (phi, info) if return_info else phi

    if method == "none":
        phi = psi
    elif method == "skimage":
        phi = _join_regions(_unwrap_skimage(psi, inside), psi, w)
    else:
        if method == "wls_fast":
            solved, residual = _unwrap_direct(psi, w, inside, residual=return_info)
        else:
            solved, residual = _unwrap_wls(psi, w, inside, tol, int(max_iter))
        phi = _join_regions(solved, psi, w)
        info = UnwrapInfo(residual <= tol, residual)
    phi = _remove_piston(phi, w, inside)
    return (phi, info) if return_info else phi


def pupil_links(pupil) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What :func:`no_solve_unwrapping` reads of a pupil: the flat pixel indices ``(i, j)`` of the neighbouring
    pairs the unwrapping weighs (both weights > 0), where a wrapped map's differences must stay in (-pi, pi] for
    it to be its own unwrapping, and the flat indices and weights of the pupil's lit pixels."""
    plan = _per_pupil(_DirectPlan, _check_inputs(np.zeros(np.shape(pupil)), pupil)[1])
    return plan.i, plan.j, plan.inside, plan.weights


def pupil_regions(pupil) -> int:
    """How many regions the pupil falls into (:data:`REGION_LEVEL`): more than one, and the unwrapping sets
    each region's piston (see :func:`unwrap_phase`)."""
    return int(_per_pupil(_regions, _check_inputs(np.zeros(np.shape(pupil)), pupil)[1])[1])


def _check_inputs(wrapped, pupil):
    """Validate and convert ``wrapped`` and ``pupil`` to float64 arrays."""
    wrapped = np.asarray(wrapped)
    if np.iscomplexobj(wrapped) or not (
        np.issubdtype(wrapped.dtype, np.floating) or np.issubdtype(wrapped.dtype, np.integer)
    ):
        raise ValueError(f"wrapped must be a real array, got dtype {wrapped.dtype}")
    if wrapped.ndim < 2:
        raise ValueError(f"wrapped must have shape (..., P, P), got {wrapped.shape}")
    wrapped = wrapped.astype(np.float64, copy=False)
    if not np.all(np.isfinite(wrapped)):
        raise ValueError("wrapped contains NaN or inf")

    pupil = np.asarray(pupil)
    if np.iscomplexobj(pupil) or not (
        np.issubdtype(pupil.dtype, np.floating)
        or np.issubdtype(pupil.dtype, np.integer)
        or pupil.dtype == bool
    ):
        raise ValueError(f"pupil must be a real array, got dtype {pupil.dtype}")
    if pupil.ndim != 2:
        raise ValueError(f"pupil must be 2-D, got shape {pupil.shape}")
    if pupil.shape != wrapped.shape[-2:]:
        raise ValueError(
            f"pupil shape {pupil.shape} does not match the last two dims of "
            f"wrapped {wrapped.shape}"
        )
    pupil = pupil.astype(np.float64)
    if not np.all(np.isfinite(pupil)):
        raise ValueError("pupil contains NaN or inf")
    if np.any(pupil < 0):
        raise ValueError("pupil weights must be >= 0")
    return wrapped, pupil


def _wrap(x, xp=np):
    """Wrap radians to (-pi, pi]; values already in range are kept bit-exact (``xp``: the array module)."""
    in_range = (x > -np.pi) & (x <= np.pi)
    if in_range.all():
        return x
    out = np.pi - xp.mod(np.pi - x, 2 * np.pi)
    # mod can round up to exactly 2 pi, which would give -pi.
    out = xp.where(out <= -np.pi, out + 2 * np.pi, out)
    return xp.where(in_range, x, out)


def no_solve_unwrapping(p, i, j, inside, weights, xp=np):
    """``"wls_fast"``'s shortcut on one flat wrapped map ``p`` (any array module ``xp``): the map itself where no
    link ``(i, j)`` is wrapped, else the map recentred on its weighted circular mean (over the pixels ``inside``,
    ``weights``) where that leaves none wrapped (a residual rarely wraps around its own mean); None where a
    solve is needed."""
    def wrapped_link(q):
        return bool(xp.any(xp.abs(q[j] - q[i]) > np.pi))

    if not wrapped_link(p):
        return p
    q = p[inside]
    q = _wrap(p - float(xp.arctan2(weights @ xp.sin(q), weights @ xp.cos(q))), xp)
    return None if wrapped_link(q) else q


def _remove_piston(phi, w, inside):
    """Subtract the ``w``-weighted mean over the pupil and zero the outside."""
    piston = np.tensordot(phi, w, axes=([-2, -1], [0, 1])) / w.sum()
    out = phi - piston[..., None, None]
    out[..., ~inside] = 0.0
    return out


def _join_regions(phi, psi, w):
    """Pistons of the pupil's disconnected regions from the wrapped phase and continuity (see Notes
    of :func:`unwrap_phase`); ``phi`` unchanged when the pupil is one region."""
    labels, n = _per_pupil(_regions, w)
    if n <= 1:
        return phi
    sizes = ndimage.sum_labels(np.ones_like(w), labels, index=np.arange(1, n + 1))
    order = 1 + np.argsort(-sizes, kind="stable")
    phi = np.array(phi, dtype=np.float64)
    flat_phi = phi.reshape((-1,) + phi.shape[-2:])
    flat_psi = psi.reshape(flat_phi.shape)
    for k in order:
        m = labels == k
        z = np.sum(w[m] * np.exp(1j * (flat_psi[:, m] - flat_phi[:, m])), axis=-1)
        flat_phi[:, m] += np.angle(z)[:, None]
    placed = labels == order[0]
    for k in order[1:]:
        m = labels == k
        dist, (iy, ix) = ndimage.distance_transform_edt(~placed, return_indices=True)
        near = m & (dist <= REGION_REACH_PX)
        if near.any():
            jump = np.median(flat_phi[:, iy[near], ix[near]] - flat_phi[:, near], axis=-1)
            flat_phi[:, m] += 2 * np.pi * np.round(jump / (2 * np.pi))[:, None]
        placed |= m
    return flat_phi.reshape(phi.shape)


def _unwrap_direct(psi, w, inside, residual=True):
    """``"wls_fast"``: (phase, relative residual per problem: 0 where not asked for). The map itself (or
    recentred on its circular mean) where no link is wrapped, otherwise the normal equations solved directly."""
    plan = _per_pupil(_DirectPlan, w)
    flat = psi.reshape((-1, psi.shape[-2] * psi.shape[-1]))
    out = np.zeros(flat.shape)
    want, residual = residual, np.zeros(flat.shape[0])
    for k, p in enumerate(flat):
        q = no_solve_unwrapping(p, plan.i, plan.j, plan.inside, plan.weights)
        if q is not None:
            out[k] = q
            continue
        out[k], residual[k] = plan.solve(p, want)
    return out.reshape(psi.shape), residual.reshape(psi.shape[:-2])


class _DirectPlan:
    """A pupil's links, normal matrix and how ``"wls_fast"`` solves it: a binary pupil by the capacitance
    matrix of its cut links (:class:`_Capacitance`), a grey one by sparse LU factors (one pixel of each
    connected part pinned to 0).

    Links join horizontal and vertical neighbours of positive weight, weighted ``min(w_i, w_j)**2`` with the
    pupil scaled to a maximum of 1, as ``"wls"`` weighs them.
    """

    def __init__(self, w):
        wn = w / w.max()
        idx = np.arange(w.size).reshape(w.shape)
        wx = np.minimum(wn[:, 1:], wn[:, :-1]) ** 2
        wy = np.minimum(wn[1:, :], wn[:-1, :]) ** 2
        self.i = np.concatenate([idx[:, :-1][wx > 0], idx[:-1, :][wy > 0]])
        self.j = np.concatenate([idx[:, 1:][wx > 0], idx[1:, :][wy > 0]])
        self.v = np.concatenate([wx[wx > 0], wy[wy > 0]])
        self.size = w.size
        self.inside = np.flatnonzero(w.ravel() > 0)
        self.weights = w.ravel()[self.inside]
        a = scipy.sparse.coo_matrix((np.concatenate([self.v, self.v, -self.v, -self.v]),
                                     (np.concatenate([self.i, self.j, self.i, self.j]),
                                      np.concatenate([self.i, self.j, self.j, self.i]))),
                                    shape=(w.size, w.size)).tocsr()
        self.matrix = a
        self.capacitance = _Capacitance(w) if np.all((wn == 0) | (wn == 1)) else None
        if self.capacitance is not None:
            return
        linked = np.flatnonzero(np.diff(a.indptr) > 0)
        sub = a[linked][:, linked]
        # constants on each connected part are the null space: pin the first pixel of each to 0
        _, part = connected_components(sub, directed=False)
        keep = np.ones(linked.size, bool)
        keep[np.unique(part, return_index=True)[1]] = False
        self.unknowns = linked[keep]
        # symmetric positive definite once pinned: no pivoting, the ordering kept symmetric (half the fill's cost)
        self.lu = scipy.sparse.linalg.splu(sub[keep][:, keep].tocsc(), permc_spec="MMD_AT_PLUS_A",
                                           diag_pivot_thresh=0.0, options={"SymmetricMode": True})

    def solve(self, p, residual=True):
        """(minimiser, relative residual of the normal equations, or 0 without ``residual``) of one wrapped map,
        flat, in (-pi, pi]."""
        d = p[self.j] - p[self.i]            # in (-2 pi, 2 pi): one turn at most to take off
        g = self.v * np.where(np.abs(d) > np.pi, d - np.copysign(2 * np.pi, d), d)
        b = np.bincount(self.j, g, self.size) - np.bincount(self.i, g, self.size)
        if self.capacitance is not None:
            x = self.capacitance.solve(b)
        else:
            x = np.zeros(self.size)
            x[self.unknowns] = self.lu.solve(b[self.unknowns])
        bnorm = float(np.sqrt(b @ b)) if residual else 0.0   # a check the loop's frames need not pay for
        return x, (0.0 if bnorm == 0 else float(np.linalg.norm(b - self.matrix @ x)) / bnorm)


class _Capacitance:
    """The normal equations of a binary pupil solved through its box's Neumann Laplacian (a DCT) and the
    capacitance matrix of the links the pupil cuts.

    On the pupil's (zero-padded) bounding box, the normal matrix with the outside kept as a fictitious domain
    is the box's Laplacian ``L`` less the ``m`` links between inside and outside, ``L - U U^T`` (a column
    ``e_i - e_j`` per cut link: a few hundred, the pupil's rim). A solution of ``(L - U U^T) x = b`` is
    ``x = L^+ (b + U y)`` with ``(I - U^T L^+ U) y = U^T L^+ b``; the m x m capacitance matrix is singular by
    one dimension per connected part beyond the first, on which the right-hand side has no component (``b``
    sums to zero over each part), so its pseudo-inverse, computed once, solves it exactly. A frame costs two
    DCT solves on the box and an m x m product.
    """

    def __init__(self, w):
        inside = w > 0
        rows, cols = np.flatnonzero(inside.any(axis=1)), np.flatnonzero(inside.any(axis=0))
        r0, c0 = rows[0], cols[0]
        ny, nx = rows[-1] + 1 - r0, cols[-1] + 1 - c0
        self.shape = (scipy.fft.next_fast_len(ny, real=True), scipy.fft.next_fast_len(nx, real=True))
        box = np.zeros(self.shape, bool)
        box[:ny, :nx] = inside[r0:r0 + ny, c0:c0 + nx]
        idx = np.arange(box.size).reshape(self.shape)
        cx, cy = box[:, 1:] ^ box[:, :-1], box[1:, :] ^ box[:-1, :]
        self.ci = np.concatenate([idx[:, :-1][cx], idx[:-1, :][cy]])
        self.cj = np.concatenate([idx[:, 1:][cx], idx[1:, :][cy]])
        self.full = np.flatnonzero(inside.ravel())
        r, c = np.divmod(self.full, w.shape[1])
        self.box = (r - r0) * self.shape[1] + (c - c0)
        self.size = w.size
        self._inv_eig = _neumann_inverse_eigs(*self.shape)
        m = self.ci.size
        cap = np.eye(m)
        for k in range(0, m, 128):   # U^T L^+ U, 128 cut links at a time (a box-sized solve each)
            rows = np.arange(k, min(k + 128, m))
            cut = np.zeros((rows.size, box.size))
            cut[np.arange(rows.size), self.ci[rows]] = 1.0
            cut[np.arange(rows.size), self.cj[rows]] -= 1.0
            lu = self._laplacian_solve(cut)
            cap[:, rows] -= (lu[:, self.ci] - lu[:, self.cj]).T
        # its null eigenvalues are ~1e-15, its smallest others ~5e-4 (SEAL's pupils): a wide gap
        self._cap_inverse = np.linalg.pinv(cap, rcond=1e-8, hermitian=True)

    def _laplacian_solve(self, z):
        """``L^+ z`` for flat box vectors (..., my*mx): the orthonormal DCT-II diagonalises ``L``."""
        zh = scipy.fft.dctn(z.reshape(z.shape[:-1] + self.shape), type=2, axes=(-2, -1), norm="ortho")
        return scipy.fft.idctn(zh * self._inv_eig, type=2, axes=(-2, -1), norm="ortho").reshape(z.shape)

    def solve(self, b):
        """A solution (flat, full grid; a constant per connected part undetermined) of the normal equations."""
        n = self.shape[0] * self.shape[1]
        bb = np.zeros(n)
        bb[self.box] = b[self.full]
        x1 = self._laplacian_solve(bb)
        y = self._cap_inverse @ (x1[self.ci] - x1[self.cj])
        x = self._laplacian_solve(bb + np.bincount(self.ci, y, n) - np.bincount(self.cj, y, n))
        out = np.zeros(self.size)
        out[self.full] = x[self.box]
        return out


_PLANS: list = []
#: Pupils whose plans are kept (a loop unwraps on one pupil; a study on a few).
_PLANS_KEPT = 4


def _per_pupil(kind, w):
    """``kind(w)``, built once per pupil weights ``w`` (the last few kept)."""
    for k, weights, plan in _PLANS:
        if k is kind and weights.shape == w.shape and np.array_equal(weights, w):
            return plan
    plan = kind(w)
    _PLANS.append((kind, w.copy(), plan))
    if len(_PLANS) > _PLANS_KEPT:
        _PLANS.pop(0)
    return plan


def _regions(w):
    """(labels, count) of the pupil's regions: pixels above :data:`REGION_LEVEL` of the largest weight."""
    return ndimage.label(w > REGION_LEVEL * w.max())


def _unwrap_skimage(psi, inside):
    """Path-following unwrap of every image of the batch with scikit-image."""
    flat = psi.reshape((-1,) + psi.shape[-2:])
    out = np.empty_like(flat)
    mask = ~inside
    for k, img in enumerate(flat):
        res = _sk_unwrap_phase(np.ma.masked_array(img, mask=mask))
        out[k] = np.ma.filled(res, 0.0)
    return out.reshape(psi.shape)


def _unwrap_wls(psi, w, inside, tol, max_iter):
    """Weighted least-squares unwrap of a batch by preconditioned CG: (phase, relative residual per problem)."""
    # Solve only on the bounding box of the pupil: zero-weight borders carry
    # no information and just slow every DCT down.
    rows = np.flatnonzero(inside.any(axis=1))
    cols = np.flatnonzero(inside.any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    ny, nx = r1 - r0, c1 - c0
    # Zero-pad the box to FFT-friendly sizes (e.g. 106 = 2 * 53 -> 108):
    # the DCT dominates the cost and is ~2x slower on sizes with large prime
    # factors, while zero-weight padding leaves the solution unchanged.
    my = scipy.fft.next_fast_len(ny, real=True)
    mx = scipy.fft.next_fast_len(nx, real=True)
    wb = np.zeros((my, mx))
    wb[:ny, :nx] = w[r0:r1, c0:c1] / w.max()
    sub = np.zeros((int(np.prod(psi.shape[:-2])), my, mx))
    sub[:, :ny, :nx] = psi[..., r0:r1, c0:c1].reshape((-1, ny, nx))

    # Pair weights min(w_i, w_j)**2 on horizontal (x) and vertical (y) links.
    wx = np.minimum(wb[:, 1:], wb[:, :-1]) ** 2
    wy = np.minimum(wb[1:, :], wb[:-1, :]) ** 2

    # Right-hand side b = D^T W W(D psi): divergence of the weighted wrapped
    # gradient (sign convention such that A = D^T W D is positive).
    gx = wx * _wrap(np.diff(sub, axis=-1))
    gy = wy * _wrap(np.diff(sub, axis=-2))
    b = _div_t(gx, gy)

    x, residual = _pcg(b, wx, wy, tol, max_iter)

    phi = np.zeros(psi.shape, dtype=np.float64)
    phi[..., r0:r1, c0:c1] = x[:, :ny, :nx].reshape(psi.shape[:-2] + (ny, nx))
    return phi, residual.reshape(psi.shape[:-2])


def _div_t(gx, gy):
    """Apply D^T to link values: ``D^T g`` with ``D`` the forward difference."""
    shape = gx.shape[:-1] + (gx.shape[-1] + 1,)
    out = np.zeros(shape, dtype=np.float64)
    out[..., :, 1:] += gx
    out[..., :, :-1] -= gx
    out[..., 1:, :] += gy
    out[..., :-1, :] -= gy
    return out


def _apply_a(p, wx, wy):
    """Normal matrix ``A p = D^T W D p`` (weighted Neumann Laplacian, >= 0)."""
    return _div_t(wx * np.diff(p, axis=-1), wy * np.diff(p, axis=-2))


def _neumann_inverse_eigs(ny, nx):
    """Inverse eigenvalues of the unweighted Neumann Laplacian in DCT-II space.

    The constant mode (eigenvalue 0) gets 0, i.e. the pseudo-inverse.
    """
    ly = 2.0 - 2.0 * np.cos(np.pi * np.arange(ny) / ny)
    lx = 2.0 - 2.0 * np.cos(np.pi * np.arange(nx) / nx)
    lam = ly[:, None] + lx[None, :]
    lam[0, 0] = 1.0
    inv = 1.0 / lam
    inv[0, 0] = 0.0
    return inv


def _pcg(b, wx, wy, tol, max_iter):
    """Batched preconditioned CG for ``A x = b``; returns the best iterate and its relative residual.

    Each problem of the batch (leading axis) has its own step lengths and
    stops on its own; converged problems are frozen by zero step lengths.
    """
    inv_eig = _neumann_inverse_eigs(*b.shape[-2:])

    def precond(r):
        # Orthonormal DCT-II diagonalises the Neumann Laplacian exactly.
        rh = scipy.fft.dctn(r, type=2, axes=(-2, -1), norm="ortho")
        return scipy.fft.idctn(rh * inv_eig, type=2, axes=(-2, -1), norm="ortho")

    def dot(a, c):
        return np.einsum("kij,kij->k", a, c)

    bnorm = np.sqrt(dot(b, b))
    thresh = tol * bnorm
    x = np.zeros_like(b)
    best_x = x.copy()
    best_res = bnorm.copy()
    active = bnorm > 0  # b == 0: x = 0 is exact
    r = b.copy()
    z = precond(r)
    p = z.copy()
    rz = dot(r, z)
    zeros = np.zeros_like(bnorm)
    for _ in range(max_iter):
        if not active.any():
            break
        ap = _apply_a(p, wx, wy)
        pap = dot(p, ap)
        ok = active & (pap > 0)
        alpha = np.divide(rz, pap, out=zeros.copy(), where=ok)
        x += alpha[:, None, None] * p
        r -= alpha[:, None, None] * ap
        res = np.sqrt(dot(r, r))
        # The CG residual is not monotone: keep the best iterate so that a
        # run stopped by max_iter still returns the most accurate one.
        better = ok & (res < best_res)
        best_x[better] = x[better]
        best_res[better] = res[better]
        active = ok & (res > thresh)
        z = precond(r)
        rz_new = dot(r, z)
        beta = np.divide(rz_new, rz, out=zeros.copy(), where=active & (rz > 0))
        p = z + beta[:, None, None] * p
        rz = rz_new
    return best_x, np.divide(best_res, bnorm, out=np.zeros_like(bnorm), where=bnorm > 0)
