"""Figures of the sensors study: 10 % ranges, error against amplitude, Z19 linearity, per mask."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.claims.sensors import PAPER
from pipeline.figures.common import plt, save, threshold_range

LABELS = {"linear": "linear", "analytic": "analytic (N'Diaye 2013)", "gs": "GS, wrapped", "gs_unwrap": "GS + unwrap"}
MASK_LABELS = {"pyramid": "4-sided pyramid", "pyramid3": "3-sided pyramid", "zernike": "Zernike WFS"}
THRESHOLD = 0.10


def by_level(err):
    """``err`` (with an ``amplitude`` dim of signed amplitudes) grouped by ``level`` = |amplitude|."""
    a = np.abs(err["amplitude"].values)
    return err.assign_coords(level=("amplitude", a)).groupby("level")


PUPILS = (("error", "full pupil"), ("error_interior", "interior (pupil eroded by system.error_erosion_px)"))


def make(ds, folder: Path) -> list[Path]:
    masks = ds["mask"].values.tolist()
    recs = ds["reconstructor"].values.tolist()
    paths = []

    fig, axes = plt.subplots(1, 2, figsize=(2 * (1.8 + 1.6 * len(masks)), 3.6), sharey=True)
    width = 0.8 / len(recs)
    for ax, (var, title) in zip(axes, PUPILS):
        for k, r in enumerate(recs):
            heights = []
            for m in masks:
                e = ds[var].sel(mask=m, reconstructor=r)
                mean = by_level(e).mean(...)
                heights.append(threshold_range(mean["level"].values, mean.values, THRESHOLD)
                               if np.any(np.isfinite(e.values)) else np.nan)
            ax.bar(np.arange(len(masks)) + (k - (len(recs) - 1) / 2) * width, heights, width, color=f"C{k}",
                   label=LABELS.get(r, r))
        ax.set_xticks(np.arange(len(masks)), [MASK_LABELS.get(m, m) for m in masks])
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_ylabel(f"{THRESHOLD:.0%} range (rad rms)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    paths += save(fig, folder, "sensors_range")

    fig, axes = plt.subplots(2, len(masks), figsize=(4 * len(masks), 6.4), squeeze=False, sharey=True, sharex=True)
    for row, (var, title) in enumerate(PUPILS):
        for ax, m in zip(axes[row], masks):
            for k, r in enumerate(recs):
                e = ds[var].sel(mask=m, reconstructor=r)
                if not np.any(np.isfinite(e.values)):
                    continue
                g = by_level(e)
                mean, std = g.mean(...), g.std(...)
                x = mean["level"].values
                ax.plot(x, mean.values, "-o", ms=3, color=f"C{k}", label=LABELS.get(r, r))
                ax.fill_between(x, mean.values - std.values, mean.values + std.values, color=f"C{k}", alpha=0.2,
                                lw=0)
            ax.axhline(THRESHOLD, color="k", ls="--", lw=1)
            ax.set_title(f"{MASK_LABELS.get(m, m)}: {title.split(' (')[0]}", fontsize=9)
            ax.set_ylim(0, 1.2)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.legend(fontsize=7)
        axes[row][0].set_ylabel("mean error over screens and ± (±1 std)")
    for ax in axes[-1]:
        ax.set_xlabel("input rms (rad)")
    fig.tight_layout()
    paths += save(fig, folder, "sensors_error")

    fig, axes = plt.subplots(1, len(masks), figsize=(4 * len(masks), 3.6), squeeze=False, sharey=True)
    a = ds["amplitude"].values
    for ax, m in zip(axes[0], masks):
        for k, r in enumerate(recs):
            v = ds["measured_z19"].sel(mask=m, reconstructor=r).values
            if np.any(np.isfinite(v)):
                ax.plot(a, v, "-o", ms=3, color=f"C{k}", label=LABELS.get(r, r))
        ax.plot(a, a, "k:", lw=1, label="y = x")
        ax.set_title(MASK_LABELS.get(m, m))
        ax.set_xlabel("Z19 amplitude (rad rms)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("measured Z19 (rad rms)")
    fig.tight_layout()
    paths += save(fig, folder, "sensors_z19")
    return paths


Z19 = 19           # Noll index of the linearity mode


def report_table(summary: dict) -> dict:
    """The report's table: per mask and reconstructor, the ranges, GS's gain, Z19's range and the noise."""
    fluxes = sorted({f for m in summary["noise_variance"].values() for r in m.values() for f in r}, key=float)
    header = (["mask", "reconstructor", "10 % range (rad rms)", "10 % range, interior", "GS + unwrap gain "
               "(interior)", f"Z{Z19} linear range (rad)"] + [f"noise variance at {f} photons (rad²)" for f in fluxes]
              + [f"noise / CRB at {f} photons" for f in fluxes])
    rows = []
    for kind, by_rec in summary["range"].items():
        gain = summary["gs_gain"].get(kind, {})
        for r, rng in by_rec.items():
            g = ""
            if r in ("linear", "analytic"):
                v = gain.get(f"range_interior_vs_{r}")
                g = "—" if v is None else f"{v:g}× over {r}"
            noise = summary["noise_variance"][kind][r]
            rows.append([kind, r, f"{rng:g}", f"{summary['range_interior'][kind][r]:g}", g,
                         f"{summary['z19_linear_range'][kind][r]:g}"] + [f"{noise.get(f, float('nan')):.3g}"
                                                                        for f in fluxes]
                        + [f"{summary.get('noise_over_crb', {}).get(kind, {}).get(r, {}).get(f, float('nan')):.3g}×"
                           for f in fluxes])
    note = ("No verdicts: the paper makes no claim about these sensors (it applies GS to the nPWFS only and argues "
            "it holds for every Fourier-filtering WFS). For the 4-sided pyramid the paper's dynamic-range study "
            "reports GS + unwrap (25 it.) extending the linear 10 % range "
            f"{PAPER['pyramid_range_ratio_gs25_vs_linear']}× (full pupil): compare our pyramid row. Ranges: largest "
            "|amplitude| up to which the mean eps over screens and both signs stays <= 10 %; 'interior': on the pupil eroded by system.error_erosion_px, "
            "where the binned simulator's edge floor does not dominate. A gain '—' is a zero baseline range.")
    return {"title": "Beyond the paper: GS across the Fourier-filtering family", "note": note, "header": header,
            "rows": rows}
