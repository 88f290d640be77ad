"""Shared plotting helpers: a headless backend and PNG + PDF output."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def save(fig, folder: Path, stem: str) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` under ``folder`` and close the figure."""
    paths = [Path(folder) / f"{stem}.{ext}" for ext in ("png", "pdf")]
    for p in paths:
        fig.savefig(p, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return paths


def nearest(values, target):
    """The element of ``values`` nearest to ``target``."""
    values = list(values)
    return min(values, key=lambda v: abs(v - target))


def masked(phase, support):
    """Phase map with NaN outside the support (drawn blank)."""
    import numpy as np

    p = np.array(phase, dtype=float)
    p[~support] = np.nan
    return p
