"""The paper's claims of the ``fgs`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations

from pipeline import claims as C


#: What the paper reports for this study: the summary's ``paper`` block, and the claims' targets.
PAPER = {"first_iteration_ratio": 3.0, "fgs_1_vs_gs_4000": "<= 0", "D_over_r0": 32}


def _fgs_1_vs_gs_last(s):
    d, last = C.get(s, "fgs_1_vs_gs_last", "32"), int(C.get(s, "last_iteration"))
    v = C.banded(max(d, 0.0), 0.0, 0.05)
    if v == C.REPRODUCED and last < 4000:
        v = C.WITHIN   # shown at the iterations this scale ran, not at the paper's 4000
    return v, f"ε_fGS(1) − ε_GS({last}) = {d:+.3f}"


CLAIMS = (
    C.Claim("fgs", "after 1 iteration f-GS's error is lower than GS's (D/r0 = 32)", "≈ 3× lower",
            "✔ ratio within ±15 %, ≈ ±35 %",
            C.ratio(("first_iteration_ratio", "32"), PAPER["first_iteration_ratio"], unit="×")),
    C.Claim("fgs", "GS after 4000 iterations is no better than f-GS after 1", "ε_fGS(1) ≤ ε_GS(4000)",
            "✔ difference ≤ 0 at 4000 it., ≈ ≤ 0.05 (or ≤ 0 at fewer iterations)", _fgs_1_vs_gs_last),
)


__all__ = ["CLAIMS", "PAPER"]
