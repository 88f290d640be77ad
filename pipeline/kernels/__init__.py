"""The elementwise steps between FFTs, fused: one pass over the arrays each, compiled with numba.

Between its FFTs a GS iteration multiplies by the focal mask (twice) and
replaces amplitudes (detector, pupil, and the apex for f-GS); a measurement
multiplies by the mask and takes ``|E|**2`` (the modulated pyramid adds it up
over its modulation points; its derivative at a flat wavefront adds
``2 Re(conj(E0) dE)``). In NumPy each amplitude replacement
``x <- a x / |x|`` is four passes over the arrays (abs, maximum, divide,
multiply) and a temporary, and ``|E|**2`` three; here each is one loop that
reads its inputs once and writes in place. The mask products are not here:
NumPy's in-place product is one pass at memory speed already (a compiled
loop was no faster), so the callers keep it. ``|x|`` is computed in the
field's precision (``sqrt(re² + im²)``, so that the loop vectorises; pixels
with ``|x|²`` below the smallest normal are redone in float64), where NumPy
scales by the larger component: the two paths agree to the last bits of the
field's precision, not bit for bit (tests compare them against the array's
scale).

Two implementations of one interface, chosen by name (:func:`kernels`):
``"numba"`` (``pip install numba``, the ``fast`` extra) and ``"numpy"``, the
reference and the fallback. ``"auto"`` is numba where it imports, unless the
environment variable :data:`KERNELS_ENV` names one. Arrays are (..., H, W)
views of any strides that reshape to frames without a copy, complex64 with
float32 or complex128 with float64.
"""

from __future__ import annotations

import importlib
import importlib.util
import os

import numpy as np

#: numba is imported with the compiled loops, on first use (it takes about a second to import).
_HAVE_NUMBA = importlib.util.find_spec("numba") is not None

NAMES = ("auto", "numba", "numpy")

#: Environment variable that makes ``auto`` take another implementation (e.g. ``numpy``, to run
#: the test suite on the reference path).
KERNELS_ENV = "GS_NPWFS_KERNELS"


class NumpyKernels:
    """The reference: NumPy ufuncs in place, ``work`` a real buffer of ``x``'s shape."""

    name = "numpy"

    @staticmethod
    def intensity(out, e):
        """``out <- |e|**2`` (real ``out``): ``re * re + im * im``."""
        np.multiply(e.real, e.real, out=out)
        out += e.imag * e.imag

    @staticmethod
    def add_intensity(out, e):
        """``out <- out + |e|**2``, added as ``(out + re * re) + im * im``."""
        out += e.real * e.real
        out += e.imag * e.imag

    @staticmethod
    def add_cross(out, a, e):
        """``out <- out + 2 Re(conj(a) e)`` (real ``out``; ``a`` one frame or as many as ``e``)."""
        out += 2 * (a.real * e.real + a.imag * e.imag)

    @staticmethod
    def project(x, amplitude, work):
        """In place: ``x <- amplitude * x / |x|`` (0 where ``|x| == 0``)."""
        np.abs(x, out=work)
        np.maximum(work, np.finfo(work.dtype).tiny, out=work)
        np.divide(amplitude, work, out=work)
        x *= work

    @staticmethod
    def project_on_support(x, amplitude, support, work):
        """In place: ``x <- amplitude * x / |x|`` where ``support`` (bool), ``x`` unchanged elsewhere."""
        np.abs(x, out=work)
        np.maximum(work, np.finfo(work.dtype).tiny, out=work)
        np.divide(amplitude, work, out=work)
        np.copyto(work, 1, where=~support)
        x *= work

    @staticmethod
    def modulus_reflect(x, lo, hi, y, r):
        """``y <- x clip(|x|, lo, hi) / |x|`` (0 where ``|x| == 0``) and ``r <- 2 y - x``: RAAR's modulus step.

        ``lo == hi == a`` is GS's projection onto the measured modulus; ``lo < hi``
        a band around it (a noise tolerance); ``lo = 0, hi = inf`` leaves a pixel free.
        """
        m = np.abs(x)
        t = np.clip(m, lo, hi)
        np.divide(t, np.maximum(m, np.finfo(m.dtype).tiny), out=t)
        t[m == 0] = 0
        np.multiply(x, t, out=y)
        np.multiply(y, 2, out=r)
        r -= x

    @staticmethod
    def relax(x, p, y, beta):
        """``x <- beta (x + p) + (1 - 2 beta) y``: RAAR's combination step (``beta`` a scalar)."""
        x += p
        x *= beta
        x += (1 - 2 * beta) * y

    @staticmethod
    def amplitude_residual(e, a, support=None, work=None):
        """``1/2 sum (|e| - a)**2`` over ``support`` (float64 sum), and ``e <- e (1 - a / |e|)`` there, 0 elsewhere
        and where ``|e|**2`` is below the smallest normal: the amplitude cost and its residual field."""
        r2 = e.real * e.real + e.imag * e.imag
        m = np.sqrt(r2)
        d = m - a
        if support is not None:
            d = d * support
        cost = 0.5 * float(np.sum(d * d, dtype=np.float64))
        ok = r2 >= np.finfo(m.dtype).tiny
        e *= np.divide(d, m, out=np.zeros_like(d), where=ok)
        return cost

    @staticmethod
    def poisson_residual(e, ns, k, s, support=None, work=None):
        """The Poisson deviance of counts ``ns - s`` under ``mu = k |e|**2`` (both shifted by ``s``), summed in
        float64 over ``support``, and ``e <- 2 k (1 - ns / (mu + s)) e`` there, 0 elsewhere."""
        mu = np.maximum(k * (e.real.astype(np.float64) ** 2 + e.imag.astype(np.float64) ** 2) + s, 1e-30)
        on = np.ones(e.shape, bool) if support is None else np.broadcast_to(support, e.shape)
        q = ns / mu
        ratio = np.where(on & (ns > 0), q, 1.0)
        dev = float(np.sum(np.where(on, mu - ns, 0.0))) + float(np.dot(np.broadcast_to(ns, e.shape).ravel(),
                                                                        np.log(ratio).ravel()))
        e *= np.where(on, 2 * k * (1.0 - q), 0.0).astype(e.real.dtype)
        return dev

def _frames(a):
    """``a`` as a (B, H, W) view (never a copy: the kernels write in place)."""
    if a.ndim == 3:
        return a
    if a.ndim == 2:
        return a[None]
    v = a.view()
    v.shape = (-1,) + a.shape[-2:]     # raises where only a copy would do
    return v


_LOOPS = []


def _compiled():
    if not _LOOPS:
        _LOOPS.append(importlib.import_module("pipeline.kernels.compiled"))
    return _LOOPS[0]


def _constants(x):
    rd = x.real.dtype.type
    return rd(np.finfo(rd).tiny), rd(1)


class NumbaKernels:
    """The same steps as compiled loops (each array read once, nothing allocated)."""

    name = "numba"

    @staticmethod
    def intensity(out, e):
        """``out <- |e|**2``."""
        _compiled()._intensity(_frames(out), _frames(e), False)

    @staticmethod
    def add_intensity(out, e):
        """``out <- out + |e|**2``."""
        _compiled()._intensity(_frames(out), _frames(e), True)

    @staticmethod
    def add_cross(out, a, e):
        """``out <- out + 2 Re(conj(a) e)``."""
        _compiled()._add_cross(_frames(out), _frames(a), _frames(e))

    @staticmethod
    def project(x, amplitude, work=None):
        """In place: ``x <- amplitude * x / |x|`` (0 where ``|x| == 0``); ``work`` is not needed."""
        _compiled()._project(_frames(x), _frames(amplitude), *_constants(x))

    @staticmethod
    def project_on_support(x, amplitude, support, work=None):
        """In place: ``x <- amplitude * x / |x|`` where ``support``, ``x`` unchanged elsewhere."""
        _compiled()._project_on_support(_frames(x), _frames(amplitude), _frames(support), *_constants(x))

    @staticmethod
    def modulus_reflect(x, lo, hi, y, r):
        """``y <- x clip(|x|, lo, hi) / |x|``, ``r <- 2 y - x`` in one pass."""
        _compiled()._modulus_reflect(_frames(x), _frames(lo), _frames(hi), _frames(y), _frames(r))

    @staticmethod
    def relax(x, p, y, beta):
        """``x <- beta (x + p) + (1 - 2 beta) y`` in one pass."""
        rd = x.real.dtype.type
        _compiled()._relax(_frames(x), _frames(p), _frames(y), rd(beta), rd(1 - 2 * beta))

    @staticmethod
    def amplitude_residual(e, a, support=None, work=None):
        """The amplitude cost and its residual field in one pass (see :class:`NumpyKernels`); ``work`` a real
        buffer of ``e``'s shape and precision (allocated if not given)."""
        tiny = _constants(e)[0]
        work = np.empty(e.shape, e.real.dtype) if work is None else work
        if support is None:
            _compiled()._amplitude_residual(_frames(e), _frames(a), _frames(work), tiny)
        else:
            _compiled()._amplitude_residual_on_support(_frames(e), _frames(a), _frames(support), _frames(work), tiny)
        return 0.5 * float(np.sum(work, dtype=np.float64))

    @staticmethod
    def poisson_residual(e, ns, k, s, support=None, work=None):
        """The Poisson deviance and its residual field in one pass (see :class:`NumpyKernels`); ``work`` a pair
        of float64 buffers of ``e``'s shape (allocated if not given)."""
        sup = np.ones((1, 1, 1), np.bool_) if support is None else _frames(support)
        excess, ratio = (np.empty(e.shape), np.empty(e.shape)) if work is None else work
        _compiled()._poisson_residual(_frames(e), _frames(ns), float(k), float(s), sup, _frames(excess), _frames(ratio))
        np.log(ratio, out=ratio)
        return float(np.sum(excess)) + float(np.dot(np.broadcast_to(ns, ratio.shape).ravel(), ratio.ravel()))


def available() -> tuple[str, ...]:
    """Implementations that work here (``numpy`` always)."""
    return ("numba", "numpy") if _HAVE_NUMBA else ("numpy",)


def kernels(name: str = "auto"):
    """The implementation called ``name`` (one of :data:`NAMES`).

    Raises
    ------
    ValueError
        ``name`` unknown, or ``numba`` asked for where it is not installed.
    """
    if name not in NAMES:
        raise ValueError(f"kernels: unknown GS kernels {name!r}; choose from {NAMES}")
    if name == "auto":
        forced = os.environ.get(KERNELS_ENV)
        if forced:
            if forced not in available():
                raise ValueError(f"{KERNELS_ENV}: {forced!r} is not available here ({', '.join(available())})")
            name = forced
        else:
            name = available()[0]
    if name == "numba" and not _HAVE_NUMBA:
        raise ValueError("kernels: 'numba' is not installed (pip install numba)")
    return NumbaKernels if name == "numba" else NumpyKernels


__all__ = ["KERNELS_ENV", "NAMES", "NumbaKernels", "NumpyKernels", "available", "kernels"]
