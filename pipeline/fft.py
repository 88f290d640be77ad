"""Two-dimensional FFTs over the last two axes, with one small backend interface.

All transforms are orthonormal (``norm="ortho"``), so a field's energy is the
same in the pupil, focal and detector planes. The backend is chosen once per
model: ``"scipy"`` (pocketfft, always available), ``"ducc0"`` (faster where
installed; ``"auto"`` takes it when it imports) or ``"cupy"`` (cuFFT on a
GPU: arrays then live on the device; CuPy is imported only when asked for).
"""

from __future__ import annotations

import importlib

import numpy as np
import scipy.fft

try:  # optional accelerator
    import ducc0.fft as _ducc_fft
except ImportError:  # pragma: no cover - depends on the environment
    _ducc_fft = None

BACKENDS = ("auto", "scipy", "ducc0", "cupy")
FFT_SIZE_POLICIES = ("exact", "fast")


def available_backends() -> tuple[str, ...]:
    """Names of the CPU FFT backends that work in this environment."""
    return ("scipy", "ducc0") if _ducc_fft is not None else ("scipy",)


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
    backend : {"auto", "scipy", "ducc0", "cupy"}
        Library that does the transforms.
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
        if int(threads) != threads or threads < 1:
            raise ValueError(f"threads: must be an integer >= 1, got {threads}")
        if backend == "auto":
            backend = "ducc0" if _ducc_fft is not None else "scipy"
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

