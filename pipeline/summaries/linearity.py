"""The ``linearity`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import numpy as np

from pipeline.claims.linearity import PAPER
from pipeline.reconstruct.metrics import EXEMPT, TOLERANCE, linear_range
from pipeline.rounding import rounded


def summary(ds) -> dict:
    a = ds["amplitude"].values
    out = {"linear_range": {}, "linear_range_iter": {}}
    for m in ds["mode"].values:
        out["linear_range"][str(int(m))] = {
            str(r): linear_range(a, ds["measured"].sel(mode=m, reconstructor=r).values)
            for r in ds["reconstructor"].values}
    for n in ds["n_iter"].values:
        out["linear_range_iter"][str(int(n))] = linear_range(a, ds["measured_iter"].sel(n_iter=n).values)
    small = np.abs(a) <= 0.25
    small &= np.abs(a) >= EXEMPT
    out["small_phase_gain_iter"] = {
        str(int(n)): rounded(np.median(ds["measured_iter"].sel(n_iter=n).values[small] / a[small]))
        for n in ds["n_iter"].values} if small.any() else {}
    out["definitions"] = {
        "linear_range": f"largest A (rad rms) with |measured - a| <= {TOLERANCE}|a| for every tested |a| <= A "
                        f"(|a| < {EXEMPT} exempt)",
        "small_phase_gain_iter": "median measured/a of GS + unwrap over 0.02 <= |a| <= 0.25 rad (1 = on y = x)",
    }
    out["paper"] = PAPER
    return out


