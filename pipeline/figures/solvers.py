"""Figures of the solvers study: error against budget, range against budget, noise against flux, per mask."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.figures.common import FAILED, SOLVED, plt, save, threshold_range

LABELS = {"gs": "GS (the paper's)", "gs_qn": "GS + L-BFGS", "raar": "RAAR", "ml": "Poisson MAP (modal)",
          "linear": "linear"}
MASK_LABELS = {"pyramid": "4-sided pyramid", "pyramid3": "3-sided pyramid", "zernike": "Zernike WFS"}
THRESHOLD = 0.10


def _style(k):
    return {"color": f"C{k}", "marker": "o", "ms": 3}


def own_amplitudes(ds, mask: str):
    """The amplitudes (rad rms) ``mask`` was measured at: its own list (``study.mask_amplitudes``) within the
    store's ``amplitude`` coordinate, the union of every mask's (the others' cases are NaN)."""
    e = ds["error_interior"].sel(mask=mask)
    return ds["amplitude"].values[e.notnull().any([d for d in e.dims if d != "amplitude"]).values]


def make(ds, folder: Path) -> list[Path]:
    masks = ds["mask"].values.tolist()
    solvers = ds["solver"].values.tolist()
    budgets = ds["budget"].values
    own = {m: own_amplitudes(ds, m) for m in masks}
    n_col = max(len(a) for a in own.values())
    paths = []

    # eps against budget: one panel per mask (rows) and each of its amplitudes (columns), median over screens.
    fig, axes = plt.subplots(len(masks), n_col, figsize=(2.6 * n_col, 2.4 * len(masks)), squeeze=False,
                             sharex=True, sharey=True)
    for r, m in enumerate(masks):
        for c in range(len(own[m]), n_col):
            axes[r, c].set_visible(False)
        for c, a in enumerate(own[m]):
            ax = axes[r, c]
            for k, s in enumerate(solvers):
                e = ds["error_interior"].sel(mask=m, solver=s, amplitude=a)
                ax.plot(budgets, e.median("screen").values, label=LABELS.get(s, s), **_style(k))
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.axhline(THRESHOLD, color="0.6", lw=0.8, ls=":")
            ax.grid(alpha=0.3, which="both")
            ax.set_title(f"{a:g} rad rms", fontsize=9)
            if c == 0:
                ax.set_ylabel(f"{MASK_LABELS.get(m, m)}\nmedian ε (interior)", fontsize=8)
            if r == len(masks) - 1 or c >= len(own[masks[r + 1]]):
                ax.set_xlabel("budget (iteration-equivalents)", fontsize=8)
    axes[0, len(own[masks[0]]) - 1].legend(fontsize=7)
    fig.tight_layout()
    paths += save(fig, folder, "solvers_error")

    # 10 % range (interior) against budget.
    fig, axes = plt.subplots(1, len(masks), figsize=(3.6 * len(masks), 3.2), squeeze=False, sharey=True)
    for ax, m in zip(axes[0], masks):
        for k, s in enumerate(solvers):
            mean = ds["error_interior"].sel(mask=m, solver=s, amplitude=own[m]).mean("screen")  # (budget, amp.)
            ran = [b for b in budgets if np.isfinite(mean.sel(budget=b).values).any()]   # the budgets it ran
            rng = [threshold_range(own[m], mean.sel(budget=b).values, THRESHOLD) for b in ran]
            ax.plot(ran, rng, label=LABELS.get(s, s), **_style(k))
        ax.set_xscale("log")
        ax.set_title(MASK_LABELS.get(m, m), fontsize=9)
        ax.set_xlabel("budget (iteration-equivalents)")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(f"{THRESHOLD:.0%} range, interior (rad rms)")
    axes[0, -1].legend(fontsize=7)
    fig.tight_layout()
    paths += save(fig, folder, "solvers_range")

    # Noise against flux.
    photons = ds["photons"].values
    fig, axes = plt.subplots(1, len(masks), figsize=(3.6 * len(masks), 3.2), squeeze=False, sharey=True)
    for ax, m in zip(axes[0], masks):
        for k, s in enumerate(solvers):
            ax.plot(photons, ds["noise_variance"].sel(mask=m, solver=s).values, label=LABELS.get(s, s), **_style(k))
        ax.plot(photons, ds["noise_variance_linear"].sel(mask=m).values, "k--", label=LABELS["linear"])
        if "crb" in ds:
            ax.plot(photons, ds["crb"].sel(mask=m).values, "k:", label="Cramér–Rao bound")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(MASK_LABELS.get(m, m), fontsize=9)
        ax.set_xlabel("photons per frame")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("modal noise variance (rad²)")
    axes[0, -1].legend(fontsize=7)
    fig.tight_layout()
    paths += save(fig, folder, "solvers_noise")
    return paths


def report_table(summary: dict) -> list:
    """The report's tables: per mask and solver, median interior eps at each budget it ran, range, stagnation,
    noise over the Cramér–Rao bound; then :func:`which_solver`."""
    budgets = sorted({int(b) for by in summary["median_error_interior"].values() for per_b in by.values()
                      for b in per_b})
    fluxes = sorted({f for m in summary["noise_ratio_to_linear"].values() for r in m.values() for f in r}, key=float)
    to_crb = summary.get("noise_over_crb", {})
    header = (["mask", "solver"] + [f"median ε (interior) at {b}" for b in budgets]
              + ["10 % range at its largest budget", "stagnation", "budget to match GS",
                 "flagged / missed / false at its largest budget"]
              + [f"noise / CRB at {f} photons" for f in fluxes])

    def crb_cells(kind, name):
        r = to_crb.get(kind, {}).get(name, {})
        return ["—" if r.get(f) is None else f"{r[f]:.3g}×" for f in fluxes]

    rows = []
    for kind, by in summary["median_error_interior"].items():
        for name, per_b in by.items():
            med = ["—" if str(b) not in per_b else f"{np.median(list(per_b[str(b)].values())):.3g}" for b in budgets]
            last = max(per_b, key=int)
            match = summary["budget_to_match_gs"][kind][name]
            rows.append([kind, name] + med
                        + [f"{summary['range_interior'][kind][name][last]:g}",
                           f"{summary['stagnation_fraction'][kind][name]:.2%}", "—" if match is None else str(match),
                           _verdict_cell(summary.get("certificate", {}).get(kind, {}).get(name, {}).get(last))]
                        + crb_cells(kind, name))
        rows.append([kind, "linear"] + ["—"] * (len(budgets) + 4) + crb_cells(kind, "linear"))
    note = ("No claim is judged: the paper has no solver beyond its GS. The certificate's column counts, at the "
            f"solver's largest budget, the frames it flags, the failed frames (interior ε > {FAILED}) it does not "
            f"flag, and the solved ones (ε < {SOLVED}) it flags. Budgets are iteration-equivalents (4 FFTs of the "
            "model's length = one GS iteration), so a row compares solvers at equal cost; only the reference "
            "solvers (study.reference_solvers, GS) run the largest (—: not run). The ε shown is the median over "
            "amplitudes of each amplitude's median over screens; 'budget to match GS' is the first budget whose "
            "median over every case reaches GS's at its largest budget; noise / CRB is the modal noise variance "
            "over the Cramér–Rao bound at the same flux (screen of study.noise_rms or the mask's "
            "study.mask_noise_rms, study.noise_budget equivalents; the linear reconstructor's row beside): 1 is the least an unbiased estimator reaches, "
            "below 1 a bias (few iterations, a prior) buys. See docs/solvers.md.")
    return [{"title": "Beyond the paper: solvers at equal cost", "note": note, "header": header, "rows": rows},
            which_solver(summary)]


#: The budget of the "tight budget" regime: the paper's 25 GS iterations (else the study's smallest budget).
TIGHT_BUDGET = 25


#: In the "low flux" regime a solver is a candidate when its bias is within this factor of the least.
BIAS_SLACK = 2.0


def which_solver(summary: dict) -> dict:
    """'Which solver when': per mask and regime, the recommended solver (the best by the regime's measure) and
    its number, with the runner-up, from the solvers study's summary (the report's second table, and
    docs/solvers.md's block ``which-solver``, rewritten by ``report ... docs=docs/solvers.md``).

    Regimes: small phase / large phase (the mask's smallest / largest amplitude, median interior eps at the
    largest budget every solver ran), tight budget (median over amplitudes of the median interior eps at
    TIGHT_BUDGET), low flux (noise over the Cramér–Rao bound at the lowest flux, among the solvers and the linear reconstructor
    whose bias there is within BIAS_SLACK of the least), every frame (the worst frame's interior eps at that
    budget, among the solvers whose certificate missed no failed frame).
    """
    med = summary["median_error_interior"]
    rows = []
    for kind, by in med.items():
        # at equal cost: the largest budget every solver ran (the reference solvers alone run the study's largest)
        budgets = sorted(set.intersection(*(set(v) for v in by.values())), key=int)
        last = budgets[-1]
        tight = str(TIGHT_BUDGET) if str(TIGHT_BUDGET) in budgets else budgets[0]
        amps = list(by[next(iter(by))][last])
        regimes = [
            (f"small phase ({amps[0]} rad rms)", f"median ε at {last}",
             {n: v[last][amps[0]] for n, v in by.items()}),
            (f"large phase ({amps[-1]} rad rms)", f"median ε at {last}",
             {n: v[last][amps[-1]] for n, v in by.items()}),
            (f"tight budget ({tight})", "median ε over amplitudes",
             {n: float(np.median(list(v[tight].values()))) for n, v in by.items()}),
        ]
        to_crb, bias = summary.get("noise_over_crb", {}).get(kind, {}), summary.get("bias", {}).get(kind, {})
        fluxes = sorted({f for r in to_crb.values() for f in r}, key=float)
        if fluxes:
            low = fluxes[0]
            least = min(bias[n][low] for n in to_crb if bias.get(n, {}).get(low) is not None)
            regimes.append((f"low flux ({float(low):g} photons)", "noise / CRB", {
                n: r[low] for n, r in to_crb.items() if r.get(low) is not None
                and bias.get(n, {}).get(low) is not None and bias[n][low] <= BIAS_SLACK * least}))
        cert = summary.get("certificate", {}).get(kind, {})
        if cert:
            regimes.append(("every frame", f"worst ε at {last}, no failed frame missed", {
                n: c[last]["worst"] for n, c in cert.items() if c.get(last) and c[last]["missed"] == 0}))
        for regime, measure, values in regimes:
            ranked = sorted(values.items(), key=lambda kv: kv[1])
            best = ranked[0] if ranked else None
            second = ranked[1] if len(ranked) > 1 else None
            rows.append([kind, regime, measure, best[0] if best else "—", _num(best), second[0] if second else "—",
                         _num(second)])
    note = ("Generated from the solvers study's summary (not by hand). Each regime's measure is the study's: ε is "
            "the interior ε over screens; noise / CRB the modal noise variance over the Cramér–Rao bound (the "
            f"linear reconstructor a candidate too; only those whose bias is within {BIAS_SLACK:g}× the least); "
            "'every frame' the worst frame of every amplitude and screen, among the solvers whose certificate "
            "missed none of the failed frames. Lower is better in every row.")
    return {"title": "Which solver when", "note": note, "block": "which-solver",
            "header": ["mask", "regime", "measure", "recommended", "its number", "runner-up", "its number"],
            "rows": rows}


def _num(pair) -> str:
    return "—" if pair is None else f"{pair[1]:.3g}"


def _verdict_cell(v) -> str:
    return "—" if not v else f"{v['flagged']} / {v['missed']} of {v['failed']} / {v['false_flags']} of {v['solved']}"
