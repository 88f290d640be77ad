"""The paper's claims of the ``dynamic_range`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations

from pipeline import claims as C


#: What the paper reports for this study: the summary's ``paper`` block, and the claims' targets.
PAPER = {"range_ratio": 3, "gs_matches_modulated_up_to": {"25": 1.5, "200": 2.3}}


_UP_TO = PAPER["gs_matches_modulated_up_to"]


CLAIMS = (
    C.Claim("dynamic_range", "GS + unwrap (25 it.) extends the linear nPWFS's 10 % range", "≈ 3×",
            "✔ within ±15 %, ≈ ±35 %", C.ratio(("range_ratio_gs25_vs_linear",), PAPER["range_ratio"], unit="×")),
    C.Claim("dynamic_range", "GS (25 it.) matches the 3 λ/D modulated PWFS up to", "1.5 rad rms",
            "✔ within one amplitude step (0.25 rad), ≈ two",
            C.amplitude_within(("gs_matches_modulated_up_to", "25"), _UP_TO["25"])),
    C.Claim("dynamic_range", "GS (200 it.) matches the 3 λ/D modulated PWFS up to", "2.3 rad rms",
            "✔ within one amplitude step (0.25 rad), ≈ two",
            C.amplitude_within(("gs_matches_modulated_up_to", "200"), _UP_TO["200"])),
)


__all__ = ["CLAIMS", "PAPER"]
