"""The fidelity experiments: committed sweeps that test why a claim is (not) reproduced.

Each is a Hydra config under ``conf/experiment/`` run as a multirun
(``python -m pipeline -m +experiment=<id>``) into
``results/experiments/<id>/multirun``, then collected into ``sweep.zarr``;
the report finds the collected sweep by its folder name and tabulates, for
every job, the numbers named here and the verdicts of the study's claims.
The conclusions are computed from those numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from pipeline.claims import Missing, get
from studies import REGISTRY


def _paper(study: str, *path):
    """A number the paper reports, from the study's declaration (``Study.paper``)."""
    return get(REGISTRY[study].paper, *path)


@dataclass(frozen=True)
class Experiment:
    """One experiment: a question, the sweep that answers it, the numbers to read per job."""

    id: str
    title: str
    question: str
    study: str
    metrics: list = field(default_factory=list)   # (label, path into summary.json)
    conclude: Callable[[list], str] | None = None  # [(point, summary)] -> one computed sentence

    @property
    def commands(self) -> list[str]:
        root = f"results/experiments/{self.id}"
        return [f"python -m pipeline -m +experiment={self.id}",
                f"python -m pipeline collect results_dir={root}/multirun"]


def value(summary: dict, path) -> float | None:
    try:
        v = get(summary, *path)
    except Missing:
        return None
    return v if isinstance(v, (int, float)) else None


def _best(jobs, path, target, label):
    """The job whose number is closest to the paper's ``target``."""
    scored = [(abs(v - target), p, v) for p, s in jobs if (v := value(s, path)) is not None]
    if not scored:
        return f"no job recorded {'/'.join(map(str, path))}"
    scored.sort(key=lambda t: t[0])
    _, p, v = scored[0]
    lo, hi = min(t[2] for t in scored), max(t[2] for t in scored)
    where = ", ".join(f"{k}={x}" for k, x in p.items())
    return (f"{label} ranges {lo:.3g}–{hi:.3g} over the sweep (paper {target:g}); closest: {v:.3g} at {where}")


def _fgs_first(jobs):
    median = _best(jobs, ("first_iteration_ratio", "32"), _paper("fgs", "first_iteration_ratio"),
                   "the median over screens of ε_GS(1)/ε_fGS(1)")
    tops = [v for _, s in jobs if (v := value(s, ("first_iteration_ratio_screens", "32", "max"))) is not None]
    if not tops:
        return median
    return median + f"; a single screen reaches up to {max(tops):.3g} (the paper's figure shows one screen)"


def _fgs_4000(jobs):
    d = [(p, v) for p, s in jobs if (v := value(s, ("fgs_1_vs_gs_last", "32"))) is not None]
    if not d:
        return "no job recorded fgs_1_vs_gs_last"
    worse = sum(1 for _, v in d if v > 0)
    return (f"ε_fGS(1) − ε_GS(last) = {', '.join(f'{v:+.3f}' for _, v in d)}: f-GS after 1 iteration is "
            + ("as good as GS after the last in every job" if worse == 0 else
               f"worse than GS after the last in {worse} of {len(d)} jobs"))


def _dynamic_range(jobs):
    ratio = _paper("dynamic_range", "range_ratio")
    text = _best(jobs, ("range_ratio_gs25_vs_linear",), ratio, "the GS(25)/linear 10 % range ratio")
    lin = [value(s, ("range", "linear")) for _, s in jobs]
    gs = [value(s, ("range", "gs_unwrap_25")) for _, s in jobs]
    if None in lin or None in gs or not lin:
        return text
    need = max(gs) / ratio   # the linear range the paper's ratio would imply, with our GS range
    at = [v for _, s in jobs if (v := _error_at(s, "linear", need)) is not None]
    text += f"; the linear range is {min(lin):g}–{max(lin):g} rad in every job"
    if at:
        text += (f"; a ratio of {ratio:g} with GS's {max(gs):g} rad needs a linear range of {need:.2g} rad, "
                 f"where the linear "
                 f"nPWFS's mean ε is {min(at):.2f}–{max(at):.2f} (threshold 0.10)")
    return text


def _error_at(summary, reconstructor, rms):
    """The mean ε at the tested level nearest ``rms``."""
    try:
        levels = get(summary, "mean_error", reconstructor)
    except Missing:
        return None
    key = min(levels, key=lambda k: abs(float(k) - rms))
    return levels[key]


def _photon(jobs):
    out = []
    for p, s in jobs:
        try:
            noise, total = get(s, "ordering", "flat", "high_flux"), get(s, "ordering_total", "flat", "high_flux")
        except Missing:
            continue
        out.append(f"{', '.join(f'{k}={x}' for k, x in p.items())}: noise {' < '.join(noise)}, "
                   f"noise + bias {' < '.join(total)}")
    if not out:
        return "no job recorded an ordering"
    return "flat, high flux: " + "; ".join(out) + " (paper: linear < modulated < gs < gs_unwrap)"


def _edge(jobs):
    rows = []
    for p, s in jobs:
        e, i = value(s, ("mean_error", "gs_unwrap_25", "0.05")), value(s, ("mean_error_interior", "gs_unwrap_25", "0.05"))
        if e is not None:
            rows.append((e, i, p))
    if not rows:
        return "no job recorded ε at 0.05 rad"
    rows.sort(key=lambda t: t[0])
    e, i, p = rows[0]
    return (f"lowest full-pupil ε at 0.05 rad rms: {e:.3g} (interior {i:.3g}) at "
            + ", ".join(f"{k}={x}" for k, x in p.items()) + "; all: "
            + "; ".join(f"{', '.join(f'{k}={x}' for k, x in q.items())}: {a:.3g} / {b:.3g}" for a, b, q in rows))


EXPERIMENTS: dict[str, Experiment] = {e.id: e for e in [
    Experiment(
        "a_fgs_first_iteration", "a. f-GS after one iteration",
        "The paper: after 1 iteration f-GS's error is ≈ 3× lower than GS's (D/r0 = 32); ours 1.6–1.9×. "
        "Does it depend on how an iteration is counted (ε after 1 and 2, and the first full loop), on the PSF "
        "camera's sampling, on the screens being projected on the 500 modes, or on wrapped vs unwrapped error?",
        "fgs",
        [("ε GS 1 it.", ("error", "32", "gs", "1")), ("ε f-GS 1 it.", ("error", "32", "fgs", "1")),
         ("ε GS 2 it.", ("error", "32", "gs", "2")), ("ε f-GS 2 it.", ("error", "32", "fgs", "2")),
         ("ratio 1 it.", ("first_iteration_ratio", "32")), ("ratio 2 it.", ("ratio_at", "32", "2")),
         ("ratio 1 it. interior", ("first_iteration_ratio_interior", "32")),
         ("ratio 1 it., one screen: min", ("first_iteration_ratio_screens", "32", "min")),
         ("max", ("first_iteration_ratio_screens", "32", "max"))],
        _fgs_first),
    Experiment(
        "b_gs_4000", "b. GS after 4000 iterations vs f-GS after 1",
        "The paper: GS after 4000 iterations is no better than f-GS after 1 (D/r0 = 32). Run both to 4000.",
        "fgs",
        [("ε GS 4000", ("error", "32", "gs", "4000")), ("ε f-GS 1", ("error", "32", "fgs", "1")),
         ("ε f-GS 4000", ("error", "32", "fgs", "4000")), ("ε_fGS(1) − ε_GS(4000)", ("fgs_1_vs_gs_last", "32"))],
        _fgs_4000),
    Experiment(
        "c_dynamic_range_im", "c. the dynamic-range ratio and the linear nPWFS's interaction matrix",
        "The paper: GS extends the linear range ≈ 3×; ours 5–7× because our linear nPWFS's 10 % range is "
        "0.25–0.3 rad. Is the paper's number consistent with an interaction matrix built on the model rather "
        "than on the measuring simulator, or with another push-pull amplitude?",
        "dynamic_range",
        [("linear range", ("range", "linear")), ("GS 25 range", ("range", "gs_unwrap_25")),
         ("ratio", ("range_ratio_gs25_vs_linear",)), ("linear ε at 0.25", ("mean_error", "linear", "0.25")),
         ("linear ε at 0.5", ("mean_error", "linear", "0.5")),
         ("modulated range", ("range", "modulated"))],
        _dynamic_range),
    Experiment(
        "d_photon_noise_high_flux", "d. photon noise at high flux",
        "The paper: at high flux GS without unwrapping propagates more noise than the linear and modulated "
        "sensors; ours ≈ linear. Does it depend on the number of GS iterations, or on the reference the error "
        "is taken against (the noise-free estimate: noise only; the true phase: noise and GS's own bias)?",
        "photon_noise",
        [("linear 1e8", ("noise_error", "flat", "linear", "1e+08")),
         ("modulated 1e8", ("noise_error", "flat", "modulated", "1e+08")),
         ("GS 1e8", ("noise_error", "flat", "gs", "1e+08")),
         ("GS + unwrap 1e8", ("noise_error", "flat", "gs_unwrap", "1e+08")),
         ("GS bias (flat)", ("bias_error", "flat", "gs")),
         ("GS noise + bias 1e8", ("total_error", "flat", "gs", "1e+08")),
         ("modulated noise + bias 1e8", ("total_error", "flat", "modulated", "1e+08"))],
        _photon),
    Experiment(
        "e_edge_floor", "e. the small-phase floor at the pupil edge",
        "GS keeps an absolute error floor at the pupil edge (ε ≈ 0.09 at 0.05 rad rms on 106 px). Does a "
        "reconstruction model that treats the edge as the simulator does (a grey pupil edge: each pixel's "
        "area fraction inside the 4× finer disk) lower it? ε full pupil / interior at 0.05, 0.1, 0.5, 1 rad.",
        "dynamic_range",
        [(f"ε {a} full", ("mean_error", "gs_unwrap_25", a)) for a in ("0.05", "0.1", "0.5", "1")]
        + [(f"ε {a} interior", ("mean_error_interior", "gs_unwrap_25", a)) for a in ("0.05", "0.1", "0.5", "1")],
        _edge),
]}
