"""The ``sensors`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import numpy as np

from pipeline.claims.sensors import PAPER
from pipeline.figures import sensors as figures
from pipeline.figures.common import threshold_range
from pipeline.reconstruct.metrics import linear_range


THRESHOLD = figures.THRESHOLD   # the 10 % range, as dynamic_range (the figures draw the same)


def _mean_by_level(err):
    """Mean eps over screens and the amplitude's two signs, per |amplitude| (sorted)."""
    by = figures.by_level(err).mean(...)
    return by["level"].values, by.values


def summary(ds) -> dict:
    out = {"range": {}, "range_interior": {}, "gs_gain": {}, "z19_linear_range": {}, "noise_variance": {},
           "noise_over_crb": {}, "crb": {}, "mean_error": {}}
    for kind in ds["mask"].values.tolist():
        d = ds.sel(mask=kind)
        rows = {v: {} for v in ("range", "range_interior", "z19_linear_range", "noise_variance", "noise_over_crb",
                                "mean_error")}
        for r in ds["reconstructor"].values.tolist():
            e = d["error"].sel(reconstructor=r)
            if not np.any(np.isfinite(e.values)):
                continue
            levels, mean = _mean_by_level(e)
            rows["range"][r] = threshold_range(levels, mean, THRESHOLD)
            rows["range_interior"][r] = threshold_range(
                *_mean_by_level(d["error_interior"].sel(reconstructor=r)), THRESHOLD)
            rows["mean_error"][r] = {f"{v:g}": round(float(m), 4) for v, m in zip(levels, mean)}
            rows["z19_linear_range"][r] = linear_range(d["amplitude"].values,
                                                       d["measured_z19"].sel(reconstructor=r).values)
            rows["noise_variance"][r] = {f"{p:g}": float(f"{float(v):.4g}") for p, v in
                                         zip(ds["photons"].values, d["noise_variance"].sel(reconstructor=r).values)}
            rows["noise_over_crb"][r] = {f"{p:g}": round(float(v), 3) for p, v in
                                         zip(ds["photons"].values, d["noise_over_crb"].sel(reconstructor=r).values)}
        for v in rows:
            out[v][kind] = rows[v]
        out["crb"][kind] = {f"{p:g}": float(f"{float(v):.4g}") for p, v in zip(ds["photons"].values, d["crb"].values)}
        gain = {}
        for base in ("linear", "analytic"):
            for which in ("range", "range_interior"):
                g, b = rows[which].get("gs_unwrap"), rows[which].get(base)
                if g is not None and b is not None:
                    gain[f"{which}_vs_{base}"] = round(g / b, 3) if b > 0 else None
        out["gs_gain"][kind] = gain
    out["definitions"] = {
        "range": f"largest |amplitude| (rad rms) up to which the mean eps over screens and both signs stays <= "
                 f"{THRESHOLD} (full pupil); range_interior: the same on the eroded pupil",
        "gs_gain": "range of gs_unwrap over the range of the linear (or analytic) reconstructor, same mask",
        "z19_linear_range": "largest A with |measured - a| <= 0.1 |a| for every tested |a| <= A",
        "noise_variance": "rad^2 at each flux (photons per frame), flat wavefront",
        "crb": "Cramér–Rao bound on noise_variance, rad^2 at each flux: the least an unbiased estimator reaches",
        "noise_over_crb": "noise_variance over crb at the same flux (the linear reconstructor: >= 1)",
    }
    out["paper"] = PAPER
    return out
