"""Figures of the linearity study (paper: linearityCurves, linearityCurves_iterations)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.figures.common import plt, save

LABELS = {"linear": "nPWFS, linear", "modulated": "PWFS 3 λ/D, linear", "gs": "GS", "gs_unwrap": "GS + unwrap"}


def make(ds, folder: Path) -> list[Path]:
    return curves(ds, folder) + iterations(ds, folder)


def curves(ds, folder: Path) -> list[Path]:
    modes = ds["mode"].values
    n = len(modes)
    cols = 2 if n > 1 else 1
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4 * rows), squeeze=False)
    a = ds["amplitude"].values
    for ax, m in zip(axes.ravel(), modes):
        ax.plot(a, a, "k:", lw=1, label="y = x")
        for k, r in enumerate(ds["reconstructor"].values):
            ax.plot(a, ds["measured"].sel(mode=m, reconstructor=r).values, "-", color=f"C{k}",
                    label=LABELS.get(str(r), str(r)))
        ax.set_title(f"Z{int(m)}")
        ax.set_xlabel("input amplitude (rad rms)")
        ax.set_ylabel("reconstructed (rad rms)")
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    return save(fig, folder, "linearity_curves")


def iterations(ds, folder: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(5, 4))
    a = ds["amplitude"].values
    ax.plot(a, a, "k:", lw=1, label="y = x")
    for k, n in enumerate(ds["n_iter"].values):
        ax.plot(a, ds["measured_iter"].sel(n_iter=n).values, "-", color=f"C{k}", label=f"{int(n)} iterations")
    ax.set_xlabel("input amplitude (rad rms)")
    ax.set_ylabel("reconstructed (rad rms)")
    ax.set_title("GS + unwrap, iteration mode")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, folder, "linearity_iterations")
