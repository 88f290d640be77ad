"""The paper's claims of the ``timing`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations

from pipeline import claims as C


PAPER = {"fft_ms": {"424": {"numpy": 7.1}, "448": {"numpy": 3.2}, "212": {"fftw": 0.64}},
         "machine": "SEAL control computer"}


def _fft_448_vs_424(s):
    a = C.get(s, "fft_ms", "424", "numpy", "complex128", "workers_1")
    b = C.get(s, "fft_ms", "448", "numpy", "complex128", "workers_1")
    r = a / b
    if r <= 1:
        return C.NOT_REPRODUCED, f"424² {C.fmt(a)} ms, 448² {C.fmt(b)} ms"
    return C.banded(r / (PAPER["fft_ms"]["424"]["numpy"] / PAPER["fft_ms"]["448"]["numpy"]) - 1.0, 0.3, 0.6), f"424² {C.fmt(a)} ms / 448² {C.fmt(b)} ms = {C.fmt(r)}×"


CLAIMS = (
    C.Claim("timing", "a 448² FFT is faster than a 424² one (numpy)", "7.1 / 3.2 ms = 2.2×",
            "✔ ratio within ±30 %, ≈ ±60 % (absolute times are the machine's)", _fft_448_vs_424),
)


__all__ = ["CLAIMS", "PAPER"]
