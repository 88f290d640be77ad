"""What a bench replay stores, declared as data (the calibration group and one group per measurement set), and the
summary of a stored replay.

Each declaration is :func:`pipeline.bench.sensors.base.variable`'s plain dict (dims, units, description, dtype);
the replay study makes its store's variables of them. A sensor kind adds its own
(:class:`~pipeline.bench.sensors.base.BenchSensor`'s ``calibration_variables``, ``ramp_set_variables``,
``phase_set_variables``).
"""

from __future__ import annotations

import numpy as np

from pipeline.bench.calibration import MODELS
from pipeline.bench.sensors import stored_sensor
from pipeline.bench.sensors.base import variable as v
from pipeline.reconstruct.metrics import linear_range
from pipeline.rounding import rounded
from pipeline.reconstruct.solvers.certificate import CERTIFICATE_DESCRIPTION, STAGNATED_DESCRIPTION

#: Every kind's calibration variables.
CALIBRATION = {
    "pupil": v(("y", "x"), "1", "kept model's pupil amplitude on its grid (detector pixels from its centre)"),
    "pupil_diameter": v((), "px", "fitted pupil diameter"),
    "pupil_diameter_calibrated": v((), "px", "pupil diameter from the pupil frames"),
    "reference_residual_nominal": v((), "1", "relative L2 of a nominal model's flat image vs reference"),
    "reference_residual_before": v((), "1", "relative L2 of the calibrated model's flat image vs reference"),
    "reference_residual_after": v((), "1", "relative L2 of the kept model's flat image vs reference"),
    "fit_evaluations": v(description="residual evaluations of the fit", dtype=np.int32),
    "reference_residual_fitted": v((), "1", "relative L2 of the least-squares fit's flat image vs reference, kept "
                                   "or not (NaN without a fit)"),
    "model_kept": v(description="the model the recording is replayed through, the one of lowest reference "
                    "residual: " + ", ".join(f"{k} {m}" for k, m in enumerate(MODELS)), dtype=np.int8),
    "fit_limit_reached": v(description="1: the fit stopped at study.fit_max_nfev evaluations, not at a minimum",
                           dtype=np.int8),
    "n_modes_supported": v(description="independent Zernike modes the calibrated pupil carries (of system.n_modes)",
                           dtype=np.int32),
    "reference": v(("row", "col"), "count", "measured reference, dark subtracted"),
    "reference_model_before": v(("row", "col"), "count", "calibrated model, flat"),
    "reference_model_after": v(("row", "col"), "count", "kept model, flat"),
}

#: A Zernike-ramp set's variables (every kind's).
RAMP_SET = {
    "measured_gs": v(("amplitude",), "rad", "GS + unwrap, injected mode"),
    "measured_gs_wrapped": v(("amplitude",), "rad", "GS without unwrapping"),
    "measured_linear": v(("amplitude",), "rad", "linear reconstructor"),
    "image_residual": v(("amplitude",), description="fitted model's image of GS vs frame"),
}


#: The store's group of the calibration (a measurement set may not take the name).
CALIBRATION_GROUP = "calibration"


def phase_set(n_iter: int, last_iteration: int, with_truth: bool) -> dict:
    """A phase set's GS and linear variables (every kind's); ``with_truth``: the injected phase and the errors."""
    out = {
        "phase_gs": v(("frame", "y", "x"), "rad", f"GS + unwrap, {n_iter} it."),
        "phase_linear": v(("frame", "y", "x"), "rad", "linear reconstructor"),
        "image_residual": v(("frame",), description="fitted model's image of phase_gs vs frame"),
        "certificate_gs": v(("frame",), description=CERTIFICATE_DESCRIPTION.format("phase_gs")),
        "stagnated_gs": v(("frame",), description=STAGNATED_DESCRIPTION, dtype="bool"),
        "phase_gs_iter": v(("frame", "iteration", "y", "x"), "rad", "GS + unwrap"),
        "phase_gs_wrapped_iter": v(("frame", "iteration", "y", "x"), "rad", "GS"),
        "phase_gs_projected": v(("frame", "y", "x"), "rad", f"GS at {last_iteration} it. projected on the modes"),
        "frame_measured": v(("frame", "row", "col"), "count", "dark subtracted"),
        "frame_model": v(("frame", "row", "col"), "count", "fitted model's image of phase_gs"),
    }
    if with_truth:
        out.update({
            "truth": v(("frame", "y", "x"), "rad", "injected phase"),
            "truth_projected": v(("frame", "y", "x"), "rad", "truth on the modes"),
            "error_gs": v(("frame",), description="eps of phase_gs, full pupil"),
            "error_linear": v(("frame",), description="eps of phase_linear, full pupil"),
            "error_gs_interior": v(("frame",), description="eps on the pupil eroded by error_erosion_px"),
            "error_linear_interior": v(("frame",), description="eps on the eroded pupil"),
            "error_gs_iter": v(("frame", "iteration"), description="eps of GS + unwrap, full pupil"),
        })
    return out


def solver_set(name: str, n_iter: int, with_truth: bool) -> dict:
    """A phase set's variables of the solver ``name`` replayed beside GS."""
    out = {
        f"phase_{name}": v(("frame", "y", "x"), "rad", f"{name} within {n_iter} iteration-equivalents"),
        f"image_residual_{name}": v(("frame",), description=f"fitted model's image of phase_{name}"),
        f"cost_{name}": v(("frame", "iteration"), "iteration-equivalents",
                          f"what {name} spent at each budget (iteration: the budget)"),
        f"certificate_{name}": v(("frame",), description=CERTIFICATE_DESCRIPTION.format(f"phase_{name}")),
        f"stagnated_{name}": v(("frame",), description=STAGNATED_DESCRIPTION, dtype="bool"),
    }
    if with_truth:
        out.update({
            f"error_{name}": v(("frame",), description=f"eps of phase_{name}, full pupil"),
            f"error_{name}_interior": v(("frame",), description="eps on the eroded pupil"),
            f"error_{name}_iter": v(("frame", "iteration"),
                                    description=f"eps of {name} at each budget (iteration-equivalents)"),
            f"error_{name}_iter_interior": v(("frame", "iteration"), description="the same on the eroded pupil"),
        })
    return out


def focal_set(with_truth: bool) -> dict:
    """A phase set's f-GS variables (where the set has PSF-camera frames)."""
    out = {"phase_fgs": v(("frame", "y", "x"), "rad", "f-GS + unwrap"),
           "image_residual_fgs": v(("frame",), description="fitted model's image of phase_fgs")}
    if with_truth:
        out.update({"error_fgs": v(("frame",), description="eps of phase_fgs, full pupil"),
                    "error_fgs_interior": v(("frame",), description="eps on the eroded pupil"),
                    "error_fgs_iter": v(("frame", "iteration"), description="eps of f-GS + unwrap")})
    return out


def calibration_values(arrays: dict, reference, n_modes_supported: int, kind, recording) -> dict:
    """The calibration group's values from :func:`pipeline.bench.procedure.calibrate_and_fit`'s ``arrays``, the
    replay's measured ``reference`` and the modes its pupil carries (``kind``: the recording's sensor strategy)."""
    a = arrays
    common = {"pupil": a["pupil"], "pupil_diameter": a["diameter"] * a.get("scale", 1.0),
              "pupil_diameter_calibrated": a["diameter_calibrated"],
              "reference_residual_nominal": a["residual_nominal"], "reference_residual_before": a["residual_before"],
              "reference_residual_after": a["residual_after"], "reference_residual_fitted": a["residual_fitted"],
              "model_kept": a["model_kept"], "fit_limit_reached": a["fit_limit_reached"],
              "n_modes_supported": np.int32(n_modes_supported), "fit_evaluations": a["nfev"], "reference": reference,
              "reference_model_before": a["reference_before"], "reference_model_after": a["reference_after"]}
    return {**common, **kind.calibration_values(a, recording)}


# -- the summary of a stored replay ---------------------------------------------------------------

def certificate_summary(ds, name: str, solved: float, failed: float) -> dict:
    """A phase set's certificates of ``name``: frames flagged, the median certificate and, with the truth, the
    worst frame's interior eps and how the verdicts follow it (unflagged frames above ``failed``, flagged ones
    below ``solved``)."""
    flagged = ds[f"stagnated_{name}"].values.astype(bool)
    out = {f"stagnated_{name}": int(flagged.sum()),
           f"certificate_{name}": rounded(np.median(ds[f"certificate_{name}"].values))}
    if f"error_{name}_interior" in ds:
        e = ds[f"error_{name}_interior"].values
        out.update({f"worst_error_{name}_interior": rounded(np.max(e)),
                    f"missed_{name}": int(np.sum((e > failed) & ~flagged)),
                    f"false_flags_{name}": int(np.sum((e < solved) & flagged))})
    return out


def _calibration_summary(c) -> dict:
    """The summary's ``calibration`` block, from the stored group (its sensor kind's entries included)."""
    cal = {
        "reference_residual_nominal": rounded(c["reference_residual_nominal"]),
        "reference_residual_before": rounded(c["reference_residual_before"]),
        "reference_residual_after": rounded(c["reference_residual_after"]),
        "pupil_diameter": rounded(c["pupil_diameter"], 3),
        "pupil_diameter_calibrated": rounded(c["pupil_diameter_calibrated"], 3),
        **stored_sensor(c).calibration_summary(c),
        "fit_evaluations": int(c["fit_evaluations"]),
        "reference_residual_fitted": rounded(c["reference_residual_fitted"]),
        "model_kept": MODELS[int(c["model_kept"])],
        "fit_limit_reached": bool(int(c["fit_limit_reached"])),
        "n_modes_supported": int(c["n_modes_supported"]),
    }
    return cal


def _ramp_summary(ds) -> dict:
    a = ds["amplitude"].values
    out = {"kind": "zernike", "linear_range": {
        "gs": linear_range(a, ds["measured_gs"].values),
        "gs_wrapped": linear_range(a, ds["measured_gs_wrapped"].values),
        "linear": linear_range(a, ds["measured_linear"].values)},
        "image_residual": rounded(np.median(ds["image_residual"].values))}
    if "measured_analytic" in ds:
        out["linear_range"]["analytic"] = linear_range(a, ds["measured_analytic"].values)
        out["clipped_analytic"] = int(ds["clipped_analytic"].values.max())
    return out


def _phase_set_summary(ds, solved, failed) -> dict:
    s = {"kind": "phase", "n_frames": int(ds.sizes["frame"])}
    for key in ("error_gs", "error_linear", "error_gs_interior", "error_linear_interior", "image_residual",
                "error_fgs", "error_fgs_interior", "image_residual_fgs", "error_analytic", "error_analytic_interior"):
        if key in ds:
            s[key] = rounded(np.median(ds[key].values))
    if "clipped_analytic" in ds:
        s["clipped_analytic"] = int(np.median(ds["clipped_analytic"].values))
    solvers = sorted(str(key)[len("phase_"):] for key in ds.data_vars if str(key).startswith("phase_")
                     and f"cost_{str(key)[len('phase_'):]}" in ds)
    for sv in solvers:
        for key in (f"error_{sv}", f"error_{sv}_interior", f"image_residual_{sv}"):
            if key in ds:
                s[key] = rounded(np.median(ds[key].values))
    for sv in ["gs", *solvers]:
        if f"stagnated_{sv}" in ds:
            s.update(certificate_summary(ds, sv, solved, failed))
    for key in ("error_gs_iter", "error_fgs_iter", *(f"error_{sv}_iter" for sv in solvers),
                *(f"error_{sv}_iter_interior" for sv in solvers)):
        if key in ds:
            s[key] = {str(int(i)): rounded(np.median(ds[key].sel(iteration=i).values)) for i in ds["iteration"].values}
    return s


def summary(tree, calibration: str, solved: float, failed: float) -> dict:
    """A stored replay's summary (a DataTree: the ``calibration`` group and one per set), its certificates judged
    against the interior eps ``solved`` and ``failed``."""
    c = tree[calibration].dataset
    out = {"sensor": stored_sensor(c).kind, "calibration": _calibration_summary(c), "sets": {}}
    for name in sorted(tree.children):           # a zarr group lists its children in no fixed order
        if name == calibration:
            continue
        node = tree[name]
        ds = node.dataset
        out["sets"][node.name] = _ramp_summary(ds) if "measured_gs" in ds else _phase_set_summary(ds, solved, failed)
    out["definitions"] = {
        "reference_residual_*": "relative L2 over the detector of the model's flat image against the reference "
                                "(both normalised to unit sum): nominal (clear disk, perfect pyramid), before "
                                "(calibrated from the pupil frames), fitted (least-squares fit), after (the kept "
                                "model: the lowest of the three, named by model_kept)",
        "n_modes_supported": "independent Zernike modes the calibrated pupil carries (rank of the projection's "
                             "Gram matrix at a relative eigenvalue cutoff of 1e-6)",
        "linear_range": "the linearity study's: largest A with |measured - a| <= 0.1|a| for every |a| <= A",
        "error_*": "median over frames of eps = rms(rec - truth) / rms(truth), piston removed, on the lit pupil "
                   "of the P x P grid (the disk less where the calibrated pupil amplitude is < 1/2: vanes, "
                   "obstruction, missing segments; interior: eroded by system.error_erosion_px)",
        "image_residual": "median relative L2 of the fitted model's image of the reconstruction against the frame",
        "worst_error_*_interior": "the largest interior eps over the set's frames",
        "missed_*": f"frames whose interior eps exceeds {failed} that the certificate does not flag",
        "false_flags_*": f"frames whose interior eps is below {solved} that the certificate flags",
        "stagnated_*": "frames the certificate flags (pipeline.reconstruct.solvers.certificate: the image's "
                       "residual above SCORE_LIMIT times what the noise and the model's floor leave); certificate_*: "
                       "the median of that ratio",
        "sensor": "the recording's sensor.kind (pyramid for a bench-recording/1); the paper's claims are judged "
                  "on a 4-sided pyramid's recording only",
        "dot_*": "zernike: the kept model's dot (diameter lambda/D, phase rad, offset of its centre from the PSF "
                 "lambda/D) beside the manifest's nominal values",
        "clipped_analytic": "zernike: pupil pixels beyond the analytic formula's turning point (a set's: its "
                            "median over frames; a Zernike ramp's: the largest)",
    }
    return out


__all__ = ["CALIBRATION", "RAMP_SET", "calibration_values", "certificate_summary", "focal_set", "phase_set",
           "solver_set", "summary"]
