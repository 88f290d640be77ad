"""The ``fgs`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import numpy as np

from pipeline.claims.fgs import PAPER


def summary(ds) -> dict:
    its = ds["iteration"].values
    first, last = int(its[0]), int(its[-1])
    med = ds["error"].median("screen")
    out = {"error": {}, "first_iteration_ratio": {}, "fgs_1_vs_gs_last": {}, "ratio_at": {},
           "first_iteration_ratio_interior": {}, "first_iteration_ratio_screens": {}}
    for d in ds["D_over_r0"].values:
        key = f"{d:g}"
        out["error"][key] = {str(m): {str(int(i)): round(float(med.sel({"D_over_r0": d, "method": m,
                                                                         "iteration": i})), 4)
                                      for i in its} for m in ds["method"].values}
        e = ds["error"].sel(D_over_r0=d)
        out["first_iteration_ratio"][key] = round(float(
            (e.sel({"method": "gs", "iteration": first}) / e.sel({"method": "fgs", "iteration": first})).median()), 3)
        methods = list(ds["method"].values)
        ev = e.transpose("screen", "method", "iteration").values
        ratio = np.median(ev[:, methods.index("gs")] / ev[:, methods.index("fgs")], axis=0)
        out["ratio_at"][key] = {str(int(i)): round(float(r), 3) for i, r in zip(its, ratio)}
        per_screen = ev[:, methods.index("gs"), 0] / ev[:, methods.index("fgs"), 0]
        out["first_iteration_ratio_screens"][key] = {"min": round(float(per_screen.min()), 3),
                                                     "max": round(float(per_screen.max()), 3)}
        ei = ds["error_interior"].sel(D_over_r0=d)
        out["first_iteration_ratio_interior"][key] = round(float(
            (ei.sel({"method": "gs", "iteration": first}) / ei.sel({"method": "fgs", "iteration": first})).median()), 3)
        out["fgs_1_vs_gs_last"][key] = round(float(
            (e.sel({"method": "fgs", "iteration": first}) - e.sel({"method": "gs", "iteration": last})).median()), 4)
    out["last_iteration"] = last
    out["definitions"] = {
        "first_iteration_ratio": f"median over screens of eps_gs({first}) / eps_fgs({first})",
        "fgs_1_vs_gs_last": f"median of eps_fgs({first}) - eps_gs({last}) (<= 0: f-GS at 1 iteration is as good)",
        "ratio_at": "median over screens of eps_gs(k) / eps_fgs(k) at every recorded iteration k",
        "first_iteration_ratio_interior": "first_iteration_ratio on the pupil eroded by system.error_erosion_px",
        "first_iteration_ratio_screens": "the smallest and largest eps_gs / eps_fgs of one screen (the paper shows "
                                         "one)",
    }
    out["paper"] = PAPER
    return out
