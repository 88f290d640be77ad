"""The ``convergence`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import numpy as np

from pipeline.claims.convergence import PAPER
from pipeline.rounding import finite


#: Plateau: the first recorded iteration whose median error is within this factor of the last one.
PLATEAU_FACTOR = 1.1


def summary(ds) -> dict:
    med_gs = ds["error_gs"].median("screen")
    med_lin = ds["error_linear"].median("screen")
    its = [int(i) for i in ds["iteration"].values]
    out = {"error_gs": {}, "error_gs_interior": {}, "error_gs_wrapped": {}, "error_linear": {},
           "error_linear_interior": {}, "iterations_to_plateau": {}, "gs_below_linear_from_iteration": {}}
    med_int = ds["error_gs_interior"].median("screen")
    med_wr = ds["error_gs_wrapped"].median("screen")
    med_lin_int = ds["error_linear_interior"].median("screen")
    for d in ds["D_over_r0"].values:
        key = f"{d:g}"
        g = med_gs.sel(D_over_r0=d).values
        out["error_gs"][key] = {str(k): finite(v) for k, v in zip(its, g)}
        out["error_gs_interior"][key] = {str(k): finite(v) for k, v in zip(its, med_int.sel(D_over_r0=d).values)}
        out["error_gs_wrapped"][key] = {str(k): finite(v) for k, v in zip(its, med_wr.sel(D_over_r0=d).values)}
        lin = float(med_lin.sel(D_over_r0=d))
        out["error_linear"][key] = finite(lin)
        out["error_linear_interior"][key] = finite(float(med_lin_int.sel(D_over_r0=d)))
        out["iterations_to_plateau"][key] = plateau(its, g)
        below = [k for k, v in zip(its, g) if v < lin]
        out["gs_below_linear_from_iteration"][key] = below[0] if below else None
    out["definitions"] = {
        "error": "median over screens of rms(phi_rec - phi_in)/rms(phi_in) over the pupil, piston removed",
        "iterations_to_plateau": f"first recorded iteration whose median error <= {PLATEAU_FACTOR} x the last "
                                 "recorded one",
        "interior": "pupil eroded by system.error_erosion_px pixels",
    }
    out["paper"] = PAPER
    return out




def plateau(iterations, errors):
    """First recorded iteration within :data:`PLATEAU_FACTOR` of the last error (None if NaN)."""
    errors = np.asarray(errors, dtype=float)
    if not np.all(np.isfinite(errors)):
        return None
    hit = np.nonzero(errors <= PLATEAU_FACTOR * errors[-1])[0]
    return int(iterations[hit[0]])
