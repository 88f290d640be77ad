"""Figures of the f-GS study (paper: GS_psf_convergence, GS_psf_phases)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.figures.common import masked, plt, save

LABELS = {"gs": "GS", "fgs": "f-GS"}


def make(ds, folder: Path) -> list[Path]:
    return convergence(ds, folder) + phases(ds, folder)


def convergence(ds, folder: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(6, 4))
    it = ds["iteration"].values
    for j, d in enumerate(ds["D_over_r0"].values):
        for k, m in enumerate(ds["method"].values):
            e = ds["error"].sel({"D_over_r0": d, "method": m})
            ax.plot(it, e.median("screen").values, "-o" if k else "--o", ms=3, color=f"C{j}",
                    label=f"{LABELS.get(str(m), m)}, D/r0 = {d:g}")
            ax.fill_between(it, e.min("screen").values, e.max("screen").values, color=f"C{j}", alpha=0.1, lw=0)
    ax.set_xscale("log")
    ax.set_xlabel("iterations")
    ax.set_ylabel("reconstruction error (median over screens)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, folder, "fgs_convergence")


def phases(ds, folder: Path) -> list[Path]:
    d = ds["D_over_r0"].values[0]
    its = [int(ds["iteration"].values[0]), int(ds["iteration"].values[-1])]
    truth = ds["phase_input"].sel(D_over_r0=d).values
    sup = truth != 0
    vmax = np.nanmax(np.abs(truth))
    fig, axes = plt.subplots(2, 3, figsize=(10, 6.4))
    for r, m in enumerate(ds["method"].values):
        axes[r, 0].imshow(masked(truth, sup), origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        axes[r, 0].set_title("input")
        for c, i in enumerate(its, start=1):
            im = axes[r, c].imshow(masked(ds["phase"].sel({"D_over_r0": d, "method": m, "iteration": i}).values, sup),
                                   origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
            axes[r, c].set_title(f"{LABELS.get(str(m), m)}, {i} it.")
    for ax in axes.ravel():
        ax.axis("off")
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.7, label="rad (same scale)")
    fig.suptitle(f"D/r0 = {d:g}, screen 0")
    return save(fig, folder, "fgs_phases")
