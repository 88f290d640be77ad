"""HCIpy, imported on first use (it takes ~2 s) and told to leave MKL alone.

HCIpy calls ``mkl_fft`` first where it is installed, with an ``overwrite_x``
keyword that mkl_fft 2 rejects: every call then warns and falls back. Our
own FFTs use mkl_fft through :mod:`pipeline.fft`; HCIpy's (phase screens,
Zernike modes) are not on any hot path, so they go to scipy.
"""

from __future__ import annotations


def hcipy():
    """The ``hcipy`` module, configured for this package."""
    import hcipy as _hcipy
    from hcipy.config import Configuration

    fft = Configuration().fourier.fft
    fft.method = [m for m in fft.method if m != "mkl"]
    return _hcipy
