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
from scipy import ndimage
from skimage.restoration import unwrap_phase as _sk_unwrap_phase

__all__ = ["unwrap_phase"]

_METHODS = ("wls", "skimage", "none")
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
    method : {"wls", "skimage", "none"}, optional
        ``"wls"``: weighted least squares solved by DCT-preconditioned
        conjugate gradient (default).  ``"skimage"``: path-following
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
        solved, residual = _unwrap_wls(psi, w, inside, tol, int(max_iter))
        phi = _join_regions(solved, psi, w)
        info = UnwrapInfo(residual <= tol, residual)
    phi = _remove_piston(phi, w, inside)
    return (phi, info) if return_info else phi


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


def _wrap(x):
    """Wrap radians to (-pi, pi]; values already in range are kept bit-exact."""
    in_range = (x > -np.pi) & (x <= np.pi)
    if in_range.all():
        return x
    out = np.pi - np.mod(np.pi - x, 2 * np.pi)
    # np.mod can round up to exactly 2 pi, which would give -pi.
    out = np.where(out <= -np.pi, out + 2 * np.pi, out)
    return np.where(in_range, x, out)


def _remove_piston(phi, w, inside):
    """Subtract the ``w``-weighted mean over the pupil and zero the outside."""
    piston = np.tensordot(phi, w, axes=([-2, -1], [0, 1])) / w.sum()
    out = phi - piston[..., None, None]
    out[..., ~inside] = 0.0
    return out


def _join_regions(phi, psi, w):
    """Pistons of the pupil's disconnected regions from the wrapped phase and continuity (see Notes
    of :func:`unwrap_phase`); ``phi`` unchanged when the pupil is one region."""
    labels, n = ndimage.label(w > REGION_LEVEL * w.max())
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
