"""The ``broadband`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import numpy as np

from pipeline.claims.broadband import PAPER


def summary(ds) -> dict:
    a = ds["amplitude"].values
    n25 = int(min(ds["n_iter"].values, key=lambda n: abs(int(n) - 25)))
    m = ds["measured"].sel(n_iter=n25)
    near = np.abs(a) <= 1.0
    diff = np.abs(m.sel(band="mono").values - m.sel(band="broad").values)[near]
    last = int(ds["iteration"].values[-1])
    plateau = {str(b): round(float(ds["error"].sel(band=b, iteration=last).median()), 4) for b in ds["band"].values}
    return {
        "z19_max_abs_diff_25": round(float(diff.max()), 4) if diff.size else None,
        "z19_n_iter_used": n25,
        "plateau_error": plateau,
        "plateau_iteration": last,
        "plateau_ratio_broad_vs_mono": round(plateau["broad"] / plateau["mono"], 3) if plateau["mono"] else None,
        "wavelengths": {"min": float(ds["wavelength"].min()), "max": float(ds["wavelength"].max()),
                        "n": int(ds.sizes["wavelength"])},
        "definitions": {"z19_max_abs_diff_25": "max |mono - broad| of the Z19 coefficient over |a| <= 1 rad, "
                                               "25 iterations (rad)",
                        "plateau_error": "median eps over screens at the last recorded iteration"},
        "paper": PAPER,
    }
