"""Shared plotting helpers: a headless backend and PNG + PDF output."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

#: Interior eps below which a frame counts as solved, and above which as failed, in judging the certificates.
SOLVED, FAILED = 0.05, 0.20


def _imported_on_use(name: str):
    """Module ``name``, executed on its first attribute access (the standard library's LazyLoader).

    pyplot takes ~0.3 s to import; the study declarations that import the figure
    modules run in every CLI call and every worker, which never draw.
    """
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    spec.loader = importlib.util.LazyLoader(spec.loader)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    parent, _, child = name.rpartition(".")
    setattr(sys.modules[parent], child, module)
    return module


plt = _imported_on_use("matplotlib.pyplot")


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


def threshold_range(levels, mean_error, threshold: float = 0.10) -> float:
    """Largest level up to which ``mean_error`` stays <= ``threshold`` at every level (0 if the first fails).

    ``levels`` increasing (e.g. input rms, rad); ``mean_error`` the mean eps at each; NaN counts as failing.
    A figure draws what a summary counts, so the sensors study's summary reads its ranges here too.
    """
    import numpy as np

    bad = np.nonzero(~(np.asarray(mean_error) <= threshold))[0]
    return float(levels[-1]) if bad.size == 0 else (float(levels[bad[0] - 1]) if bad[0] > 0 else 0.0)
