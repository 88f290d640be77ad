"""The paper's claims of the ``broadband`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations

from pipeline import claims as C


#: What the paper reports for this study: the summary's ``paper`` block, and the claims' targets.
PAPER = {"z19": "limited impact of the broadband measurement", "plateau": "slightly above monochromatic"}


def _z19_small_effect(s):
    d = C.get(s, "z19_max_abs_diff_25")
    return C.banded(d, 0.05, 0.1), f"max |mono − broad| {C.fmt(d)} rad"


def _plateau_slightly_above(s):
    m, b = C.get(s, "plateau_error", "mono"), C.get(s, "plateau_error", "broad")
    if b < m:
        return C.NOT_REPRODUCED, f"broad {C.fmt(b)} below mono {C.fmt(m)}"
    return C.banded(b - m, 0.02, 0.05), f"broad {C.fmt(b)} vs mono {C.fmt(m)}"


CLAIMS = (
    C.Claim("broadband", "550–800 nm has a small effect on Z19's linearity", "small",
            "✔ max |mono − broad| ≤ 0.05 rad, ≈ ≤ 0.1 (|a| ≤ 1 rad, 25 it.)", _z19_small_effect),
    C.Claim("broadband", "the D/r0 = 4 plateau is slightly above the monochromatic one", "slightly above",
            "✔ above by ≤ 0.02 in ε, ≈ ≤ 0.05", _plateau_slightly_above),
)


__all__ = ["CLAIMS", "PAPER"]
