"""The paper's claims of the ``closed_loop_dynamic`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations


#: What the paper says of a loop on moving turbulence: a suggestion and an estimate, no measured claim.
PAPER = {"iterations": "the number of GS iterations could be reduced once in the residual phases regime",
         "cost": "a few iterations within a millisecond (FFTW, 212 px; cuFFT an order of magnitude further) would "
                 "open the path to closed-loop operation"}


#: No claim of the paper is judged on this study.
CLAIMS: tuple = ()


__all__ = ["CLAIMS", "PAPER"]
