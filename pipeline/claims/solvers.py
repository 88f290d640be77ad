"""The paper's claims of the ``solvers`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations


#: The paper has no solver beyond GS; its conclusion names what the others address.
PAPER = {"claims": "none: the paper's conclusion names GS's cost and noise propagation as its drawbacks and "
                   "points to noise-robust phase retrieval"}


#: No claim of the paper is judged on this study.
CLAIMS: tuple = ()


__all__ = ["CLAIMS", "PAPER"]
