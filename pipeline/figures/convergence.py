"""Figures of the convergence study (paper: convergence, convergence_comparison, convergence_phases)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.figures.common import masked, nearest, plt, save


def make(ds, folder: Path) -> list[Path]:
    """All convergence figures from a stored dataset."""
    return convergence(ds, folder) + comparison(ds, folder) + phases(ds, folder)


def convergence(ds, folder: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(6, 4))
    it = ds["iteration"].values
    for k, d in enumerate(ds["D_over_r0"].values):
        color = f"C{k}"
        e = ds["error_gs"].sel(D_over_r0=d)
        med = e.median("screen").values
        lo, hi = e.min("screen").values, e.max("screen").values
        ax.plot(it, med, "-o", ms=3, color=color, label=f"D/r0 = {d:g}")
        ax.fill_between(it, lo, hi, color=color, alpha=0.15, lw=0)
        ax.axhline(float(ds["error_linear"].sel(D_over_r0=d).median("screen")), color=color, ls="--")
    ax.set_xscale("log")
    ax.set_xlabel("GS iterations")
    ax.set_ylabel("reconstruction error rms(φ_rec − φ_in) / rms(φ_in)")
    ax.set_title("GS + unwrapping (solid, min–max band) vs linear (dashed)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    return save(fig, folder, "convergence")


def _support(ds):
    return np.isfinite(ds["phase_input"].isel(D_over_r0=-1).values) & (ds["phase_input"].isel(D_over_r0=-1).values != 0)


def comparison(ds, folder: Path) -> list[Path]:
    d = ds["D_over_r0"].values[-1]
    it = nearest(ds["iteration"].values, 2000)
    sup = _support(ds)
    maps = [("input", ds["phase_input"].sel(D_over_r0=d).values),
            ("linear", ds["phase_linear"].sel(D_over_r0=d).values),
            (f"GS, {it} iterations", ds["phase_gs"].sel(D_over_r0=d, iteration=it).values)]
    vmax = np.nanmax(np.abs(maps[0][1]))
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.4))
    for ax, (title, m) in zip(axes, maps):
        im = ax.imshow(masked(m, sup), origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        ax.set_title(title)
        ax.axis("off")
    fig.colorbar(im, ax=axes, shrink=0.8, label="rad")
    fig.suptitle(f"D/r0 = {d:g}, screen 0")
    return save(fig, folder, "convergence_comparison")


def phases(ds, folder: Path) -> list[Path]:
    d = ds["D_over_r0"].values[-1]
    its = sorted({nearest(ds["iteration"].values, k) for k in (1, 200, 2000)})
    sup = _support(ds)
    fig, axes = plt.subplots(2, len(its), figsize=(3.3 * len(its), 6.2), squeeze=False)
    vmax = np.nanmax(np.abs(ds["phase_input"].sel(D_over_r0=d).values))
    for j, it in enumerate(its):
        w = ds["phase_gs_wrapped"].sel(D_over_r0=d, iteration=it).values
        u = ds["phase_gs"].sel(D_over_r0=d, iteration=it).values
        a = axes[0, j].imshow(masked(w, sup), origin="lower", cmap="twilight", vmin=-np.pi, vmax=np.pi)
        b = axes[1, j].imshow(masked(u, sup), origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        axes[0, j].set_title(f"{it} iteration{'s' if it > 1 else ''}")
        for ax in axes[:, j]:
            ax.axis("off")
    fig.colorbar(a, ax=axes[0].tolist(), shrink=0.8, label="wrapped, rad")
    fig.colorbar(b, ax=axes[1].tolist(), shrink=0.8, label="unwrapped, rad")
    fig.suptitle(f"GS phases, D/r0 = {d:g}, screen 0")
    return save(fig, folder, "convergence_phases")
