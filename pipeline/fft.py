"""Two-dimensional FFTs over the last two axes, with one small backend interface.

All transforms are orthonormal (``norm="ortho"``), so a field's energy is the
same in the pupil, focal and detector planes. The backend is chosen once per
model: ``"scipy"`` (pocketfft, always available) or ``"ducc0"`` (faster where
installed); ``"auto"`` takes ducc0 when it imports.
"""

from __future__ import annotations

import numpy as np
import scipy.fft

try:  # optional accelerator
    import ducc0.fft as _ducc_fft
except ImportError:  # pragma: no cover - depends on the environment
    _ducc_fft = None

BACKENDS = ("auto", "scipy", "ducc0")


def available_backends() -> tuple[str, ...]:
    """Names of the FFT backends that work in this environment."""
    return ("scipy", "ducc0") if _ducc_fft is not None else ("scipy",)


class FFT2:
    """Orthonormal 2-D FFT over the last two axes.

    Parameters
    ----------
    backend : {"auto", "scipy", "ducc0"}
        Library that does the transforms.
    threads : int
        Threads per transform (1 is best when one process runs per core).
    """

    def __init__(self, backend: str = "auto", threads: int = 1):
        if backend not in BACKENDS:
            raise ValueError(f"backend: unknown FFT backend {backend!r}; choose from {BACKENDS}")
        if backend == "ducc0" and _ducc_fft is None:
            raise ValueError("backend: 'ducc0' is not installed (pip install ducc0)")
        if int(threads) < 1:
            raise ValueError(f"threads: must be >= 1, got {threads}")
        if backend == "auto":
            backend = "ducc0" if _ducc_fft is not None else "scipy"
        self.backend = backend
        self.threads = int(threads)

    def forward(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Forward transform ``sum x exp(-2i pi k n / N) / N`` (per axis pair)."""
        return self._run(x, out, forward=True)

    def inverse(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Inverse transform, the exact inverse of :meth:`forward`."""
        return self._run(x, out, forward=False)

    def _run(self, x, out, forward):
        if self.backend == "ducc0":
            # inorm=1 divides by sqrt(N_total) of the transformed axes: orthonormal.
            return _ducc_fft.c2c(x, axes=(-2, -1), forward=forward, inorm=1,
                                 out=out, nthreads=self.threads)
        f = scipy.fft.fft2 if forward else scipy.fft.ifft2
        res = f(x, norm="ortho", workers=self.threads, overwrite_x=out is x)
        if out is not None and res is not out:
            out[...] = res
            return out
        return res
