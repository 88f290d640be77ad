"""Two-dimensional FFTs over the last two axes, with one small backend interface.

All transforms are orthonormal (``norm="ortho"``), so a field's energy is the
same in the pupil, focal and detector planes. The backend is chosen once per
model: ``"scipy"`` (pocketfft, always available), ``"ducc0"`` and
``"mkl_fft"`` (optional; which is faster depends on the length and the CPU),
or ``"cupy"`` (cuFFT on a GPU: arrays then live on the device; CuPy is
imported only when asked for). ``"auto"`` takes, per FFT length, the entry of
a plan measured on this machine (:func:`time_backends`, :func:`fastest`),
else the first installed of ducc0, scipy.
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Mapping

import numpy as np
import scipy.fft

try:  # optional accelerators
    import ducc0.fft as _ducc_fft
except ImportError:  # pragma: no cover - depends on the environment
    _ducc_fft = None
try:
    from mkl_fft.interfaces import scipy_fft as _mkl_fft   # its `workers` sets MKL's threads per call
except ImportError:  # pragma: no cover - depends on the environment
    _mkl_fft = None

BACKENDS = ("auto", "scipy", "ducc0", "mkl_fft", "cupy")
FFT_SIZE_POLICIES = ("exact", "fast")


def available_backends() -> tuple[str, ...]:
    """Names of the CPU FFT backends that work in this environment."""
    return tuple(name for name, mod in (("scipy", scipy.fft), ("ducc0", _ducc_fft), ("mkl_fft", _mkl_fft))
                 if mod is not None)


def resolve_backend(backend, n: int) -> str:
    """The backend name for transforms of length ``n``.

    ``backend`` is a name of :data:`BACKENDS`, or a plan: a mapping from FFT
    length (int or str) to backend name, as :func:`fastest` returns. A length
    the plan does not hold gets ``"auto"``'s default.
    """
    if isinstance(backend, Mapping):
        return str(backend.get(str(int(n)), backend.get(int(n), "auto")))
    return backend


#: Pupil pixels across per FFT pixel that :func:`time_backends` prunes to (q = 4, the paper's sampling).
PUPIL_FRACTION = 0.25


def time_backends(lengths, backends=None, dtype=np.complex64, batch: int = 1, repeats: int = 5,
                  min_seconds: float = 0.05, pupil_fraction: float = PUPIL_FRACTION) -> dict:
    """Median wall time of the transforms of one GS iteration, per length and backend.

    What the models run, as they run it: a pruned forward transform of a
    zero-padded pupil (:meth:`FFT2.forward_padded`), a full inverse, a full
    forward, and a pruned inverse cropped to the pupil
    (:meth:`FFT2.inverse_cropped`) — a GS iteration's four, and the
    measurement's first two, through a 2-D mask — then the same iteration
    through a separable mask (the nominal pyramid's: :meth:`FFT2.filter_along`
    over the pupil's rows and every column, out and back). Timing the pruned
    transforms matters: a library's one-axis transforms can be much slower
    than its 2-D ones (mkl_fft's were 10x through ``fftn``).

    Parameters
    ----------
    lengths : iterable of int
        Square transform sizes ``n`` (arrays ``(batch, n, n)``).
    backends : sequence of str, optional
        CPU backends to time; default every installed one.
    dtype : numpy complex dtype
    batch : int
        Frames per call (1: the models run frame by frame).
    repeats : int
        Timed calls per length and backend; each call loops for at least
        ``min_seconds`` (s) so that small lengths are timed above the clock's noise.
    pupil_fraction : float
        Pupil pixels across per transform pixel (``1 / q``).

    Returns
    -------
    dict: ``{n: {backend: milliseconds per iteration's transforms}}``.
    """
    backends = available_backends() if backends is None else tuple(backends)
    rng = np.random.default_rng(0)
    out = {}
    for n in sorted({int(v) for v in lengths}):
        p = max(1, min(n, int(round(pupil_fraction * n))))
        box = (rng.normal(size=(batch, p, p)) + 1j * rng.normal(size=(batch, p, p))).astype(dtype)
        spectrum = np.exp(2j * np.pi * rng.random(n)).astype(dtype)
        kernel = np.fft.ifft(spectrum.astype(np.complex128)).astype(dtype)
        out[n] = {}
        for name in backends:
            fft = FFT2(name)
            work, rows = np.empty((batch, n, n), dtype), np.empty((batch, p, n), dtype)

            def iteration():
                fft.forward_padded(box, n, out=work, rows=rows)
                fft.forward(fft.inverse(work, out=work), out=work)
                fft.inverse_cropped(work, p, out=rows)
                # the separable pyramid's: the pupil rows' and every column's 1-D filter, out and back
                fft.filter_along(rows, -1, spectrum, kernel, out=rows)
                fft.filter_along(work, -2, spectrum[:, None], kernel, out=work)
                fft.filter_along(work, -2, spectrum[:, None], kernel, out=work)
                fft.filter_along(rows, -1, spectrum, kernel, out=rows)

            iteration()                                       # warm-up: plans, twiddles, pages
            times = []
            for _ in range(int(repeats)):
                k, t0 = 0, time.perf_counter()
                while True:
                    iteration()
                    k += 1
                    el = time.perf_counter() - t0
                    if el >= min_seconds:
                        break
                times.append(el / k)
            out[n][name] = 1e3 * float(np.median(times))
    return out


def fastest(timings: Mapping, prefer: str | None = None, margin: float = 0.1) -> dict:
    """The plan ``{str(n): backend}`` of the fastest backend per length.

    ``prefer`` (default: ``"auto"``'s default) keeps a length unless another
    backend is faster by more than ``margin`` (a fraction): timings within
    the machine's noise then give the same plan run after run.
    """
    plan = {}
    for n, per in timings.items():
        best = min(per, key=per.get)
        default = prefer if prefer is not None else _default_backend()
        if default in per and per[best] >= (1 - margin) * per[default]:
            best = default
        plan[str(int(n))] = best
    return plan


#: Environment variable naming the library ``auto`` uses where it does not time (short lengths, models
#: built without a plan): e.g. to run the test suite on each installed library in turn.
DEFAULT_ENV = "GS_NPWFS_FFT_DEFAULT"


def _default_backend() -> str:
    forced = os.environ.get(DEFAULT_ENV)
    if forced:
        if forced not in available_backends():
            raise ValueError(f"{DEFAULT_ENV}: {forced!r} is not an installed FFT library "
                             f"({', '.join(available_backends())})")
        return forced
    return "ducc0" if _ducc_fft is not None else "scipy"


def fft_length(n_pupil: int, q: float, policy: str = "exact") -> int:
    """FFT size for a pupil of ``n_pupil`` pixels at ``q`` pixels per lambda/D.

    ``exact`` is ``round(q * n_pupil)`` (424 for SEAL); ``fast`` is the next
    length >= that whose prime factors are 2, 3 and 5 (432 for SEAL), which
    raises the effective sampling to ``n_fft / n_pupil`` (4.075 for SEAL).
    """
    if policy not in FFT_SIZE_POLICIES:
        raise ValueError(f"fft_size: unknown policy {policy!r}; choose from {FFT_SIZE_POLICIES}")
    n = int(round(q * n_pupil))
    if policy == "fast":
        n = scipy.fft.next_fast_len(n, real=False)
        while any(f > 5 for f in _factors(n)):  # next_fast_len also admits 7 and 11
            n = scipy.fft.next_fast_len(n + 1, real=False)
    return n


def same_view(a, b) -> bool:
    """Whether two arrays (NumPy or CuPy) are the same view of the same memory."""
    def address(x):
        return x.__array_interface__["data"][0] if hasattr(x, "__array_interface__") else x.data.ptr
    return a.shape == b.shape and a.strides == b.strides and address(a) == address(b)


def _factors(n: int) -> list[int]:
    out, f = [], 2
    while f * f <= n:
        while n % f == 0:
            out.append(f)
            n //= f
        f += 1
    return out + ([n] if n > 1 else [])


def to_host(a, xp=np):
    """``a`` as a NumPy array: itself where the array module ``xp`` is NumPy, copied off the device otherwise."""
    return a if xp is np else xp.asnumpy(a)


class FFT2:
    """Orthonormal 2-D FFT over the last two axes, and its pruned variants.

    Parameters
    ----------
    backend : {"auto", "scipy", "ducc0", "mkl_fft", "cupy"}
        Library that does the transforms (resolve a plan first with
        :func:`resolve_backend`); ``"auto"`` is ducc0 where installed, else scipy.
    threads : int
        Threads per transform on the CPU (1 is best when one process runs per core).

    Attributes
    ----------
    xp : module
        The array namespace of the backend's arrays (numpy, or cupy).
    """

    def __init__(self, backend: str = "auto", threads: int = 1):
        if backend not in BACKENDS:
            raise ValueError(f"backend: unknown FFT backend {backend!r}; choose from {BACKENDS}")
        if backend == "ducc0" and _ducc_fft is None:
            raise ValueError("backend: 'ducc0' is not installed (pip install ducc0)")
        if backend == "mkl_fft" and _mkl_fft is None:
            raise ValueError("backend: 'mkl_fft' is not installed (pip install mkl_fft mkl-service)")
        if int(threads) != threads or threads < 1:
            raise ValueError(f"threads: must be an integer >= 1, got {threads}")
        if backend == "auto":
            backend = _default_backend()
        self.xp = np
        if backend == "cupy":
            try:
                self.xp = importlib.import_module("cupy")
            except ImportError as exc:
                raise ValueError("backend: 'cupy' is not installed (pip install cupy-cuda12x)") from exc
        self.backend = backend
        self.threads = int(threads)

    def forward(self, x, out=None):
        """Forward transform ``sum x exp(-2i pi k n / N) / N`` (per axis pair)."""
        return self._run(x, out, (-2, -1), True)

    def inverse(self, x, out=None):
        """Inverse transform, the exact inverse of :meth:`forward`."""
        return self._run(x, out, (-2, -1), False)

    def filter_along(self, x, axis: int, spectrum, kernel, out):
        """``F^-1 diag(spectrum) F`` along ``axis`` (a 1-D Fourier filter) of ``x``, into ``out`` (``x``: in place).

        ``spectrum`` broadcasts against ``x`` along ``axis`` (shape ``(n,)`` for -1, ``(n, 1)`` for -2);
        ``kernel`` (n,) is its circular-convolution kernel, ``numpy.fft.ifft(spectrum)``, which ducc0 applies
        in one pass per line (its ``convolve_axis``: transform, product and inverse while the line is in
        cache, 25 % faster than the three passes at 424); the other libraries run the three.
        """
        if self.backend == "ducc0":
            return _ducc_fft.convolve_axis(x, out, axis % x.ndim, kernel, nthreads=self.threads)
        y = self._run(x, out, (axis,), True)
        y *= spectrum
        return self._run(y, y, (axis,), False)

    def forward_padded(self, box, n: int, out, rows):
        """Forward transform of ``box`` (..., p, p) zero-padded, centred, to (..., n, n).

        Only the ``p`` non-zero rows are transformed along x, then every column
        along y: ``(n + p) / (2 n)`` of a full transform's work (0.625 for q = 4).
        ``rows`` is a (..., p, n) work buffer (overwritten; ``box`` may be its centre).
        """
        p = box.shape[-1]
        o = (n - p) // 2
        centre = rows[..., o:o + p]
        if not same_view(box, centre):          # GS hands the box in place: nothing to copy then
            centre[...] = box
        rows[..., :o] = 0
        rows[..., o + p:] = 0
        out[..., :o, :] = 0
        out[..., o + p:, :] = 0
        self._run(rows, out[..., o:o + p, :], (-1,), True)     # the rows' transforms land in out
        return self._run(out, out, (-2,), True)

    def inverse_cropped(self, x, p: int, out):
        """The centred (..., p, p) crop of the inverse transform of ``x`` (..., n, n).

        Every column is transformed along y, then only the ``p`` kept rows
        along x. ``x`` is overwritten; ``out`` is a (..., p, n) work buffer.
        Returns a (..., p, p) view of ``out``.
        """
        n = x.shape[-1]
        o = (n - p) // 2
        x = self._run(x, x, (-2,), False)
        out = self._run(x[..., o:o + p, :], out, (-1,), False)   # the kept rows, straight into out
        return out[..., o:o + p]

    def _run(self, x, out, axes, forward):
        if self.backend == "ducc0":
            # inorm=1 divides by sqrt(n) of each transformed axis: orthonormal.
            return _ducc_fft.c2c(x, axes=axes, forward=forward, inorm=1, out=out, nthreads=self.threads)
        if self.backend == "mkl_fft":
            return self._mkl(x, out, axes, forward)
        if self.backend == "cupy":
            f = self.xp.fft.fftn if forward else self.xp.fft.ifftn
            res = f(x, axes=axes, norm="ortho")
        else:
            f = scipy.fft.fftn if forward else scipy.fft.ifftn
            res = f(x, axes=axes, norm="ortho", workers=self.threads, overwrite_x=out is x)
        if out is not None and res is not out:
            out[...] = res
            return out
        return res


    def _mkl(self, x, out, axes, forward):
        # One (H, W) frame at a time, a single axis through fft() rather than fftn(): mkl_fft 2.3's
        # fftn over a stack, or over one axis, takes a path 10x slower at 432² (and its norm="ortho"
        # on a stack divides by the stack's size too); per frame its "ortho" is right.
        if out is None:
            out = x.copy()
        elif out is not x:
            out[...] = x
        frames = out.reshape((-1,) + out.shape[-2:])
        if not np.shares_memory(frames, out):       # a strided out that only a copy can reshape
            res = self._mkl(np.ascontiguousarray(out), None, axes, forward)
            out[...] = res
            return out
        if len(axes) == 2:
            f = _mkl_fft.fft2 if forward else _mkl_fft.ifft2
            kw = {"axes": axes}
        else:
            f = _mkl_fft.fft if forward else _mkl_fft.ifft
            kw = {"axis": axes[0]}
        for frame in frames:
            res = f(frame, norm="ortho", workers=self.threads, overwrite_x=True, **kw)
            if res is not frame:
                frame[...] = res
        return out
