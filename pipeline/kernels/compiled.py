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


@_jit
def _modulus_reflect(x, lo, hi, y, r):
    # y = x clip(|x|, lo, hi) / |x| (0 where |x| == 0), r = 2 y - x: RAAR's modulus step, one pass.
    for b in range(x.shape[0]):
        xb, yb, rb = x[b], y[b], r[b]
        lb, hb = lo[b if lo.shape[0] > 1 else 0], hi[b if hi.shape[0] > 1 else 0]
        for i in range(x.shape[1]):
            for j in range(x.shape[2]):
                v = xb[i, j]
                m = np.sqrt(np.float64(v.real) * v.real + np.float64(v.imag) * v.imag)
                t = min(max(m, np.float64(lb[i, j])), np.float64(hb[i, j]))
                w = t / m if m > 0 else 0.0
                yv = complex(v.real * w, v.imag * w)
                yb[i, j] = yv
                rb[i, j] = 2 * yv - v


@_jit
def _relax(x, p, y, beta, gamma):
    # x = beta (x + p) + gamma y, gamma = 1 - 2 beta.
    for b in range(x.shape[0]):
        xb, pb, yb = x[b], p[b if p.shape[0] > 1 else 0], y[b]
        for i in range(x.shape[1]):
            for j in range(x.shape[2]):
                xb[i, j] = beta * (xb[i, j] + pb[i, j]) + gamma * yb[i, j]


@_jit
def _amplitude_residual(e, a, work, tiny):
    # work <- (|e| - a)^2, e <- e (1 - a / |e|), 0 where |e|² < tiny; |e| in e's precision (the loop vectorises:
    # the cost is summed by the caller, in float64).
    for b in range(e.shape[0]):
        eb, ab, wb = e[b], a[b if a.shape[0] > 1 else 0], work[b]
        for i in range(e.shape[1]):
            for j in range(e.shape[2]):
                re, im = eb[i, j].real, eb[i, j].imag
                r2 = re * re + im * im
                ok = r2 >= tiny
                m = np.sqrt(r2)
                d = m - ab[i, j]
                wb[i, j] = d * d
                w = d / (m if ok else tiny) if ok else d * 0
                eb[i, j] = complex(re * w, im * w)


@_jit
def _amplitude_residual_on_support(e, a, s, work, tiny):
    # The same on the measured pixels s; 0 elsewhere.
    for b in range(e.shape[0]):
        eb, ab, sb, wb = e[b], a[b if a.shape[0] > 1 else 0], s[b if s.shape[0] > 1 else 0], work[b]
        for i in range(e.shape[1]):
            for j in range(e.shape[2]):
                re, im = eb[i, j].real, eb[i, j].imag
                r2 = re * re + im * im
                on = sb[i, j]
                ok = (r2 >= tiny) and on
                m = np.sqrt(r2)
                d = (m - ab[i, j]) if on else m * 0
                wb[i, j] = d * d
                w = d / (m if ok else tiny) if ok else d * 0
                eb[i, j] = complex(re * w, im * w)


@_jit
def _poisson_residual(e, ns, k, s, sup, excess, ratio):
    # With mu = k |e|^2 + s on sup: excess <- mu - ns, ratio <- ns / mu (1 where ns == 0 or off sup: its log is 0),
    # e <- 2 k (1 - ns / mu) e (0 off sup). The caller adds up excess + ns log(ratio): NumPy's log is vectorised.
    for b in range(e.shape[0]):
        eb, nb, xb, rb = e[b], ns[b if ns.shape[0] > 1 else 0], excess[b], ratio[b]
        sb = sup[b if sup.shape[0] > 1 else 0]
        for i in range(e.shape[1]):
            for j in range(e.shape[2]):
                on = sb[i if sb.shape[0] > 1 else 0, j if sb.shape[1] > 1 else 0]
                re, im = eb[i, j].real, eb[i, j].imag
                mu = max(k * (np.float64(re) * re + np.float64(im) * im) + s, 1e-30)
                n = nb[i, j]
                q = n / mu
                xb[i, j] = mu - n if on else 0.0
                rb[i, j] = q if (on and n > 0) else 1.0
                g = 2 * k * (1.0 - q) if on else 0.0
                eb[i, j] = complex(re * g, im * g)
