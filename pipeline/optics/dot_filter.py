"""The Zernike WFS's dot as a low-pass by matrix Fourier transforms of the dot alone: ``U = 1 + c A^H W A``.

With ``c = exp(i theta) - 1``, the detector field of a pupil field ``x`` is
``x + c L x``, ``L`` the pupil field low-passed by the dot. An FFT model takes
``L = F^-1 diag(d) F`` with ``d`` the dot on the focal grid's pixels (``q`` per
lambda/D: a disk of about 13 pixels at q = 4), periodic over the FFT's
length. Here ``L = A^H W A``: ``A`` the pupil field's Fourier transform at the
dot's own samples, ``oversampling`` times finer than the focal grid (a matrix
Fourier transform, separable in x and y: ``A X = A_y X A_x^T``), ``W`` each
sample's share of the disk (the straight-edge rule of
:meth:`~pipeline.optics.mask.ZernikeDot.area`: it moves continuously with the
dot's size and centre, as a bench fit needs) times its area, and ``A^H`` back
onto the ``n x n`` detector, which is then a window of an aperiodic plane. On
the FFT's own frequencies (``oversampling=1``, a centred dot) it is the FFT
model with the area rim to rounding; finer, it tends to the continuous disk.

GS goes back through the inverse, exact by the Woodbury identity over the
dot's ``K`` samples: ``U^-1 = 1 - A^H (1 + C G)^-1 C A`` with ``C = c W`` and
``G = A A^H`` (``K x K``, worked out once); a gradient through the adjoint
``1 + conj(c) A^H W A``. Per direction and frame: ``A`` of the pupil box
(``K P^2``) and ``A^H`` onto the detector (``K n^2``) forward, ``A`` of the
detector and ``A^H`` onto the box back: against ``2 n^2 log n`` for the FFTs.

Pure: arrays in, arrays out, on the plan's array module (NumPy or CuPy), in
the fields' precision (the Woodbury matrix is formed in double precision).
"""

from __future__ import annotations

import numpy as np

from pipeline.optics.mask import DOT_SUBSAMPLES, disk_share

#: Dot samples per focal pixel of the model (``q`` pixels per lambda/D): 16 per lambda/D at q = 4.
DOT_OVERSAMPLING = 4


class DotLowPass:
    """The dot's samples and matrix Fourier transforms on an ``n x n`` model grid with a ``p x p`` pupil box.

    Parameters
    ----------
    n, p : int
        The detector's (the FFT model's length) and the pupil box's pixels across; the box is centred as the
        FFT model pads it (``(n - p) // 2`` from the edge).
    q : float
        Focal pixels per lambda/D of the model (``n / p``): the dot's samples are ``1 / (q * oversampling)``
        lambda/D apart.
    theta, diameter : float
        The dot's phase delay (rad) and diameter (lambda/D).
    offset : (float, float)
        The dot's centre (x, y) relative to the optical axis, lambda/D (the FFT model's ``apex_offset``).
    dtype : complex dtype
        The fields' precision.
    oversampling : int
        Dot samples per focal pixel (:data:`DOT_OVERSAMPLING`).
    subsamples : int
        Sub-samples per cell side for the rim's shares (:data:`pipeline.optics.mask.DOT_SUBSAMPLES`).
    """

    def __init__(self, n: int, p: int, q: float, theta: float, diameter: float, offset=(0.0, 0.0),
                 dtype=np.complex64, oversampling: int = DOT_OVERSAMPLING, subsamples: int = DOT_SUBSAMPLES):
        if int(oversampling) != oversampling or oversampling < 1:
            raise ValueError(f"oversampling: must be an integer >= 1, got {oversampling}")
        self.n, self.p, self.o = int(n), int(p), (int(n) - int(p)) // 2
        self.dtype = np.dtype(dtype)
        cell = 1.0 / (q * oversampling)                          # lambda/D
        m = int(np.ceil(diameter / 2 / cell)) + 1
        local = np.arange(-m, m + 1) * cell                      # K = 2 m + 1 samples across, centred on the dot
        share = disk_share(local[None, :], local[:, None], diameter / 2, q * oversampling, subsamples)  # (K_y, K_x)
        self.iy, self.ix = np.nonzero(share > 0)                 # the dot's samples
        self.c = complex(np.exp(1j * theta) - 1)
        # W: the share times the sample's area, in cycles per pixel squared (1 lambda/D = 1 / (n / q) cycles/px)
        self.weights = share[self.iy, self.ix] * (cell * q / n) ** 2
        u = np.arange(self.n)                                    # the FFT model's phase origin: index 0
        fx, fy = (offset[0] + local) * q / n, (offset[1] + local) * q / n          # cycles per pixel
        self.ay = np.exp(-2j * np.pi * fy[:, None] * u[None, :])                  # (K, n), double precision
        self.ax = np.exp(-2j * np.pi * fx[:, None] * u[None, :])
        self.k = len(local)

    def woodbury(self) -> np.ndarray:
        """``(1 + C G)^-1 C`` over the dot's samples (``C = c W``, ``G = A A^H``), double precision."""
        gy, gx = self.ay @ self.ay.conj().T, self.ax @ self.ax.conj().T             # (K, K) each
        g = gy[np.ix_(self.iy, self.iy)] * gx[np.ix_(self.ix, self.ix)]              # A A^H on the dot's samples
        cw = self.c * self.weights
        return np.linalg.solve(np.eye(len(cw)) + cw[:, None] * g, np.diag(cw))

    def filters(self, xp=np) -> tuple["DotFilter", "DotFilter", "DotFilter"]:
        """``(U, U^-1, U^H)`` as :class:`DotFilter` on array module ``xp``."""
        d = self.dtype
        b = slice(self.o, self.o + self.p)
        box = (xp.asarray(self.ay[:, b].astype(d)), xp.asarray(self.ax[:, b].astype(d)))
        full = (xp.asarray(self.ay.astype(d)), xp.asarray(self.ax.astype(d)))
        idx = (xp.asarray(self.iy), xp.asarray(self.ix))
        forward = DotFilter(box, full, idx, xp.asarray((self.c * self.weights).astype(d)), self.o, xp)
        inverse = DotFilter(full, box, idx, xp.asarray(-self.woodbury().astype(d)), self.o, xp)
        adjoint = DotFilter(full, box, idx, xp.asarray((np.conj(self.c) * self.weights).astype(d)), self.o, xp)
        return forward, inverse, adjoint


class DotFilter:
    """One of ``U``, ``U^-1``, ``U^H``: the identity plus ``A_out^H K A_in`` over the dot's samples.

    ``K`` is a diagonal (a vector: ``c W`` or ``conj(c) W``) or a matrix (the Woodbury solve, negated).
    :meth:`forward` takes a pupil box to the detector, :meth:`backward` a detector field to the box; both
    have the signatures of :class:`~pipeline.optics.separable.SeparableFilter`'s (the ``fft`` is unused).
    """

    def __init__(self, a_in, a_out, idx, k, o: int, xp):
        self.a_in, self.idx, self.k, self.o, self.xp = a_in, idx, k, o, xp
        by, bx = a_out
        self.out_y, self.out_x = xp.ascontiguousarray(by.conj().T), xp.ascontiguousarray(bx.conj())   # A_out^H

    def _low(self, x, out=None):
        """``A_out^H K A_in x`` for fields ``x`` (..., M, M) on ``a_in``'s grid: (..., M', M') on ``a_out``'s
        (into ``out`` where given)."""
        xp = self.xp
        ay, ax = self.a_in
        s = ay @ x @ ax.T                                        # (..., K, K): the spectrum on the dot's samples
        v = s[..., self.idx[0], self.idx[1]]                     # (..., D)
        v = v * self.k if self.k.ndim == 1 else v @ self.k.T
        t = xp.zeros(s.shape, s.dtype)
        t[..., self.idx[0], self.idx[1]] = v
        return self.xp.matmul(self.out_y @ t, self.out_x, out=out)

    def forward(self, fft, box, n: int, rows, out):
        """The detector field (..., n, n) of the pupil box ``box`` (..., p, p), into ``out``; ``rows`` unused
        but for ``box`` which may be its centre (as GS hands it)."""
        o, p = self.o, box.shape[-1]
        self._low(box, out=out)                                  # straight into the detector buffer
        out[..., o:o + p, o:o + p] += box
        return out

    def backward(self, fft, det, p: int, rows):
        """The centred (..., p, p) box of the filtered ``det`` (..., n, n): a view of ``rows`` ((..., p, n) work
        buffer)."""
        o = self.o
        centre = rows[..., o:o + p]
        centre[...] = self._low(det)
        centre += det[..., o:o + p, o:o + p]
        return centre


__all__ = ["DOT_OVERSAMPLING", "DotFilter", "DotLowPass"]
