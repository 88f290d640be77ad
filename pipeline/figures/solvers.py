"""Figures of the solvers study: error against budget, range against budget, noise against flux, per mask."""

from __future__ import annotations

from pathlib import Path

from pipeline.figures.common import plt, save, threshold_range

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
            rng = [threshold_range(own[m], mean.sel(budget=b).values, THRESHOLD) for b in budgets]
            ax.plot(budgets, rng, label=LABELS.get(s, s), **_style(k))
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
