"""The paper's claims of the ``closed_loop`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations

from pipeline import claims as C


#: What the paper reports for this study: the summary's ``paper`` block, and the claims' targets.
PAPER = {"gs": "corrects the D/r0 = 32 screen in 12 steps (25 iterations + unwrap)",
    "linear": "diverges after a few tens of steps"}


def _loop_steps(s):
    n = C.get(s, "controllers", "gs", "steps_to_fitting_limit")
    r12 = C.get(s, "controllers", "gs", "residual_rms_12")
    return (C.REPRODUCED if n <= 12 else C.WITHIN if n <= 18 else C.NOT_REPRODUCED), (
        f"{C.fmt(n)} steps to the DM's fitting limit; {C.fmt(r12)} rad after 12")


def _gs_beats_linear_loop(s):
    g, lin = C.get(s, "controllers", "gs", "residual_rms_12"), C.get(s, "controllers", "linear", "residual_rms_12")
    return (C.REPRODUCED if g <= 0.5 * lin else C.WITHIN if g < lin else C.NOT_REPRODUCED), (
        f"after 12 steps GS {C.fmt(g)} rad, linear {C.fmt(lin)} rad")


def _linear_diverges(s):
    div = C.get(s, "linear_diverges")
    last = C.get(s, "last_step")
    r0, rl = C.get(s, "controllers", "linear", "residual_rms_0"), C.get(s, "controllers", "linear", "residual_rms_last")
    cal = s.get("calibration") or {}
    stroke, ph = cal.get("dm_stroke_rad"), cal.get("im_photons")
    setup = (f"stroke ±{C.fmt(stroke)} rad" if stroke is not None else "unlimited stroke") + ", " + (
        f"matrix at {ph:.0e} ph × {cal.get('im_frames')} frames" if ph is not None else "noise-free matrix")
    when = s.get("linear_steps_to_divergence")
    after = f", above it from step {when}" if when is not None else ""
    return (C.REPRODUCED if div else C.NOT_REPRODUCED), (
        f"linear residual {C.fmt(r0)} → {C.fmt(rl)} rad in {last} steps{after} ({setup})")


CLAIMS = (
    C.Claim("closed_loop", "the GS loop corrects the D/r0 = 32 screen in 12 steps", "12 steps",
            "✔ at the DM's fitting limit (1.1×) within 12 steps, ≈ 18", _loop_steps),
    C.Claim("closed_loop", "GS corrects far better than the linear loop after 12 steps", "GS ≪ linear",
            "✔ GS residual ≤ half the linear one, ≈ below it", _gs_beats_linear_loop),
    C.Claim("closed_loop", "the linear (zonal) loop diverges", "diverges",
            "✔ median residual after the last step above the uncorrected one", _linear_diverges),
)


__all__ = ["CLAIMS", "PAPER"]
