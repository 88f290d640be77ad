"""The compiled loops of :class:`pipeline.kernels.NumbaKernels` (imported on first use: numba takes a second to load).

Arrays are (B, H, W) of any strides; an operand with one frame serves every
frame of ``x``. Loops over C-contiguous frames vectorise (no branch in the
inner loop but selects, no call into libm). ``cache=True``: compiled once per
machine into ``__pycache__``, loaded from there by every later process.
"""

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


@_jit
def _intensity(out, e, add):
    for b in range(e.shape[0]):
        eb, ob = e[b], out[b]
        for i in range(e.shape[1]):
            for j in range(e.shape[2]):
                re, im = eb[i, j].real, eb[i, j].imag
                if add:
                    ob[i, j] = (ob[i, j] + re * re) + im * im
                else:
                    ob[i, j] = re * re + im * im


@_jit
def _add_cross(out, a, e):
    # out += 2 Re(conj(a) e); one frame of a serves every frame of e (a flat wavefront's field).
    for b in range(e.shape[0]):
        ab, eb, ob = a[b if a.shape[0] > 1 else 0], e[b], out[b]
        for i in range(e.shape[1]):
            for j in range(e.shape[2]):
                t = ab[i, j].real * eb[i, j].real + ab[i, j].imag * eb[i, j].imag
                ob[i, j] += t + t


@_jit
def _fixup(xb, ab, sb, tiny):
    # The rare pixels _project and _project_on_support left: |x|² in float64, and 0 where |x| == 0.
    for i in range(xb.shape[0]):
        for j in range(xb.shape[1]):
            v = xb[i, j]
            on = sb[i if sb.shape[0] > 1 else 0, j if sb.shape[1] > 1 else 0]
            if on and v.real * v.real + v.imag * v.imag < tiny:
                re, im = np.float64(v.real), np.float64(v.imag)
                r2 = re * re + im * im
                w = ab[i, j] / np.sqrt(r2) if r2 > 0 else 0.0
                xb[i, j] = complex(re * w, im * w)


@_jit
def _project(x, a, tiny, one):
    # x <- a x / |x| in the field's precision, so that it vectorises. Where |x|² is below the
    # smallest normal (|x| < 1e-19 in complex64) x is left alone here and mended by _fixup.
    for b in range(x.shape[0]):
        ab, xb = a[b if a.shape[0] > 1 else 0], x[b]
        left = 0
        for i in range(x.shape[1]):
            for j in range(x.shape[2]):
                re, im = xb[i, j].real, xb[i, j].imag
                r2 = re * re + im * im
                ok = r2 >= tiny
                w = ab[i, j] / np.sqrt(r2 if ok else one) if ok else one
                left += not ok
                xb[i, j] = complex(re * w, im * w)
        if left:
            _fixup(xb, ab, np.ones((1, 1), np.bool_), tiny)


@_jit
def _project_on_support(x, a, s, tiny, one):
    # _project with a mask; kept apart: a broadcast all-true support read per pixel stopped the plain
    # loop from vectorising (0.16 -> 1.06 ms at 432²).
    for b in range(x.shape[0]):
        ab, sb, xb = a[b if a.shape[0] > 1 else 0], s[b if s.shape[0] > 1 else 0], x[b]
        left = 0
        for i in range(x.shape[1]):
            for j in range(x.shape[2]):
                re, im = xb[i, j].real, xb[i, j].imag
                r2 = re * re + im * im
                ok = r2 >= tiny or not sb[i, j]
                w = ab[i, j] / np.sqrt(r2 if ok else one) if ok and sb[i, j] else one
                left += not ok
                xb[i, j] = complex(re * w, im * w)
        if left:
            _fixup(xb, ab, sb, tiny)
