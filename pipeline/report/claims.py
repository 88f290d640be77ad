"""The paper's claims, each judged against a study's ``summary.json``.

A claim names the summary numbers it reads, states its tolerance in words
and computes its verdict from those numbers: nothing here is typed by hand
after a run. Verdicts:

- ``✔`` reproduced: within the tight tolerance;
- ``≈`` within tolerance: the looser one (or reproduced only at a reduced
  scale, e.g. 1000 iterations where the paper ran 4000);
- ``✘`` not reproduced;
- ``—`` not run: the study's summary, or the number the claim reads, is
  missing.

Tolerances are what a reader of the paper's figures can tell apart: one
grid step of the tested amplitudes, ±15 % on a ratio read off a log plot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

REPRODUCED, WITHIN, NOT_REPRODUCED, NOT_RUN = "✔", "≈", "✘", "—"
VERDICTS = {REPRODUCED: "reproduced", WITHIN: "within tolerance", NOT_REPRODUCED: "not reproduced",
            NOT_RUN: "not run"}


class Missing(LookupError):
    """A number a claim reads is not in the summary."""


@dataclass(frozen=True)
class Claim:
    """One claim of the paper.

    ``judge(summary)`` returns ``(verdict, ours)``: the verdict and our
    number(s) as text; it raises :class:`Missing` when the summary lacks a
    number it needs.
    """

    study: str
    claim: str
    paper: str
    tolerance: str
    judge: Callable[[dict], tuple[str, str]]


@dataclass(frozen=True)
class Row:
    """A judged claim."""

    study: str
    claim: str
    paper: str
    ours: str
    tolerance: str
    verdict: str


def get(summary: dict, *path) -> Any:
    """``summary[path[0]][path[1]]...``; :class:`Missing` names the path when a key is absent."""
    node = summary
    for key in path:
        if not isinstance(node, dict) or str(key) not in node or node[str(key)] is None:
            raise Missing("/".join(str(p) for p in path))
        node = node[str(key)]
    return node


def fmt(x, digits: int = 3) -> str:
    if x is None:
        return "none"
    if isinstance(x, (int,)) and not isinstance(x, bool):
        return str(x)
    x = float(x)
    return f"{x:.{digits}g}"


def banded(value: float, ok: float, near: float) -> str:
    """✔ when ``|value| <= ok``, ≈ when ``<= near``, ✘ otherwise (NaN: ✘)."""
    if not math.isfinite(value):
        return NOT_REPRODUCED
    return REPRODUCED if abs(value) <= ok else WITHIN if abs(value) <= near else NOT_REPRODUCED


def kendall_distance(ours: list, paper: list) -> int:
    """Adjacent swaps between two orderings of the same items (len + 1 if the items differ)."""
    if sorted(ours) != sorted(paper):
        return len(paper) + 1
    pos = {k: i for i, k in enumerate(ours)}
    p = [pos[k] for k in paper]
    return sum(1 for i in range(len(p)) for j in range(i + 1, len(p)) if p[i] > p[j])


# -- the judges, one per claim --------------------------------------------------------------------

def _plateau_d1(s):
    n = get(s, "iterations_to_plateau", "1")
    return (REPRODUCED if n <= 10 else WITHIN if n <= 25 else NOT_REPRODUCED), f"{n} iterations"


def _last_recorded(s, d):
    return max(int(k) for k in get(s, "error_gs", d))


def _plateau_d32(s):
    n, last = get(s, "iterations_to_plateau", "32"), _last_recorded(s, "32")
    still_falling = n >= last
    if n > 1000 or (still_falling and last > 1000):
        v = REPRODUCED
    elif still_falling and last == 1000:
        v = WITHIN   # still falling at the last recorded iteration, which is the paper's bound itself
    else:
        v = WITHIN if n >= 500 else NOT_REPRODUCED
    return v, f"plateau at {n} of {last} recorded" + (" (still falling)" if still_falling else "")


def _gs_beats_linear(s):
    first = get(s, "gs_below_linear_from_iteration")
    worst = max(first.values(), key=lambda x: math.inf if x is None else x)
    if worst is None:
        return NOT_REPRODUCED, "GS never below linear for D/r0 = " + ", ".join(k for k, v in first.items() if v is None)
    text = ", ".join(f"D/r0 {k}: {v}" for k, v in first.items())
    return (REPRODUCED if worst <= 5 else WITHIN if worst <= 10 else NOT_REPRODUCED), f"from iteration {text}"


def _gs_drops_at_1(s):
    ranges = {m: get(s, "linear_range", m, "gs") for m in get(s, "linear_range")}
    dev = max(abs(r - 1.0) for r in ranges.values())
    text = ", ".join(f"Z{m} {fmt(r)}" for m, r in ranges.items()) + " rad"
    return banded(dev, 0.25, 0.5), text


def _unwrap_extends(s):
    modes = list(get(s, "linear_range"))
    gain = [get(s, "linear_range", m, "gs_unwrap") > get(s, "linear_range", m, "gs") for m in modes]
    text = ", ".join(f"Z{m} {fmt(get(s, 'linear_range', m, 'gs'))} → {fmt(get(s, 'linear_range', m, 'gs_unwrap'))}"
                     for m in modes) + " rad"
    v = REPRODUCED if all(gain) else WITHIN if 2 * sum(gain) >= len(gain) else NOT_REPRODUCED
    return v, text


def _one_iteration_misses(s):
    g = get(s, "small_phase_gain_iter", "1")
    return (REPRODUCED if g <= 0.9 else NOT_REPRODUCED), f"slope {fmt(g)} after 1 iteration"


def _two_iterations_suffice(s):
    g = get(s, "small_phase_gain_iter", "2")
    return banded(g - 1.0, 0.1, 0.2), f"slope {fmt(g)} after 2 iterations"


def _ratio(path, target, ok=0.15, near=0.35, unit=""):
    def judge(s):
        r = get(s, *path)
        return banded(r / target - 1.0, ok, near), f"{fmt(r)}{unit}"
    return judge


def _amplitude(path, target, step=0.25):
    def judge(s):
        a = get(s, *path)
        return banded(a - target, step, 2 * step), f"{fmt(a)} rad"
    return judge


def _ordering(case, flux, key="ordering"):
    def judge(s):
        ours = list(get(s, key, case, flux))
        paper = list(get(s, "paper", "ordering", case, flux))
        d = kendall_distance(ours, paper)
        return (REPRODUCED if d == 0 else WITHIN if d == 1 else NOT_REPRODUCED), " < ".join(ours) + (
            f" at {fmt(get(s, 'flux', flux))} photons")
    return judge


def _linear_below_modulated(s):
    ne = get(s, "noise_error", "flat")
    flux = list(get(ne, "linear"))
    below = [get(ne, "linear", f) < get(ne, "modulated", f) for f in flux]
    v = REPRODUCED if all(below) else WITHIN if 2 * sum(below) > len(below) else NOT_REPRODUCED
    return v, f"linear < modulated at {sum(below)} of {len(below)} fluxes"


def _noise_to_low_orders(s):
    lo = get(s, "low_order_noise")
    g, u = get(lo, "gs", "fraction"), get(lo, "gs_unwrap", "fraction")
    v = REPRODUCED if u >= 2 * g else WITHIN if u > g else NOT_REPRODUCED
    return v, (f"Noll 2–11 hold {100 * u:.0f} % of the noise with unwrapping, {100 * g:.0f} % without "
               f"({fmt(get(lo, 'photons'))} photons)")


def _z19_small_effect(s):
    d = get(s, "z19_max_abs_diff_25")
    return banded(d, 0.05, 0.1), f"max |mono − broad| {fmt(d)} rad"


def _plateau_slightly_above(s):
    m, b = get(s, "plateau_error", "mono"), get(s, "plateau_error", "broad")
    if b < m:
        return NOT_REPRODUCED, f"broad {fmt(b)} below mono {fmt(m)}"
    return banded(b - m, 0.02, 0.05), f"broad {fmt(b)} vs mono {fmt(m)}"


def _fgs_1_vs_gs_last(s):
    d, last = get(s, "fgs_1_vs_gs_last", "32"), int(get(s, "last_iteration"))
    v = banded(max(d, 0.0), 0.0, 0.05)
    if v == REPRODUCED and last < 4000:
        v = WITHIN   # shown at the iterations this scale ran, not at the paper's 4000
    return v, f"ε_fGS(1) − ε_GS({last}) = {d:+.3f}"


def _loop_steps(s):
    n = get(s, "controllers", "gs", "steps_to_fitting_limit")
    r12 = get(s, "controllers", "gs", "residual_rms_12")
    return (REPRODUCED if n <= 12 else WITHIN if n <= 18 else NOT_REPRODUCED), (
        f"{fmt(n)} steps to the DM's fitting limit; {fmt(r12)} rad after 12")


def _gs_beats_linear_loop(s):
    g, lin = get(s, "controllers", "gs", "residual_rms_12"), get(s, "controllers", "linear", "residual_rms_12")
    return (REPRODUCED if g <= 0.5 * lin else WITHIN if g < lin else NOT_REPRODUCED), (
        f"after 12 steps GS {fmt(g)} rad, linear {fmt(lin)} rad")


def _linear_diverges(s):
    div = get(s, "linear_diverges")
    last = get(s, "last_step")
    r0, rl = get(s, "controllers", "linear", "residual_rms_0"), get(s, "controllers", "linear", "residual_rms_last")
    return (REPRODUCED if div else NOT_REPRODUCED), f"linear residual {fmt(r0)} → {fmt(rl)} rad in {last} steps"


def _fft_448_vs_424(s):
    a = get(s, "fft_ms", "424", "numpy", "complex128", "workers_1")
    b = get(s, "fft_ms", "448", "numpy", "complex128", "workers_1")
    r = a / b
    if r <= 1:
        return NOT_REPRODUCED, f"424² {fmt(a)} ms, 448² {fmt(b)} ms"
    return banded(r / (7.1 / 3.2) - 1.0, 0.3, 0.6), f"424² {fmt(a)} ms / 448² {fmt(b)} ms = {fmt(r)}×"


def _bench_image_matches(s):
    sets = get(s, "sets")
    res = {k: get(v, "image_residual") for k, v in sets.items() if "image_residual" in v}
    if not res:
        raise Missing("sets/*/image_residual")
    best = min(res.values())
    text = ", ".join(f"{k} {fmt(v)}" for k, v in res.items())
    return banded(best, 0.1, 0.2), f"image residual (relative L2): {text}"


def _bench_range(s):
    lr = get(s, "sets", "z19", "linear_range")
    g, lin = get(lr, "gs"), get(lr, "linear")
    return (REPRODUCED if g >= 2 * lin else WITHIN if g > lin else NOT_REPRODUCED), (
        f"Z19 range GS + unwrap {fmt(g)} rad, linear {fmt(lin)} rad")


def _bench_200_vs_2000(s):
    rows, worst = [], 0.0
    for name, v in get(s, "sets").items():
        it = v.get("error_gs_iter") or {}
        if "200" in it and "2000" in it:
            worst = max(worst, abs(it["200"] - it["2000"]))
            rows.append(f"{name} {fmt(it['200'])} vs {fmt(it['2000'])}")
    if not rows:
        raise Missing("sets/*/error_gs_iter/200,2000")
    return banded(worst, 0.02, 0.05), "ε at 200 vs 2000 it.: " + ", ".join(rows)


CLAIMS: dict[str, list[Claim]] = {
    "convergence": [
        Claim("convergence", "D/r0 = 1 plateaus within ~10 iterations", "≈ 10 iterations",
              "✔ ≤ 10, ≈ ≤ 25 (the next recorded iteration)", _plateau_d1),
        Claim("convergence", "D/r0 = 32 needs more than 1000 iterations", "> 1000 iterations",
              "✔ plateau beyond 1000 or still falling past it; ≈ still falling at 1000 or plateau ≥ 500",
              _plateau_d32),
        Claim("convergence", "GS beats the linear reconstructor after a few iterations, every D/r0",
              "a few iterations", "✔ ≤ 5, ≈ ≤ 10", _gs_beats_linear),
    ],
    "linearity": [
        Claim("linearity", "GS without unwrapping falls after ~1 rad rms (PtV > 2π)", "≈ 1 rad rms",
              "✔ every mode within ±0.25 rad, ≈ ±0.5 rad", _gs_drops_at_1),
        Claim("linearity", "unwrapping extends GS's linear range", "extends it",
              "✔ every mode, ≈ at least half of them", _unwrap_extends),
        Claim("linearity", "one iteration misses y = x near 0", "slope < 1",
              "✔ slope ≤ 0.9 at |a| ≤ 0.25 rad", _one_iteration_misses),
        Claim("linearity", "two iterations suffice at small phase", "slope ≈ 1 after 2 iterations",
              "✔ slope within ±0.1 of 1, ≈ ±0.2", _two_iterations_suffice),
    ],
    "dynamic_range": [
        Claim("dynamic_range", "GS + unwrap (25 it.) extends the linear nPWFS's 10 % range", "≈ 3×",
              "✔ within ±15 %, ≈ ±35 %", _ratio(("range_ratio_gs25_vs_linear",), 3.0, unit="×")),
        Claim("dynamic_range", "GS (25 it.) matches the 3 λ/D modulated PWFS up to", "1.5 rad rms",
              "✔ within one amplitude step (0.25 rad), ≈ two", _amplitude(("gs_matches_modulated_up_to", "25"), 1.5)),
        Claim("dynamic_range", "GS (200 it.) matches the 3 λ/D modulated PWFS up to", "2.3 rad rms",
              "✔ within one amplitude step (0.25 rad), ≈ two", _amplitude(("gs_matches_modulated_up_to", "200"), 2.3)),
    ],
    "photon_noise": [
        Claim("photon_noise", "flat wavefront, high flux: noise ordering", "linear < modulated < gs < gs_unwrap",
              "✔ the same order, ≈ one adjacent swap", _ordering("flat", "high_flux")),
        Claim("photon_noise", "flat wavefront, low flux: noise ordering", "linear < gs < modulated < gs_unwrap",
              "✔ the same order, ≈ one adjacent swap", _ordering("flat", "low_flux")),
        Claim("photon_noise", "flat wavefront, high flux: ordering of the error against the true phase "
              "(noise and each reconstructor's noise-free bias)", "linear < modulated < gs < gs_unwrap",
              "✔ the same order, ≈ one adjacent swap", _ordering("flat", "high_flux", "ordering_total")),
        Claim("photon_noise", "the linear nPWFS propagates less noise than the modulated PWFS", "at every flux",
              "✔ every flux, ≈ most", _linear_below_modulated),
        Claim("photon_noise", "unwrapping moves noise into the low orders", "modal plot at 8000 photons",
              "✔ Noll 2–11's share at least doubles, ≈ grows", _noise_to_low_orders),
    ],
    "broadband": [
        Claim("broadband", "550–800 nm has a small effect on Z19's linearity", "small",
              "✔ max |mono − broad| ≤ 0.05 rad, ≈ ≤ 0.1 (|a| ≤ 1 rad, 25 it.)", _z19_small_effect),
        Claim("broadband", "the D/r0 = 4 plateau is slightly above the monochromatic one", "slightly above",
              "✔ above by ≤ 0.02 in ε, ≈ ≤ 0.05", _plateau_slightly_above),
    ],
    "fgs": [
        Claim("fgs", "after 1 iteration f-GS's error is lower than GS's (D/r0 = 32)", "≈ 3× lower",
              "✔ ratio within ±15 %, ≈ ±35 %", _ratio(("first_iteration_ratio", "32"), 3.0, unit="×")),
        Claim("fgs", "GS after 4000 iterations is no better than f-GS after 1", "ε_fGS(1) ≤ ε_GS(4000)",
              "✔ difference ≤ 0 at 4000 it., ≈ ≤ 0.05 (or ≤ 0 at fewer iterations)", _fgs_1_vs_gs_last),
    ],
    "closed_loop": [
        Claim("closed_loop", "the GS loop corrects the D/r0 = 32 screen in 12 steps", "12 steps",
              "✔ at the DM's fitting limit (1.1×) within 12 steps, ≈ 18", _loop_steps),
        Claim("closed_loop", "GS corrects far better than the linear loop after 12 steps", "GS ≪ linear",
              "✔ GS residual ≤ half the linear one, ≈ below it", _gs_beats_linear_loop),
        Claim("closed_loop", "the linear (zonal) loop diverges", "diverges",
              "✔ median residual after the last step above the uncorrected one", _linear_diverges),
    ],
    "timing": [
        Claim("timing", "a 448² FFT is faster than a 424² one (numpy)", "7.1 / 3.2 ms = 2.2×",
              "✔ ratio within ±30 %, ≈ ±60 % (absolute times are the machine's)", _fft_448_vs_424),
    ],
    "bench_replay": [
        Claim("bench_replay", "the model calibrated from 4 pupil frames reproduces the measured images",
              "the simulated image of the reconstruction matches the measured one",
              "✔ best set's relative L2 ≤ 0.1, ≈ ≤ 0.2", _bench_image_matches),
        Claim("bench_replay", "GS's dynamic range is larger than the linear reconstructor's on the bench",
              "larger", "✔ at least 2× (Z19), ≈ larger", _bench_range),
        Claim("bench_replay", "200 and 2000 GS iterations give highly similar results on the bench",
              "highly similar", "✔ |Δε| ≤ 0.02 on every set, ≈ ≤ 0.05", _bench_200_vs_2000),
    ],
}


def judge(study: str, summary: dict | None) -> list[Row]:
    """Every claim of ``study`` judged on ``summary`` (None: the study was not run)."""
    rows = []
    for c in CLAIMS.get(study, []):
        if summary is None:
            verdict, ours = NOT_RUN, "not run"
        else:
            try:
                verdict, ours = c.judge(summary)
            except Missing as exc:
                verdict, ours = NOT_RUN, f"not in summary.json ({exc})"
        rows.append(Row(c.study, c.claim, c.paper, ours, c.tolerance, verdict))
    return rows
