"""The paper's claims of the ``bench_replay`` study, judged on its summary, and what the paper reports for it.

``PAPER`` is the summary's ``paper`` block and the claims' targets; each claim's judge reads the summary
alone (:mod:`pipeline.claims`).
"""

from __future__ import annotations

from pipeline import claims as C


#: What the paper reports for this study: the summary's ``paper`` block, and the claims' targets.
PAPER = {"model_from": "4 pupil frames (tip/tilt)",
    "simulated_image_of_the_reconstruction_matches_the_measured_one": True,
    "gs_dynamic_range_larger_than_linear_on_the_bench": True,
    "gs_200_and_2000_iterations_highly_similar_on_the_bench": True}


def _bench_image_matches(s):
    sets = C.get(s, "sets")
    res = {k: C.get(v, "image_residual") for k, v in sets.items() if "image_residual" in v}
    if not res:
        raise C.Missing("sets/*/image_residual")
    best = min(res.values())
    text = ", ".join(f"{k} {C.fmt(v)}" for k, v in res.items())
    return C.banded(best, 0.1, 0.2), f"image residual (relative L2): {text}"


def _bench_range(s):
    lr = C.get(s, "sets", "z19", "linear_range")
    g, lin = C.get(lr, "gs"), C.get(lr, "linear")
    return C.at_least_twice(g, lin, "sets/z19/linear_range"), (
        f"Z19 range GS + unwrap {C.fmt(g)} rad, linear {C.fmt(lin)} rad")


def _bench_200_vs_2000(s):
    rows, worst = [], 0.0
    for name, v in C.get(s, "sets").items():
        it = v.get("error_gs_iter") or {}
        if "200" in it and "2000" in it:
            worst = max(worst, abs(it["200"] - it["2000"]))
            rows.append(f"{name} {C.fmt(it['200'])} vs {C.fmt(it['2000'])}")
    if not rows:
        raise C.Missing("sets/*/error_gs_iter/200,2000")
    return C.banded(worst, 0.02, 0.05), "ε at 200 vs 2000 it.: " + ", ".join(rows)


def _pyramid_only(judge):
    """The paper's bench is a 4-sided pyramid's: another sensor's recording does not judge its claims."""
    def on_a_pyramid(s):
        sensor = s.get("sensor", "pyramid")
        if sensor != "pyramid":
            return C.NOT_RUN, f"the recording is a {sensor}'s (the paper's claims are a 4-sided pyramid's)"
        return judge(s)
    return on_a_pyramid


CLAIMS = (
    C.Claim("bench_replay", "the model calibrated from 4 pupil frames reproduces the measured images",
            "the simulated image of the reconstruction matches the measured one",
            "✔ best set's relative L2 ≤ 0.1, ≈ ≤ 0.2", _pyramid_only(_bench_image_matches)),
    C.Claim("bench_replay", "GS's dynamic range is larger than the linear reconstructor's on the bench",
            "larger", "✔ at least 2× (Z19), ≈ larger", _pyramid_only(_bench_range)),
    C.Claim("bench_replay", "200 and 2000 GS iterations give highly similar results on the bench",
            "highly similar", "✔ |Δε| ≤ 0.02 on every set, ≈ ≤ 0.05", _pyramid_only(_bench_200_vs_2000)),
)


__all__ = ["CLAIMS", "PAPER"]
