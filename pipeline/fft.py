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


def time_backends(lengths, backends=None, dtype=np.complex64, batch: int = 1, repeats: int = 5,
                  min_seconds: float = 0.05) -> dict:
    """Median wall time of one forward + inverse transform pair, per length and backend.

    Parameters
    ----------
    lengths : iterable of int
        Square transform sizes ``n`` (arrays ``(batch, n, n)``).
    backends : sequence of str, optional
        CPU backends to time; default every installed one.
    dtype : numpy complex dtype
    batch : int
        Frames per call (the stacked case is what the models run).
    repeats : int
        Timed calls per length and backend; each call loops for at least
        ``min_seconds`` (s) so that small lengths are timed above the clock's noise.

    Returns
    -------
    dict: ``{n: {backend: milliseconds per pair}}``.
    """
    backends = available_backends() if backends is None else tuple(backends)
    rng = np.random.default_rng(0)
    out = {}
    for n in sorted({int(v) for v in lengths}):
        x = (rng.normal(size=(batch, n, n)) + 1j * rng.normal(size=(batch, n, n))).astype(dtype)
        out[n] = {}
        for name in backends:
            fft, work = FFT2(name), x.copy()
            fft.inverse(fft.forward(work, out=work), out=work)      # warm-up: plans, twiddles, pages
            times = []
            for _ in range(int(repeats)):
                k, t0 = 0, time.perf_counter()
                while True:
                    fft.inverse(fft.forward(work, out=work), out=work)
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


def _factors(n: int) -> list[int]:
    out, f = [], 2
    while f * f <= n:
        while n % f == 0:
            out.append(f)
            n //= f
        f += 1
    return out + ([n] if n > 1 else [])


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

    def forward_padded(self, box, n: int, out, rows):
        """Forward transform of ``box`` (..., p, p) zero-padded, centred, to (..., n, n).

        Only the ``p`` non-zero rows are transformed along x, then every column
        along y: ``(n + p) / (2 n)`` of a full transform's work (0.625 for q = 4).
        ``rows`` is a (..., p, n) work buffer (overwritten; ``box`` may be its centre).
        """
        p = box.shape[-1]
        o = (n - p) // 2
        rows[..., o:o + p] = box
        rows[..., :o] = 0
        rows[..., o + p:] = 0
        rows = self._run(rows, rows, (-1,), True)
        out[..., :o, :] = 0
        out[..., o + p:, :] = 0
        out[..., o:o + p, :] = rows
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
        out[...] = x[..., o:o + p, :]
        out = self._run(out, out, (-1,), False)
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
        # mkl_fft's norm="ortho" on a stacked (B, ...) input has divided by sqrt(B N^2), not
        # sqrt(N^2) (mkl_fft 2.x): take its unnormalised transforms and scale here.
        n = 1
        for a in axes:
            n *= x.shape[a]
        if forward:
            res = _mkl_fft.fftn(x, axes=axes, workers=self.threads)
            scale = 1 / np.sqrt(n)
        else:
            res = _mkl_fft.ifftn(x, axes=axes, workers=self.threads)   # divides by n
            scale = np.sqrt(n)
        if out is None:
            out = res
        elif res is not out:
            out[...] = res
        out *= out.real.dtype.type(scale)
        return out
