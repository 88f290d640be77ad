"""Figure of the dynamic-range study (paper: linearity_scatter)."""

from __future__ import annotations

from pathlib import Path

from pipeline.figures.common import plt, save

LABELS = {"linear": "nPWFS, linear", "modulated": "PWFS 3 λ/D, linear",
          "gs_unwrap_25": "GS + unwrap, 25 it.", "gs_unwrap_200": "GS + unwrap, 200 it."}


def make(ds, folder: Path) -> list[Path]:
    x = ds["input_rms"].values
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for k, r in enumerate(ds["reconstructor"].values):
        for ax, var in zip(axes, ("error", "output_rms")):
            v = ds[var].sel(reconstructor=r)
            m, s = v.mean("screen").values, v.std("screen").values
            ax.plot(x, m, "-", color=f"C{k}", label=LABELS.get(str(r), str(r)))
            ax.fill_between(x, m - s, m + s, color=f"C{k}", alpha=0.2, lw=0)
    axes[0].axhline(0.10, color="k", ls="--", lw=1, label="10% threshold")
    axes[0].set_ylabel("mean reconstruction error (±1 std)")
    axes[0].set_ylim(0, 1.2)
    axes[1].plot(x, x, "k:", lw=1, label="y = x")
    axes[1].set_ylabel("output rms (rad, ±1 std)")
    for ax in axes:
        ax.set_xlabel("input rms (rad)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, folder, "dynamic_range")
