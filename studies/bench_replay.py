"""Bench replay (the paper's section 4: Figs. SEAL_img0, SEAL_linearity, SEAL_turbu, SEAL_iteration,
SEAL_linearVSgs): a recording's model calibrated and fitted from the recording alone, every frame
reconstructed by GS + unwrapping (f-GS where PSF-camera frames exist) and by the linear reconstructor
of a push-pull interaction matrix of the fitted model.

``python -m pipeline study=bench_replay study.recording=PATH``. Without ``study.recording`` a
recording is synthesised into ``results_dir/recording`` (:mod:`pipeline.bench.synthesize`, sized
by ``system`` and ``study.synthetic``) and replayed.

The store is a DataTree: ``calibration`` plus one group per set (frames are the cases, batched).
Calibration and fit run once, before the batches, as the engine's shared arrays (then cached);
so does the interaction matrix, in parallel chunks of modes.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from types import SimpleNamespace
from typing import List, Optional

import numpy as np
from omegaconf import OmegaConf, open_dict

from pipeline.bench.calibration import DIAMETER_TOLERANCE, face_pushes, recording_pushes
from pipeline.bench.procedure import (MODELS, PROCEDURE_VERSION, calibrate_and_fit, calibrate_only, face_labels,
                                      kept_model, pupil_grid_size)
from pipeline.bench.recording import read_recording_once
from pipeline.bench.replay import BenchReplay
from pipeline.bench.synthesize import BenchSpec, PupilSpec, SynthesisMismatch, synthesized
from pipeline.campaign.cache import worker_cached
from pipeline.campaign.study import GROUP, Group, SharedArrays, Study, Variable
from pipeline.config import StudyConfig
from pipeline.fft import fft_length
from studies.fft_plan import study_hooks
from pipeline.figures import bench_replay as figures
from pipeline.figures.common import FAILED, SOLVED
from pipeline.optics.pupil import erode
from pipeline.reconstruct.linear import LinearReconstructor, interaction_chunk
from pipeline.reconstruct.metrics import linear_range
from pipeline.reconstruct.registry import SOLVER_NAMES, check_names
from pipeline.system import DTYPES, MATRIX_CHUNKS, combine_matrix_chunks, cpu_backend, pupil_axis, validate_system
from pipeline.claims.bench_replay import CLAIMS, PAPER
from pipeline.figures.bench_replay import solvers_table
from studies.common import CERTIFICATE_DESCRIPTION, STAGNATED_DESCRIPTION

CALIBRATION = "calibration"
log = logging.getLogger(__name__)


@dataclass
class SyntheticConfig:
    """The recording synthesised when ``study.recording`` is not given (sizes from ``system``)."""

    simulator: str = "ours"            # ours | hcipy
    orientation: str = "normal"        # normal | mirrored
    sensor: Optional[str] = None       # pyramid | pyramid3 | zernike; none: system.mask.kind's
    detector_px: Optional[int] = None  # square detector window, px; none: 240/106 of the pupil (300/106 for pyramid3)
    n_screens: int = 3                 # screens per D/r0 set (the PSF-camera set: focal_screens)
    focal_screens: int = 2             # screens of the set with PSF-camera frames
    d_over_r0: List[float] = field(default_factory=lambda: [4.0, 8.0, 32.0])   # one turbulence set each
    screen_rms: List[float] = field(default_factory=list)   # also sets of D/r0 = 8 screens at these rms, rad
    focal_camera_set: float = 32.0     # D/r0 of the set that also has PSF-camera frames (0: none)
    # Z19 coefficients of the linearity set, rad rms
    z_amplitudes: List[float] = field(default_factory=lambda: np.round(np.linspace(-2, 2, 21), 6).tolist())
    pupil: PupilSpec = field(default_factory=PupilSpec)   # segments, missing segments, vanes, obstruction, ...
    photons: float = 1e9               # photo-electrons per frame


@dataclass
class BenchReplayConfig(StudyConfig):
    name: str = "bench_replay"
    recording: Optional[str] = None   # a bench-recording/1 or /2 directory; none: synthesise one
    n_iter: int = 200                 # GS iterations of the stored reconstructions
    record_at: List[int] = field(default_factory=lambda: [1, 25, 200, 2000])  # phase sets, one run each
    # solvers beyond GS replayed beside it (pipeline.reconstruct.solvers), at record_at iteration-equivalents
    solvers: List[str] = field(default_factory=lambda: ["raar", "ml"])
    fit: bool = True                  # refine the calibrated model by least squares
    fit_max_nfev: int = 150           # the least-squares fit's limit of model evaluations
    diameter_tolerance: float = DIAMETER_TOLERANCE   # located vs the manifest's pupil.diameter_px, relative
    batch_size: int = 2
    synthetic: SyntheticConfig = field(default_factory=SyntheticConfig)


# -- inputs ----------------------------------------------------------------------------------

def _spec(cfg) -> BenchSpec:
    s, sy = cfg.system, cfg.study.synthetic
    sensor = sy.get("sensor") or s.mask.kind
    detector = sy.get("detector_px") or int(round(s.pupil_px * (300 if sensor == "pyramid3" else 240) / 106))
    # The pyramids' separation and the dot's nominal diameter and delay: system.mask's.
    mask = {"separation": float(s.mask.separation), "dot_diameter": float(s.mask.dot_diameter),
            "dot_phase": float(s.mask.theta)}
    return BenchSpec(pupil_px=int(s.pupil_px), q=float(s.q), oversample=int(s.oversample), n_modes=int(s.n_modes),
                     wavelength=float(s.wavelength), sensor=sensor, **mask, simulator=sy.simulator,
                     orientation=sy.orientation, detector_px=int(detector), n_screens=int(sy.n_screens),
                     focal_screens=int(sy.focal_screens), d_over_r0=[float(v) for v in sy.d_over_r0],
                     focal_camera_set=float(sy.focal_camera_set),
                     screen_rms=[float(v) for v in sy.get("screen_rms") or []],
                     pupil=PupilSpec(**OmegaConf.to_container(sy.pupil)),
                     photons=float(sy.photons), z_amplitudes=[float(v) for v in sy.z_amplitudes])


def prepare(cfg):
    """Resolve ``study.recording`` to an absolute path, synthesising the default recording if none."""
    rec = cfg.study.recording
    _validate_keys(cfg)                       # a bad key is refused before a recording is synthesised
    if rec is None:
        try:
            rec = synthesized(Path(cfg.results_dir).resolve() / "recording", _spec(cfg), int(cfg.seed))
        except SynthesisMismatch as exc:
            raise ValueError(f"study.recording: {exc}") from None
        except ValueError as exc:   # its keys are study.synthetic's (or system's: pupil_px, n_modes)
            raise ValueError(f"study.synthetic: {exc}") from None
    with open_dict(cfg):
        cfg.study.recording = str(Path(rec).expanduser().resolve())
    return cfg


def load(cfg):
    """The recording of ``cfg``, read once per process (re-read when any of its files changes)."""
    return read_recording_once(cfg.study.recording)


def fingerprint(cfg) -> dict:
    return {"recording": load(cfg).digest}


def _validate_keys(cfg) -> None:
    """The checks that need no recording (run before one is synthesised)."""
    validate_system(cfg.system)
    s = cfg.study
    if s.n_iter < 1:
        raise ValueError(f"study.n_iter: must be >= 1, got {s.n_iter}")
    if not s.record_at or min(s.record_at) < 1:
        raise ValueError("study.record_at: needs iterations >= 1")
    if s.fit_max_nfev < 1:
        raise ValueError(f"study.fit_max_nfev: must be >= 1, got {s.fit_max_nfev}")
    if s.get("solvers"):   # GS itself is replayed always: the solvers beside it
        check_names(s.solvers, None, "study.solvers", allowed=SOLVER_NAMES)
    if not 0 < s.diameter_tolerance < 1:
        raise ValueError(f"study.diameter_tolerance: must be in (0, 1), got {s.diameter_tolerance}")


def validate(cfg) -> None:
    _validate_keys(cfg)
    rec = load(cfg)
    for ms in rec.sets:
        if ms.name == CALIBRATION:
            raise ValueError(f"study.recording: set name {CALIBRATION!r} is taken by the store's calibration group")
        if ms.kind == "zernike" and not 2 <= ms.noll <= int(cfg.system.n_modes) + 1:
            raise ValueError(f"study.recording: set {ms.name!r} has noll {ms.noll}, outside the reconstructor's "
                             f"Noll 2..{int(cfg.system.n_modes) + 1} (system.n_modes)")
    n = _n_fft(cfg, rec)
    if n < 2 * pupil_grid_size(rec, float(cfg.study.diameter_tolerance)):
        raise ValueError(f"system.q: an FFT grid of {n} px cannot hold the {rec.diameter_px:g}-px pupil twice over")
    # Every refusal of the calibration happens here, before anything is written (about a second).
    calibrate_only(rec, n, diameter_tolerance=float(cfg.study.diameter_tolerance))


def _n_fft(cfg, rec) -> int:
    return fft_length(rec.pupil_px, cfg.system.q, cfg.system.fft_size)


def fft_lengths(cfg) -> dict:
    """The calibrated model's FFT length (the recording's pupil sampling at ``system.q``)."""
    return {"model": _n_fft(cfg, load(cfg))}


def _iterations(cfg) -> list:
    return sorted(set(int(k) for k in cfg.study.record_at) | {int(cfg.study.n_iter)})


# -- layout ----------------------------------------------------------------------------------

def groups(cfg) -> dict:
    rec = load(cfg)
    p = rec.pupil_px
    rows, cols = rec.detector_shape
    n_cal = worker_cached(("bench-grid", rec.digest, float(cfg.study.diameter_tolerance)),   # every batch asks
                          lambda: pupil_grid_size(rec, float(cfg.study.diameter_tolerance)))
    cal_axis = np.arange(n_cal) - (n_cal - 1) / 2
    scalar = lambda desc, units="1": Variable((), units=units, description=desc)  # noqa: E731
    common = {
        "pupil": Variable(("y", "x"), units="1", description="kept model's pupil amplitude on its grid "
                                                             "(detector pixels from its centre)"),
        "pupil_diameter": scalar("fitted pupil diameter", "px"),
        "pupil_diameter_calibrated": scalar("pupil diameter from the pupil frames", "px"),
        "reference_residual_nominal": scalar("relative L2 of a nominal model's flat image vs reference"),
        "reference_residual_before": scalar("relative L2 of the calibrated model's flat image vs reference"),
        "reference_residual_after": scalar("relative L2 of the kept model's flat image vs reference"),
        "fit_evaluations": Variable((), dtype=np.int32, description="residual evaluations of the fit"),
        "reference_residual_fitted": scalar("relative L2 of the least-squares fit's flat image vs reference, "
                                            "kept or not (NaN without a fit)"),
        "model_kept": Variable((), dtype=np.int8, description="the model the recording is replayed through, the "
                               "one of lowest reference residual: " +
                               ", ".join(f"{k} {m}" for k, m in enumerate(MODELS))),
        "fit_limit_reached": Variable((), dtype=np.int8, description="1: the fit stopped at study.fit_max_nfev "
                                      "evaluations, not at a minimum"),
        "n_modes_supported": Variable((), dtype=np.int32, description="independent Zernike modes the calibrated "
                                      "pupil carries (of system.n_modes)"),
        "reference": Variable(("row", "col"), units="count", description="measured reference, dark subtracted"),
        "reference_model_before": Variable(("row", "col"), units="count", description="calibrated model, flat"),
        "reference_model_after": Variable(("row", "col"), units="count", description="kept model, flat"),
    }
    coords = {"axis": np.asarray(["x", "y"]), "y": cal_axis, "x": cal_axis, "row": np.arange(rows),
              "col": np.arange(cols)}
    if rec.sensor == "zernike":
        variables = {**common,
            "pupil_variance": Variable(("y", "x"), units="1", description="intensity the pupil's pixels hold "
                                       "beyond their mean amplitude squared (edges crossing them)"),
            "pupil_centre": Variable(("axis",), units="px", description="located centre of the clear pupil"),
            "dot_diameter": scalar("fitted dot diameter", "lambda/D"),
            "dot_phase": scalar("fitted phase delay of the dot", "rad"),
            "dot_offset": Variable(("axis",), units="lambda/D", description="fitted dot centre from the PSF"),
            "dot_diameter_nominal": scalar("the manifest's dot diameter", "lambda/D"),
            "dot_phase_nominal": scalar("the manifest's dot phase", "rad"),
        }
    else:
        variables = {**common,
            "gap_depth": scalar("fitted depth of the measured gaps (1: as measured, 0: none)"),
            "face_tilts": Variable(("face", "axis"), units="px", description="fitted image displacement per face"),
            "face_tilts_calibrated": Variable(("face", "axis"), units="px", description="from the pupil positions"),
            "pupil_centres": Variable(("face", "axis"), units="px", description="measured pupil-image centres"),
            "face_levels": Variable(("face",), description="pupil-frame interior level per face / their mean"),
            "apex_offset": Variable(("axis",), units="lambda/D", description="fitted PSF position on the apex"),
            "pupil_scale": scalar("fitted magnification of the calibrated pupil"),
            "pupil_residual_before": Variable(("face",), description="relative L2 of the model's pupil frames"),
            "pupil_residual_after": Variable(("face",), description="the same after the fit"),
        }
        coords = {"face": np.asarray(face_labels(rec)), **coords}
    out = {CALIBRATION: Group(coords=coords, case_dims=(), batch_dim=None, variables=variables)}
    its = np.asarray(_iterations(cfg))
    yx = {"y": pupil_axis(p), "x": pupil_axis(p)}
    for ms in rec.sets:
        if ms.kind == "zernike":
            zv = {
                "measured_gs": Variable(("amplitude",), units="rad", description="GS + unwrap, injected mode"),
                "measured_gs_wrapped": Variable(("amplitude",), units="rad", description="GS without unwrapping"),
                "measured_linear": Variable(("amplitude",), units="rad", description="linear reconstructor"),
                "image_residual": Variable(("amplitude",), description="fitted model's image of GS vs frame"),
            }
            if rec.sensor == "zernike":
                zv.update(ANALYTIC_ZERNIKE_SET)
            out[ms.name] = Group(coords={"amplitude": ms.amplitudes}, case_dims=("amplitude",), batch_dim="amplitude",
                                 variables=zv)
            continue
        v = {
            "phase_gs": Variable(("frame", "y", "x"), units="rad", description=f"GS + unwrap, {cfg.study.n_iter} it."),
            "phase_linear": Variable(("frame", "y", "x"), units="rad", description="linear reconstructor"),
            "image_residual": Variable(("frame",), description="fitted model's image of phase_gs vs frame"),
            "certificate_gs": Variable(("frame",), description=CERTIFICATE_DESCRIPTION.format("phase_gs")),
            "stagnated_gs": Variable(("frame",), dtype="bool", description=STAGNATED_DESCRIPTION),
            "phase_gs_iter": Variable(("frame", "iteration", "y", "x"), units="rad", description="GS + unwrap"),
            "phase_gs_wrapped_iter": Variable(("frame", "iteration", "y", "x"), units="rad", description="GS"),
            "phase_gs_projected": Variable(("frame", "y", "x"), units="rad",
                                           description=f"GS at {its[-1]} it. projected on the modes"),
            "frame_measured": Variable(("frame", "row", "col"), units="count", description="dark subtracted"),
            "frame_model": Variable(("frame", "row", "col"), units="count",
                                    description="fitted model's image of phase_gs"),
        }
        if ms.truth is not None:
            v.update({
                "truth": Variable(("frame", "y", "x"), units="rad", description="injected phase"),
                "truth_projected": Variable(("frame", "y", "x"), units="rad", description="truth on the modes"),
                "error_gs": Variable(("frame",), description="eps of phase_gs, full pupil"),
                "error_linear": Variable(("frame",), description="eps of phase_linear, full pupil"),
                "error_gs_interior": Variable(("frame",), description="eps on the pupil eroded by error_erosion_px"),
                "error_linear_interior": Variable(("frame",), description="eps on the eroded pupil"),
                "error_gs_iter": Variable(("frame", "iteration"), description="eps of GS + unwrap, full pupil"),
            })
        if rec.sensor == "zernike":
            v.update(ANALYTIC_PHASE_SET)
            if ms.truth is not None:
                v.update(ANALYTIC_ERRORS)
        for sv in cfg.study.get("solvers") or ():
            v.update({
                f"phase_{sv}": Variable(("frame", "y", "x"), units="rad",
                                        description=f"{sv} within {cfg.study.n_iter} iteration-equivalents"),
                f"image_residual_{sv}": Variable(("frame",), description=f"fitted model's image of phase_{sv}"),
                f"cost_{sv}": Variable(("frame", "iteration"), units="iteration-equivalents",
                                       description=f"what {sv} spent at each budget (iteration: the budget)"),
                f"certificate_{sv}": Variable(("frame",), description=CERTIFICATE_DESCRIPTION.format(f"phase_{sv}")),
                f"stagnated_{sv}": Variable(("frame",), dtype="bool", description=STAGNATED_DESCRIPTION),
            })
            if ms.truth is not None:
                v.update({
                    f"error_{sv}": Variable(("frame",), description=f"eps of phase_{sv}, full pupil"),
                    f"error_{sv}_interior": Variable(("frame",), description="eps on the eroded pupil"),
                    f"error_{sv}_iter": Variable(("frame", "iteration"),
                                                 description=f"eps of {sv} at each budget (iteration-equivalents)"),
                    f"error_{sv}_iter_interior": Variable(("frame", "iteration"),
                                                          description="the same on the eroded pupil"),
                })
        if ms.focal_frames is not None:
            v.update({
                "phase_fgs": Variable(("frame", "y", "x"), units="rad", description="f-GS + unwrap"),
                "image_residual_fgs": Variable(("frame",), description="fitted model's image of phase_fgs"),
            })
            if ms.truth is not None:
                v.update({
                    "error_fgs": Variable(("frame",), description="eps of phase_fgs, full pupil"),
                    "error_fgs_interior": Variable(("frame",), description="eps on the eroded pupil"),
                    "error_fgs_iter": Variable(("frame", "iteration"), description="eps of f-GS + unwrap"),
                })
        out[ms.name] = Group(coords={"frame": np.arange(ms.frames.shape[0]), "iteration": its, **yx,
                                     "row": np.arange(rows), "col": np.arange(cols)},
                             case_dims=("frame",), batch_dim="frame", variables=v)
    return out


#: A Zernike WFS recording's analytic-formula variables (N'Diaye et al. on the calibrated model).
ANALYTIC_ZERNIKE_SET = {
    "measured_analytic": Variable(("amplitude",), units="rad", description="N'Diaye's formula, injected mode"),
    "clipped_analytic": Variable(("amplitude",), dtype=np.int32, description="pupil pixels beyond the formula's "
                                 "turning point (root taken there)"),
}
ANALYTIC_PHASE_SET = {
    "phase_analytic": Variable(("frame", "y", "x"), units="rad", description="N'Diaye's formula"),
    "clipped_analytic": Variable(("frame",), dtype=np.int32, description="pupil pixels beyond the formula's "
                                 "turning point"),
}
ANALYTIC_ERRORS = {
    "error_analytic": Variable(("frame",), description="eps of phase_analytic, full pupil"),
    "error_analytic_interior": Variable(("frame",), description="eps on the eroded pupil"),
}


# -- calibration and matrices (built once, before the batches) -------------------------------

def _cal_payload(cfg) -> dict:
    s = cfg.system
    return {"kind": "bench-calibration", "recording": load(cfg).digest, "q": s.q, "fft_size": s.fft_size,
            "dtype": s.dtype, "fit": bool(cfg.study.fit), "max_nfev": int(cfg.study.fit_max_nfev),
            "diameter_tolerance": float(cfg.study.diameter_tolerance), "procedure": PROCEDURE_VERSION}


def _calibration_chunk(cfg, i, cache=None):
    rec = load(cfg)
    return calibrate_and_fit(rec, _n_fft(cfg, rec), dtype=DTYPES[cfg.system.dtype], fft_backend=cpu_backend(cfg.system),
                             fit=bool(cfg.study.fit), max_nfev=int(cfg.study.fit_max_nfev),
                             diameter_tolerance=float(cfg.study.diameter_tolerance), threads=_cores())


def _cores() -> int:
    # The calibration is one task that the batches wait for: its fit may use every core this process has.
    return min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1, 16)


def calibration(cfg, cache) -> tuple:
    """(the kept :class:`Calibration` of the recording, the stored arrays)."""
    a = cache.shared(_calibration_spec(cfg), cfg)
    rec = load(cfg)
    return kept_model(a, rec, _n_fft(cfg, rec), dtype=DTYPES[cfg.system.dtype], fft_backend=cpu_backend(cfg.system)), a


def _im_payload(cfg) -> dict:
    return {**_cal_payload(cfg), "kind": "bench-interaction-matrix", "n_modes": int(cfg.system.n_modes),
            "push_pull": cfg.system.push_pull}


def _replay(cfg, cache) -> BenchReplay:
    kept, _ = calibration(cfg, cache)
    rec = load(cfg)
    return worker_cached(("bench-replay", _im_payload(cfg), cfg.system.unwrap),
                         lambda: BenchReplay(kept, rec.pupil_px, int(cfg.system.n_modes), cfg.system.unwrap))


def _matrix_chunk(cfg, i, cache, n_chunks):
    rp = _replay(cfg, cache)
    # A bench's linear reconstructor uses its measured reference.
    return interaction_chunk(rp.sensor(), rp.basis.modes, len(rp.basis), i, n_chunks, cfg.system.push_pull,
                           reference=rp.cal.reference)


def _calibration_spec(cfg) -> SharedArrays:
    return SharedArrays.whole("bench-calibration", _cal_payload(cfg), _calibration_chunk)


def _im_spec(cfg) -> SharedArrays:
    n = min(MATRIX_CHUNKS, int(cfg.system.n_modes))
    return SharedArrays(name="interaction-matrix", payload=_im_payload(cfg), n_chunks=n,
                        chunk=partial(_matrix_chunk, n_chunks=n), combine=combine_matrix_chunks)


def shared(cfg) -> list:
    """The calibration, then (it reads the calibration) the bench model's interaction matrix."""
    return [_calibration_spec(cfg), _im_spec(cfg)]


def setup(cfg, cache):
    _, arrays = calibration(cfg, cache)
    rp = _replay(cfg, cache)
    m = cache.shared(_im_spec(cfg), cfg)
    linear = LinearReconstructor.from_matrices(m["reference"], m["interaction_matrix"], m.get("command_matrix"))
    return SimpleNamespace(recording=load(cfg), replay=rp, linear=linear, calibration=arrays,
                           interior=erode(rp.truth_pupil, int(cfg.system.error_erosion_px)).astype(float))


# -- the cases -------------------------------------------------------------------------------

def compute(ctx, cfg, region, seeds) -> dict:
    name = region[GROUP]
    if name == CALIBRATION:
        a = ctx.calibration
        common = {"pupil": a["pupil"], "pupil_diameter": a["diameter"] * a.get("scale", 1.0),
                  "pupil_diameter_calibrated": a["diameter_calibrated"],
                  "reference_residual_nominal": a["residual_nominal"],
                  "reference_residual_before": a["residual_before"],
                  "reference_residual_after": a["residual_after"], "reference_residual_fitted": a["residual_fitted"],
                  "model_kept": a["model_kept"], "fit_limit_reached": a["fit_limit_reached"],
                  "n_modes_supported": np.int32(ctx.replay.basis.n_supported), "fit_evaluations": a["nfev"],
                  "reference": ctx.replay.cal.reference, "reference_model_before": a["reference_before"],
                  "reference_model_after": a["reference_after"]}
        if ctx.recording.sensor == "zernike":
            return {**common, "pupil_variance": a["variance"], "pupil_centre": np.asarray(a["centres"])[0],
                    "dot_diameter": a["dot_diameter"], "dot_phase": a["dot_phase"], "dot_offset": a["dot_offset"],
                    "dot_diameter_nominal": a["dot_diameter_nominal"], "dot_phase_nominal": a["dot_phase_nominal"]}
        return {**common, "face_tilts": a["tilts"], "face_tilts_calibrated": a["tilts_calibrated"],
                "pupil_centres": a["centres"], "face_levels": a["levels"], "apex_offset": a["apex_offset"],
                "pupil_scale": a["scale"], "gap_depth": a["gap_depth"],
                "pupil_residual_before": a["pupil_before"][_face_order(ctx)],
                "pupil_residual_after": a["pupil_after"][_face_order(ctx)]}
    ms = ctx.recording.set(name)
    if ms.kind == "zernike":
        return ctx.replay.replay_zernike(ms.frames[region["amplitude"]], ms.noll, int(cfg.study.n_iter), ctx.linear)
    sel = region["frame"]
    truth = None if ms.truth is None else ms.truth[sel]
    out = ctx.replay.replay_screens(
        ms.frames[sel], _iterations(cfg), int(cfg.study.n_iter), ctx.linear, truth=truth, interior=ctx.interior,
        focal_frames=None if ms.focal_frames is None else ms.focal_frames[sel],
        focal_sampling=ctx.recording.focal_sampling)
    for sv in cfg.study.get("solvers") or ():
        out.update(ctx.replay.replay_solver(sv, ms.frames[sel], _iterations(cfg), int(cfg.study.n_iter), truth=truth,
                                            interior=ctx.interior))
    return out


def certificate_summary(ds, name: str) -> dict:
    """A phase set's certificates of ``name``: frames flagged, the median certificate and, with the truth, the
    worst frame's interior eps and how the verdicts follow it (flagged frames above FAILED, unflagged above it,
    flagged below SOLVED)."""
    flagged = ds[f"stagnated_{name}"].values.astype(bool)
    out = {f"stagnated_{name}": int(flagged.sum()),
           f"certificate_{name}": _r(np.median(ds[f"certificate_{name}"].values))}
    if f"error_{name}_interior" in ds:
        e = ds[f"error_{name}_interior"].values
        out.update({f"worst_error_{name}_interior": _r(np.max(e)),
                    f"missed_{name}": int(np.sum((e > FAILED) & ~flagged)),
                    f"false_flags_{name}": int(np.sum((e < SOLVED) & flagged))})
    return out


def _face_order(ctx):
    """Recording order of the pupil frames -> face order (:func:`~pipeline.bench.procedure.face_labels`)."""
    frames = recording_pushes(ctx.recording)
    return [frames.index(q) for q in face_pushes(ctx.recording)]


# -- summary ---------------------------------------------------------------------------------

def _r(v, nd=4):
    v = float(v)
    return round(v, nd) if np.isfinite(v) else None


def summary(tree) -> dict:
    c = tree[CALIBRATION].dataset
    cal = {
        "reference_residual_nominal": _r(c["reference_residual_nominal"]),
        "reference_residual_before": _r(c["reference_residual_before"]),
        "reference_residual_after": _r(c["reference_residual_after"]),
        "pupil_diameter": _r(c["pupil_diameter"], 3),
        "pupil_diameter_calibrated": _r(c["pupil_diameter_calibrated"], 3),
    }
    if "dot_diameter" in c:
        sensor = "zernike"
        cal.update({"pupil_centre": [_r(v, 3) for v in c["pupil_centre"].values],
                    "dot_diameter": _r(c["dot_diameter"]), "dot_phase": _r(c["dot_phase"]),
                    "dot_offset": [_r(v, 4) for v in c["dot_offset"].values],
                    "dot_diameter_nominal": _r(c["dot_diameter_nominal"]),
                    "dot_phase_nominal": _r(c["dot_phase_nominal"])})
    else:
        faces = [str(f) for f in c["face"].values]
        sensor = "pyramid" if len(faces) == 4 else "pyramid3"
        cal.update({
            "pupil_scale": _r(c["pupil_scale"], 5), "gap_depth": _r(c["gap_depth"], 3),
            "face_tilts": {f: [_r(v, 3) for v in c["face_tilts"].values[i]] for i, f in enumerate(faces)},
            "pupil_centres": {f: [_r(v, 3) for v in c["pupil_centres"].values[i]] for i, f in enumerate(faces)},
            "apex_offset": [_r(v, 4) for v in c["apex_offset"].values],
            "face_levels": {f: _r(c["face_levels"].values[i]) for i, f in enumerate(faces)},
            "pupil_residual_before": _r(np.mean(c["pupil_residual_before"].values)),
            "pupil_residual_after": _r(np.mean(c["pupil_residual_after"].values))})
    cal.update({
        "fit_evaluations": int(c["fit_evaluations"]),
        "reference_residual_fitted": _r(c["reference_residual_fitted"]),
        "model_kept": MODELS[int(c["model_kept"])],
        "fit_limit_reached": bool(int(c["fit_limit_reached"])),
        "n_modes_supported": int(c["n_modes_supported"]),
    })
    out = {"sensor": sensor, "calibration": cal, "sets": {}}
    if out["calibration"]["fit_limit_reached"]:
        log.warning("bench_replay: the model fit stopped at its evaluation limit (%d evaluations, "
                    "study.fit_max_nfev), not at a minimum; the %s model is kept (reference residual %s)",
                    out["calibration"]["fit_evaluations"], out["calibration"]["model_kept"],
                    out["calibration"]["reference_residual_after"])
    for name in sorted(tree.children):           # a zarr group lists its children in no fixed order
        if name == CALIBRATION:
            continue
        node = tree[name]
        ds = node.dataset
        if "measured_gs" in ds:
            a = ds["amplitude"].values
            out["sets"][node.name] = {"kind": "zernike", "linear_range": {
                "gs": linear_range(a, ds["measured_gs"].values),
                "gs_wrapped": linear_range(a, ds["measured_gs_wrapped"].values),
                "linear": linear_range(a, ds["measured_linear"].values)},
                "image_residual": _r(np.median(ds["image_residual"].values))}
            if "measured_analytic" in ds:
                out["sets"][node.name]["linear_range"]["analytic"] = linear_range(a, ds["measured_analytic"].values)
                out["sets"][node.name]["clipped_analytic"] = int(ds["clipped_analytic"].values.max())
            continue
        s = {"kind": "phase", "n_frames": int(ds.sizes["frame"])}
        for v in ("error_gs", "error_linear", "error_gs_interior", "error_linear_interior", "image_residual",
                  "error_fgs", "error_fgs_interior", "image_residual_fgs", "error_analytic", "error_analytic_interior"):
            if v in ds:
                s[v] = _r(np.median(ds[v].values))
        if "clipped_analytic" in ds:
            s["clipped_analytic"] = int(np.median(ds["clipped_analytic"].values))
        solvers = sorted(str(v)[len("phase_"):] for v in ds.data_vars if str(v).startswith("phase_")
                         and f"cost_{str(v)[len('phase_'):]}" in ds)
        for sv in solvers:
            for v in (f"error_{sv}", f"error_{sv}_interior", f"image_residual_{sv}"):
                if v in ds:
                    s[v] = _r(np.median(ds[v].values))
        for sv in ["gs", *solvers]:
            if f"stagnated_{sv}" in ds:
                s.update(certificate_summary(ds, sv))
        for v in ("error_gs_iter", "error_fgs_iter", *(f"error_{sv}_iter" for sv in solvers),
                  *(f"error_{sv}_iter_interior" for sv in solvers)):
            if v in ds:
                s[v] = {str(int(i)): _r(np.median(ds[v].sel(iteration=i).values)) for i in ds["iteration"].values}
        out["sets"][node.name] = s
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
        "missed_*": f"frames whose interior eps exceeds {FAILED} that the certificate does not flag",
        "false_flags_*": f"frames whose interior eps is below {SOLVED} that the certificate flags",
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
    out["paper"] = PAPER
    return out


STUDY = Study(name="bench_replay", schema=BenchReplayConfig, coords=None, case_dims=(), batch_dim=None,
              variables=None, setup=setup, compute=compute, summary=summary, figures=figures.make,
              validate=validate, shared=shared, groups=groups, prepare=prepare, fingerprint=fingerprint,
              **study_hooks(fft_lengths),
              paper=PAPER, claims=CLAIMS, report=solvers_table)
