"""A Fourier filter that is one outer product, ``m = m_y m_x^T``, applied as two 1-D filters.

The nominal 4-sided pyramid's mask is one (its phase is a function of ``fx`` plus one of ``fy``, ridge pixels
included, with or without an apex offset: :func:`pipeline.optics.mask.separable_factors`), so its propagation
``U X = F^-1 (m . F X)`` factorises as ``U_y X U_x^T`` with ``U_x = F^-1 diag(m_x) F`` along the rows and
``U_y`` along the columns. From a ``P x P`` pupil box zero-padded to ``N x N``: the box's ``P`` rows are
filtered along x, then every column along y (``2 (N + P)`` 1-D transforms, against ``3 N + P`` for the pruned
2-D forward transform, the mask and the inverse), and back the other way, keeping the box. Pure: arrays in,
arrays out, on the plan's array module.
"""

from __future__ import annotations

import numpy as np

from pipeline.fft import same_view
from pipeline.optics.mask import separable_factors


class SeparableFilter:
    """The two 1-D filters of a rank-1 mask field, each as its spectrum (broadcastable along its axis) and its
    circular-convolution kernel (:meth:`pipeline.fft.FFT2.filter_along`).

    Build it with :meth:`of`, which returns None for a field that is not one outer product.
    """

    def __init__(self, m_y: np.ndarray, m_x: np.ndarray, dtype, xp=np):
        self.y = (xp.asarray(m_y.reshape(-1, 1).astype(dtype)), xp.asarray(_kernel(m_y, dtype)))
        self.x = (xp.asarray(m_x.reshape(-1).astype(dtype)), xp.asarray(_kernel(m_x, dtype)))

    @classmethod
    def of(cls, field: np.ndarray, dtype=None, xp=np) -> "SeparableFilter | None":
        factors = separable_factors(np.asarray(field))
        if factors is None:
            return None
        return cls(*factors, np.asarray(field).dtype if dtype is None else dtype, xp)

    def forward(self, fft, box, n: int, rows, out):
        """The detector field (..., n, n) of the pupil box ``box`` (..., p, p) zero-padded, centred, into ``out``.

        ``rows`` is a (..., p, n) work buffer (overwritten; ``box`` may be its centre, as GS hands it).
        """
        p = box.shape[-1]
        o = (n - p) // 2
        centre = rows[..., o:o + p]
        if not same_view(box, centre):
            centre[...] = box
        rows[..., :o] = 0
        rows[..., o + p:] = 0
        fft.filter_along(rows, -1, *self.x, out=out[..., o:o + p, :])   # U_x on the pupil's rows
        out[..., :o, :] = 0
        out[..., o + p:, :] = 0
        return fft.filter_along(out, -2, *self.y, out=out)               # U_y on every column

    def backward(self, fft, det, p: int, rows):
        """The centred (..., p, p) box of the filtered ``det`` (..., n, n): a view of ``rows`` ((..., p, n) work
        buffer). ``det`` is overwritten."""
        n = det.shape[-1]
        o = (n - p) // 2
        fft.filter_along(det, -2, *self.y, out=det)         # every column, of which the box's rows are kept
        return fft.filter_along(det[..., o:o + p, :], -1, *self.x, out=rows)[..., o:o + p]


def _kernel(spectrum: np.ndarray, dtype) -> np.ndarray:
    """The circular-convolution kernel of a 1-D filter's spectrum (FFT order), in the fields' precision."""
    return np.fft.ifft(np.asarray(spectrum, np.complex128).reshape(-1)).astype(dtype)


__all__ = ["SeparableFilter"]
