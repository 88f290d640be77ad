"""The paper's claims of the ``convergence`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations

import math

from pipeline import claims as C


#: What the paper reports for this study: the summary's ``paper`` block, and the claims' targets.
PAPER = {
    "iterations_to_plateau": {"1": 10, "32": "> 1000"},
    "gs_beats_linear_after_a_few_iterations": True,
}


def _plateau_d1(s):
    n = C.get(s, "iterations_to_plateau", "1")
    return (C.REPRODUCED if n <= 10 else C.WITHIN if n <= 25 else C.NOT_REPRODUCED), f"{n} iterations"


def _last_recorded(s, d):
    return max(int(k) for k in C.get(s, "error_gs", d))


def _plateau_d32(s):
    n, last = C.get(s, "iterations_to_plateau", "32"), _last_recorded(s, "32")
    still_falling = n >= last
    if n > 1000 or (still_falling and last > 1000):
        v = C.REPRODUCED
    elif still_falling and last == 1000:
        v = C.WITHIN   # still falling at the last recorded iteration, which is the paper's bound itself
    else:
        v = C.WITHIN if n >= 500 else C.NOT_REPRODUCED
    return v, f"plateau at {n} of {last} recorded" + (" (still falling)" if still_falling else "")


def _gs_beats_linear(s):
    first = C.get(s, "gs_below_linear_from_iteration")
    worst = max(first.values(), key=lambda x: math.inf if x is None else x)
    if worst is None:
        return C.NOT_REPRODUCED, "GS never below linear for D/r0 = " + ", ".join(k for k, v in first.items() if v is None)
    text = ", ".join(f"D/r0 {k}: {v}" for k, v in first.items())
    return (C.REPRODUCED if worst <= 5 else C.WITHIN if worst <= 10 else C.NOT_REPRODUCED), f"from iteration {text}"


CLAIMS = (
    C.Claim("convergence", "D/r0 = 1 plateaus within ~10 iterations", "≈ 10 iterations",
            "✔ ≤ 10, ≈ ≤ 25 (the next recorded iteration)", _plateau_d1),
    C.Claim("convergence", "D/r0 = 32 needs more than 1000 iterations", "> 1000 iterations",
            "✔ plateau beyond 1000 or still falling past it; ≈ still falling at 1000 or plateau ≥ 500",
            _plateau_d32),
    C.Claim("convergence", "GS beats the linear reconstructor after a few iterations, every D/r0",
            "a few iterations", "✔ ≤ 5, ≈ ≤ 10", _gs_beats_linear),
)


__all__ = ["CLAIMS", "PAPER"]
