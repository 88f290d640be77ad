"""The paper's claims of the ``sensors`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations


#: The paper has no claim about these sensors; its pyramid range ratio is shown beside our pyramid row.
PAPER = {"claims": "none: the paper applies GS to the nPWFS only and argues it holds for every Fourier-filtering "
                   "WFS", "pyramid_range_ratio_gs25_vs_linear": 3}


#: No claim of the paper is judged on this study.
CLAIMS: tuple = ()


__all__ = ["CLAIMS", "PAPER"]
