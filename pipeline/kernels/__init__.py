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
