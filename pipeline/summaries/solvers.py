"""The ``solvers`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import numpy as np

from pipeline.claims.solvers import PAPER
from pipeline.figures import solvers as figures
from pipeline.figures.common import FAILED, SOLVED, threshold_range


THRESHOLD = 0.10        # the 10 % range, as dynamic_range and sensors


STAGNATION = 0.05       # a screen stagnates where eps > max(2 x the best solver's, STAGNATION)


def summary(ds) -> dict:
    budgets = [int(b) for b in ds["budget"].values]
    photons = [float(p) for p in ds["photons"].values]
    out = {k: {} for k in ("median_error_interior", "range_interior", "stagnation_fraction", "budget_to_match_gs",
                           "noise_variance", "noise_ratio_to_linear", "noise_over_crb", "crb", "bias", "mean_cost",
                           "seconds_per_frame", "certificate")}
    for kind in ds["mask"].values.tolist():
        amps = figures.own_amplitudes(ds, kind)                       # the mask's own (study.mask_amplitudes)
        d = ds.sel(mask=kind, amplitude=amps)
        e = d["error_interior"]                                        # (solver, budget, amplitude, screen)
        solvers = d["solver"].values.tolist()
        ran = {name: run_budgets(d, name, budgets) for name in solvers}
        last_of = {name: at_largest(e.sel(solver=name), ran[name]) for name in solvers}
        best = np.minimum.reduce(list(last_of.values()))                   # per (amplitude, screen)
        # GS's median at its largest budget over the frames that ran it (study.reference_screens), which every
        # solver's medians are matched on
        ref = e.sel(solver="gs", budget=ran["gs"][-1]).values if "gs" in solvers else None
        on_ref = None if ref is None else np.isfinite(ref)
        gs_ref = None if ref is None else float(np.median(ref[on_ref]))
        for v in out:
            out[v][kind] = {}
        for name in solvers:
            es, own = e.sel(solver=name), ran[name]
            out["median_error_interior"][kind][name] = {
                str(b): {f"{a:g}": round(float(es.sel(budget=b, amplitude=a).median()), 4) for a in amps}
                for b in own}
            out["range_interior"][kind][name] = {
                str(b): threshold_range(amps, es.sel(budget=b).mean("screen").values, THRESHOLD) for b in own}
            last = last_of[name]
            stuck = (last > 2 * best) & (last > STAGNATION)
            out["stagnation_fraction"][kind][name] = round(float(stuck.mean()), 4)
            match = None
            if gs_ref is not None:
                for b in own:
                    v = es.sel(budget=b).values[on_ref]
                    if float(np.median(v)) <= gs_ref:
                        match = b
                        break
            out["budget_to_match_gs"][kind][name] = match
            nv = d["noise_variance"].sel(solver=name).values
            lin = d["noise_variance_linear"].values
            out["noise_variance"][kind][name] = {f"{p:g}": float(f"{v:.4g}") for p, v in zip(photons, nv)}
            out["noise_ratio_to_linear"][kind][name] = {
                f"{p:g}": (round(float(v / l), 3) if l > 0 else None) for p, v, l in zip(photons, nv, lin)}
            out["noise_over_crb"][kind][name] = _per_flux(photons, d["noise_over_crb"].sel(solver=name).values, 3)
            out["bias"][kind][name] = {f"{p:g}": float(f"{v:.4g}") for p, v in
                                      zip(photons, d["bias"].sel(solver=name).values)}
            out["mean_cost"][kind][name] = {str(b): round(float(d["cost"].sel(solver=name, budget=b).mean()), 2)
                                            for b in own}
            out["seconds_per_frame"][kind][name] = round(float(d["seconds"].sel(solver=name).median()), 4)
            out["certificate"][kind][name] = {str(b): verdicts(es.sel(budget=b).values,
                                                               d["stagnated"].sel(solver=name, budget=b).values)
                                              for b in own}
        out["noise_variance"][kind]["linear"] = {f"{p:g}": float(f"{v:.4g}") for p, v in
                                                 zip(photons, d["noise_variance_linear"].values)}
        out["bias"][kind]["linear"] = {f"{p:g}": float(f"{v:.4g}") for p, v in zip(photons, d["bias_linear"].values)}
        out["noise_over_crb"][kind]["linear"] = _per_flux(photons, d["noise_over_crb_linear"].values, 3)
        out["crb"][kind] = {f"{p:g}": float(f"{v:.4g}") for p, v in zip(photons, d["crb"].values)}
    out["definitions"] = {
        "budget": "iteration-equivalents: 4 FFTs of the model's length, one GS iteration; each solver's entries "
                  "hold the budgets it ran (the reference solvers every one, the largest on the first "
                  "study.reference_screens screens of each amplitude; the others all but the largest)",
        "median_error_interior": "median eps over screens on the eroded pupil, per budget and amplitude (rad rms)",
        "range_interior": f"largest amplitude (rad rms) up to which the mean interior eps over screens stays <= "
                          f"{THRESHOLD}, per budget",
        "stagnation_fraction": f"share of (amplitude, screen) cases whose interior eps at the largest budget the "
                               f"solver ran on the case exceeds twice the best solver's (each at its own) and "
                               f"{STAGNATION}",
        "budget_to_match_gs": "smallest budget whose median interior eps reaches GS's at its largest budget, both "
                              "over the cases that ran GS's largest (study.reference_screens; null: never)",
        "noise_variance": "rad^2 at each flux (photons per frame), summed over the modes; linear: the linear "
                          "reconstructor's",
        "noise_ratio_to_linear": "noise_variance over the linear reconstructor's at the same flux",
        "crb": "Cramér–Rao bound on noise_variance, rad^2 at each flux: the least an unbiased estimator reaches "
               "(the simulator's Fisher information at the noise part's screen)",
        "noise_over_crb": "noise_variance over crb at the same flux (below 1 only for a biased estimator: a prior, "
                          "an iteration count); linear: the linear reconstructor's",
        "bias": "rad rms over the modes of the mean over draws minus the truth, per flux",
        "seconds_per_frame": "median wall time of one frame's run to every budget it ran (this machine)",
        "certificate": f"per budget, how the certificate's verdicts follow the truth over every (amplitude, screen) "
                       f"that ran it: "
                       f"flagged (frames the certificate flags), failed (interior eps > {FAILED}), missed (failed "
                       f"and not flagged), solved (eps < {SOLVED}), false_flags (solved and flagged), worst (the "
                       f"largest interior eps)",
    }
    out["paper"] = PAPER
    return out


def run_budgets(d, name: str, budgets: list) -> list:
    """The budgets solver ``name`` ran in a mask's Dataset ``d``: those where it spent something."""
    cost = d["cost"].sel(solver=name)
    return [b for b in budgets if bool(np.isfinite(cost.sel(budget=b).values).any())]


def at_largest(e, ran: list) -> np.ndarray:
    """A solver's eps (budget, amplitude, screen) on each (amplitude, screen) frame at the largest budget it ran
    on that frame (``ran``: the budgets it ran on any): a reference solver runs the study's largest on the first
    ``study.reference_screens`` only."""
    out = e.sel(budget=ran[-1]).values.copy()
    for b in reversed(ran[:-1]):
        miss = np.isnan(out)
        out[miss] = e.sel(budget=b).values[miss]
    return out


def _per_flux(photons, values, digits: int) -> dict:
    return {f"{p:g}": (round(float(v), digits) if np.isfinite(v) else None) for p, v in zip(photons, values)}


def verdicts(error_interior: np.ndarray, stagnated: np.ndarray) -> dict:
    """How a set of frames' certificates follow their interior eps (counts; see the summary's definitions)."""
    e, flagged = np.asarray(error_interior, float).ravel(), np.asarray(stagnated, bool).ravel()
    ran = np.isfinite(e)                       # the frames that ran the budget (study.reference_screens)
    e, flagged = e[ran], flagged[ran]
    failed, solved = e > FAILED, e < SOLVED
    return {"frames": int(e.size), "flagged": int(flagged.sum()), "failed": int(failed.sum()),
            "missed": int((failed & ~flagged).sum()), "solved": int(solved.sum()),
            "false_flags": int((solved & flagged).sum()), "worst": round(float(np.max(e)), 4)}
