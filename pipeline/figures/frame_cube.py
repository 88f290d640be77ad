"""The ``reconstruct`` command's figure: a few reconstructed phases and every frame's certificate."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.figures.common import plt

#: Phases shown: the first frames (at most this many).
SHOWN = 4


def make(ds, path: Path) -> Path:
    """``path`` (a PNG) from the command's stored Dataset alone."""
    n = int(ds.sizes["frame"])
    k = min(SHOWN, n)
    fig, axes = plt.subplots(1, k + 1, figsize=(3 * (k + 1) + 1.5, 3.2), layout="constrained",
                             gridspec_kw={"width_ratios": [1] * k + [1.6]})
    phase = ds["phase"].values
    lim = float(np.nanmax(np.abs(phase[:k]))) or 1.0
    for i in range(k):
        im = axes[i].imshow(phase[i], cmap="RdBu_r", vmin=-lim, vmax=lim, origin="lower")
        flag = " (flagged)" if bool(ds["stagnated"].values[i]) else ""
        axes[i].set_title(f"frame {i}: {np.nanstd(phase[i]):.2f} rad rms{flag}", fontsize=8)
        axes[i].set_axis_off()
    fig.colorbar(im, ax=axes[k - 1], shrink=0.8, label="phase [rad]")
    ax = axes[-1]
    c, flagged = ds["certificate"].values, ds["stagnated"].values.astype(bool)
    frames = np.arange(n)
    ax.plot(frames[~flagged], c[~flagged], "o", ms=3, color="C0", label="trusted")
    ax.plot(frames[flagged], c[flagged], "x", ms=5, color="C3", label="flagged")
    ax.axhline(1.0, color="0.5", lw=0.8, ls="--")        # a phase that explains its frame scores about 1
    ax.set_xlabel("frame")
    ax.set_ylabel("certificate")
    ax.set_title(f"{ds.attrs['solver']}, {int(ds.attrs['budget'])} iteration-equivalents", fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return Path(path)
