"""The ``closed_loop`` study's ``summary.json``, from its stored Dataset; the DM's registration and the loop's
calibration as both closed-loop studies summarise them."""

from __future__ import annotations

import numpy as np
import yaml

from pipeline.claims.closed_loop import PAPER
from pipeline.rounding import rounded


def _zeros_like(like):
    """Zeros shaped like a DataArray: a store written before the stroke existed saturated nothing."""
    return like * 0


#: "At the fitting limit": a residual within 10 % of the true DM's best fit of the screen.
FITTING_MARGIN = 1.1


def _iterations_to(rms: np.ndarray, target: float, spent: np.ndarray) -> np.ndarray:
    """Per screen: ``spent`` at the first step whose residual <= target (inf if none)."""
    hit = rms <= target
    return np.where(hit.any(axis=-1), spent[np.argmax(hit, axis=-1)], np.inf)


def summary(ds) -> dict:
    study = yaml.safe_load(ds.attrs["config"])["study"]
    last = int(ds["step"].values[-1])
    report, target = int(study["report_step"]), float(study["target_rms"])
    rms, sr = ds["residual_rms"], ds["strehl"]
    sat = ds["saturated_actuators"] if "saturated_actuators" in ds else _zeros_like(rms)
    out = {"report_step": report, "last_step": last, "target_rms": target, "controllers": {}}
    for c in ds["controller"].values:
        r, s = rms.sel(controller=c), sr.sel(controller=c)
        its = np.cumsum(ds["gs_iterations"].sel(controller=c).values)
        fit = ds["fitting_rms"].values
        spent = _iterations_to(r.values, target, its)
        spent_fit = _iterations_to(r.values / (FITTING_MARGIN * fit[:, None]), 1.0, its)
        out["controllers"][str(c)] = {
            "residual_rms_0": rounded(r.sel(step=0).median()),
            f"residual_rms_{report}": rounded(r.sel(step=report).median()),
            f"strehl_{report}": rounded(s.sel(step=report).median()),
            "residual_rms_last": rounded(r.sel(step=last).median()),
            "strehl_last": rounded(s.sel(step=last).median()),
            "gs_iterations_to_target": None if str(c) == "linear" else rounded(np.median(spent), 1),
            "gs_iterations_to_fitting_limit": None if str(c) == "linear" else rounded(np.median(spent_fit), 1),
            "steps_to_fitting_limit": rounded(np.median(_iterations_to(r.values / (FITTING_MARGIN * fit[:, None]), 1.0,
                                                                  np.arange(len(its)))), 1),
            "screens_reaching_target": int(np.isfinite(spent).sum()),
            "gs_iterations_total": int(its[-1]),
            "seconds_per_step": rounded(ds["step_seconds"].sel(controller=c).median(), 3),
            "saturated_actuators": [int(v) for v in sat.sel(controller=c).median("screen").values],
            "saturated_actuators_max": int(sat.sel(controller=c).max()),
        }
    if "linear" in ds["controller"].values:
        lin = rms.sel(controller="linear")
        med = lin.median("screen").values
        out["linear_diverges"] = bool(med[-1] > med[0])
        above = np.flatnonzero(med[1:] > med[0])
        out["linear_steps_to_divergence"] = int(above[0]) + 1 if above.size else None
        out["linear_best_step"] = int(np.argmin(med))
    out["fitting_rms"] = rounded(ds["fitting_rms"].median())
    out["registration"] = registration_summary(ds)
    out["calibration"] = calibration_summary(study)
    out["definitions"] = {
        "residual_rms_K": "median over screens of the rms residual (rad) after K steps; step 0 is uncorrected",
        "strehl_K": "median over screens of the focal-camera Strehl ratio after K steps",
        "linear_diverges": "median linear residual after the last step > its residual at step 0",
        "linear_steps_to_divergence": "first step whose median linear residual exceeds the uncorrected one "
                                      "(null: none does)",
        "linear_best_step": "step of the smallest median linear residual",
        "saturated_actuators": "per step, median over screens of the actuators at the stroke's limit",
        "calibration": "the DM stroke (rad of wavefront, null: unlimited), the zonal matrix's photons per frame "
                       "and frames averaged (null: noise-free), the integrator's leak and anti-windup",
        "gs_iterations_to_target": f"median over screens of the GS iterations spent until the residual <= "
                                   f"{target} rad (null if most screens never get there)",
        "gs_iterations_to_fitting_limit": f"the same, until the residual <= {FITTING_MARGIN} x the screen's "
                                          "fitting_rms",
        "steps_to_fitting_limit": f"median over screens of the steps until the residual <= {FITTING_MARGIN} x "
                                  "fitting_rms (null if most screens never get there)",
        "fitting_rms": "median residual of the true DM's least-squares fit of the screens: no controller can beat it",
    }
    out["paper"] = PAPER
    return out


def registration_summary(ds) -> dict:
    """The DM's registration a closed-loop store holds: true and registered geometry, the errors."""
    return {
        "true": {str(p): rounded(v, 6) for p, v in zip(ds["dm_param"].values, ds["dm_true"].values)},
        "registered": {str(p): rounded(v, 6) for p, v in zip(ds["dm_param"].values, ds["dm_registered"].values)},
        "pitch_error": rounded(float(ds["dm_registered"].sel(dm_param="pitch")
                                     / ds["dm_true"].sel(dm_param="pitch")) - 1, 5),
        "offset_error_pitch": rounded(ds["registration_offset_error"], 4),
        "max_position_error_pitch": rounded(ds["registration_max_position_error"], 4),
        "fit_residual": rounded(ds["registration_residual"], 4),
        "n_controlled": int(ds["n_controlled"]),
    }


def calibration_summary(study: dict) -> dict:
    """The stroke and the zonal matrix's noise a run used (what its linear loop's fate depends on)."""
    c = study.get("controller", {})   # a store written before these keys existed: the paper's loop
    return {"dm_stroke_rad": study["dm"].get("stroke"), "im_photons": study.get("im_photons"),
            "im_frames": study.get("im_frames") if study.get("im_photons") is not None else None,
            "leak": c.get("leak", 0.0), "clip_integrator": c.get("clip_integrator", False)}
