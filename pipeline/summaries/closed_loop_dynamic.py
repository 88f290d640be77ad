"""The ``closed_loop_dynamic`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import math

import yaml

from pipeline.atmosphere import frozen_flow_travel
from pipeline.claims.closed_loop_dynamic import PAPER
from pipeline.figures.closed_loop_dynamic import KEEP_UP
from pipeline.reconstruct.registry import SOLVER_NAMES
from pipeline.rounding import rounded
from pipeline.summaries.closed_loop import calibration_summary


def summary(ds) -> dict:
    study = yaml.safe_load(ds.attrs["config"])["study"]
    settle = int(study["settle_steps"])
    after = ds["step"] > settle
    lp, tel = study["loop"], study["telescope"]
    last = int(ds["step"].values[-1])
    travel = [frozen_flow_travel(lp["wind_speed"], lp["frame_rate"], tel["diameter"], k) for k in (1, last)]
    out = {"frame_rate_hz": lp["frame_rate"], "wind_speed_m_s": lp["wind_speed"], "delay_frames": lp["delay"],
           "diameter_m": tel["diameter"], "settle_steps": settle, "last_step": last,
           "shift_per_frame_m": rounded(lp["wind_speed"] / lp["frame_rate"], 6),
           "shift_per_frame_px": rounded(travel[0] * ds.sizes["x"], 4), "travel_pupils": rounded(travel[1], 4),
           "bootstrap": {"iterations": study["gs"]["bootstrap_iterations"], "steps": study["gs"]["bootstrap_steps"]},
           "calibration": calibration_summary(study), "rows": [], "fewest_iterations_per_frame": {},
           "reconstruction_seconds": {}, "gs_seconds": {}, "sustainable_frame_rate_hz": {}}
    ipf = [int(v) for v in ds["iterations_per_frame"].values]
    for c in ds["controller"].values:
        for k in (ipf[:1] if str(c) == "linear" else ipf):
            t = float(ds["reconstruction_seconds"].sel(controller=c, iterations_per_frame=k))
            key = "linear" if str(c) == "linear" else f"{c}_{k}"
            out["reconstruction_seconds"][key] = rounded(t, 6)
            if key != "linear":
                out["gs_seconds"][key] = rounded(ds["gs_seconds"].sel(controller=c, iterations_per_frame=k), 6)
            out["sustainable_frame_rate_hz"][key] = rounded(1 / t, 1) if t > 0 else None
    for d in ds["d_over_r0"].values:
        fit = float(ds["fitting_rms"].sel(d_over_r0=d).where(after).mean())
        fit2 = float((ds["fitting_rms"].sel(d_over_r0=d).where(after) ** 2).mean())
        for c in ds["controller"].values:
            for k in (ipf[:1] if str(c) == "linear" else ipf):
                sel = dict(controller=c, iterations_per_frame=k, d_over_r0=d)
                r = ds["residual_rms"].sel(**sel).where(after)
                row = {"controller": str(c), "iterations_per_frame": None if str(c) == "linear" else k,
                       "d_over_r0": float(d), "long_exposure_strehl": rounded(ds["long_exposure_strehl"].sel(**sel)),
                       "residual_rms": rounded(r.mean()), "residual_rms_max": rounded(r.max()),
                       "beyond_fitting_rms": rounded(math.sqrt(max(float((r**2).mean()) - fit2, 0.0))),
                       "mean_strehl": rounded(ds["strehl"].sel(**sel).where(after).mean()),
                       "saturated_max": int(ds["saturated_actuators"].sel(**sel).max()),
                       "fitting_rms": rounded(fit),
                       "reconstruction_seconds": out["reconstruction_seconds"][
                           "linear" if str(c) == "linear" else f"{c}_{k}"]}
                out["rows"].append(row)
        for c in ds["controller"].values:
            fewest = _fewest(out["rows"], str(c), float(d))
            if str(c) == "gs" and fewest is not _NOT_RUN:
                out["fewest_iterations_per_frame"][f"{float(d):g}"] = fewest
            elif str(c) in SOLVER_NAMES:
                out.setdefault("fewest_per_frame_by_solver", {}).setdefault(str(c), {})[f"{float(d):g}"] = fewest
    out["paper"] = PAPER
    out["definitions"] = {
        "rows": f"per (controller, iterations per frame, D/r0), over the frames after settle_steps ({settle}): the "
                "long-exposure Strehl, the mean and largest rms residual (rad), the residual beyond the DM's fitting "
                "error (beyond_fitting_rms: sqrt of the mean square residual minus the mean square fitting "
                "residual, the share of the reconstruction, the delay and the wind), the mean short-exposure "
                "Strehl, the most actuators saturated at once, the DM's mean fitting residual of the same frames, "
                "and the reconstruction's time per frame",
        "fewest_iterations_per_frame": f"per D/r0, the fewest GS iterations per frame whose mean residual is within "
                                       f"{KEEP_UP} x that of the most iterations per frame run (null: none)",
        "fewest_per_frame_by_solver": "the same for each solver beyond GS, in iteration-equivalents per frame, "
                                      "against its own most per frame (only where one ran)",
        "reconstruction_seconds": "one frame's reconstruction (GS + unwrap + projection; linear: the command "
                                  "matrix) of the loop's last frame, fastest of several timings on the machine "
                                  "that ran the study",
        "gs_seconds": "of reconstruction_seconds, the GS iterations alone (the rest: unwrapping and projection; a "
                      "solver's: its solve, unwrapping included)",
        "sustainable_frame_rate_hz": "1 / reconstruction_seconds: the frame rate the reconstruction alone allows",
        "shift_per_frame_px": "the screen's motion per frame in pixels of the reconstruction's pupil grid",
    }
    return out


_NOT_RUN = object()


def _fewest(rows, controller: str, d: float):
    """The fewest per frame whose mean residual is within KEEP_UP x the most per frame's (None: none;
    _NOT_RUN: the controller has no row at this D/r0)."""
    by_k = {r["iterations_per_frame"]: r for r in rows if r["controller"] == controller and r["d_over_r0"] == d}
    if not by_k or None in by_k:
        return _NOT_RUN
    ref = by_k[max(by_k)]["residual_rms"]
    ok = [k for k, row in sorted(by_k.items())
          if ref is not None and row["residual_rms"] is not None and row["residual_rms"] <= KEEP_UP * ref]
    return ok[0] if ok else None
