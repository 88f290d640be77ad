"""The paper's claims of the ``linearity`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations

from pipeline import claims as C


#: What the paper reports for this study: the summary's ``paper`` block, and the claims' targets.
PAPER = {
    "gs_without_unwrapping_drops_after_rad_rms": 1.0,
    "unwrapping_extends_the_range": True,
    "one_iteration_misses_y_equals_x_near_zero": True,
    "iterations_enough_at_small_phase": 2,
}


def _gs_drops_at_1(s):
    ranges = {m: C.get(s, "linear_range", m, "gs") for m in C.get(s, "linear_range")}
    dev = max(abs(r - 1.0) for r in ranges.values())
    text = ", ".join(f"Z{m} {C.fmt(r)}" for m, r in ranges.items()) + " rad"
    return C.banded(dev, 0.25, 0.5), text


def _unwrap_extends(s):
    modes = list(C.get(s, "linear_range"))
    gain = [C.get(s, "linear_range", m, "gs_unwrap") > C.get(s, "linear_range", m, "gs") for m in modes]
    text = ", ".join(f"Z{m} {C.fmt(C.get(s, 'linear_range', m, 'gs'))} → {C.fmt(C.get(s, 'linear_range', m, 'gs_unwrap'))}"
                     for m in modes) + " rad"
    v = C.REPRODUCED if all(gain) else C.WITHIN if 2 * sum(gain) >= len(gain) else C.NOT_REPRODUCED
    return v, text


def _one_iteration_misses(s):
    g = C.get(s, "small_phase_gain_iter", "1")
    return (C.REPRODUCED if g <= 0.9 else C.NOT_REPRODUCED), f"slope {C.fmt(g)} after 1 iteration"


def _two_iterations_suffice(s):
    g = C.get(s, "small_phase_gain_iter", "2")
    return C.banded(g - 1.0, 0.1, 0.2), f"slope {C.fmt(g)} after 2 iterations"


CLAIMS = (
    C.Claim("linearity", "GS without unwrapping falls after ~1 rad rms (PtV > 2π)", "≈ 1 rad rms",
            "✔ every mode within ±0.25 rad, ≈ ±0.5 rad", _gs_drops_at_1),
    C.Claim("linearity", "unwrapping extends GS's linear range", "extends it",
            "✔ every mode, ≈ at least half of them", _unwrap_extends),
    C.Claim("linearity", "one iteration misses y = x near 0", "slope < 1",
            "✔ slope ≤ 0.9 at |a| ≤ 0.25 rad", _one_iteration_misses),
    C.Claim("linearity", "two iterations suffice at small phase", "slope ≈ 1 after 2 iterations",
            "✔ slope within ±0.1 of 1, ≈ ±0.2", _two_iterations_suffice),
)


__all__ = ["CLAIMS", "PAPER"]
