"""Bench replay (the paper's section 4: Figs. SEAL_img0, SEAL_linearity, SEAL_turbu, SEAL_iteration,
SEAL_linearVSgs): a recording's model calibrated and fitted from the recording alone, every frame
reconstructed by GS + unwrapping (f-GS where PSF-camera frames exist) and by the linear reconstructor
of a push-pull interaction matrix of the fitted model.

``python -m pipeline study=bench_replay study.recording=PATH``. Without ``study.recording`` a
recording is synthesised into ``results_dir/recording`` (:mod:`pipeline.bench.synthesize`, sized
by ``system`` and ``study.synthetic``) and replayed.

The store is a DataTree: ``calibration`` plus one group per set (frames are the cases, batched).
Calibration and fit run once, before the batches, as the engine's shared arrays (then cached:
:mod:`studies.bench_calibration`);
so does the interaction matrix, in parallel chunks of modes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import List, Optional

import numpy as np
from omegaconf import open_dict

from pipeline.bench.calibration import DIAMETER_TOLERANCE
from pipeline.bench.procedure import calibrate_only, pupil_grid_size
from pipeline.bench import stored
from pipeline.bench.stored import CALIBRATION_GROUP
from pipeline.bench.sensors import bench_sensor
from pipeline.bench.synthesize import SynthesisMismatch, SyntheticConfig, spec_from, synthesized
from pipeline.campaign.cache import worker_cached
from pipeline.campaign.study import GROUP, Group, Study, Variable
from pipeline.config import StudyConfig
from studies.fft_plan import study_hooks
from studies.bench_calibration import calibration, load, matrix_spec, n_fft, replay, shared
from pipeline.figures import bench_replay as figures
from pipeline.optics.pupil import erode
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.reconstruct.registry import SOLVER_NAMES, check_names
from pipeline.system import pupil_axis, validate_system
from pipeline.claims.bench_replay import CLAIMS, PAPER
from pipeline.figures.bench_replay import solvers_table
from pipeline.summaries.bench_replay import summary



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

def prepare(cfg):
    """Resolve ``study.recording`` to an absolute path, synthesising the default recording if none."""
    rec = cfg.study.recording
    if rec is None:
        try:
            rec = synthesized(Path(cfg.results_dir).resolve() / "recording", spec_from(cfg.system, cfg.study.synthetic),
                              int(cfg.seed))
        except SynthesisMismatch as exc:
            raise ValueError(f"study.recording: {exc}") from None
        except ValueError as exc:   # its keys are study.synthetic's (or system's: pupil_px, n_modes)
            raise ValueError(f"study.synthetic: {exc}") from None
    with open_dict(cfg):
        cfg.study.recording = str(Path(rec).expanduser().resolve())
    return cfg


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
    if s.recording is None:   # the recording to synthesise: its keys are study.synthetic's
        try:
            spec_from(cfg.system, s.synthetic).check()
        except ValueError as exc:
            key, sep, why = str(exc).partition(": ")
            named = sep and key.replace(".", "").replace("_", "").isalnum()
            raise ValueError(f"study.synthetic.{key}: {why}" if named else f"study.synthetic: {exc}") from None


def validate(cfg) -> None:
    _validate_keys(cfg)
    rec = load(cfg)
    for ms in rec.sets:
        if ms.name == CALIBRATION_GROUP:
            raise ValueError(f"study.recording: set name {CALIBRATION_GROUP!r} is taken by the store's calibration "
                             "group")
        if ms.kind == "zernike" and not 2 <= ms.noll <= int(cfg.system.n_modes) + 1:
            raise ValueError(f"study.recording: set {ms.name!r} has noll {ms.noll}, outside the reconstructor's "
                             f"Noll 2..{int(cfg.system.n_modes) + 1} (system.n_modes)")
    n = n_fft(cfg, rec)
    if n < 2 * pupil_grid_size(rec, float(cfg.study.diameter_tolerance)):
        raise ValueError(f"system.q: an FFT grid of {n} px cannot hold the {rec.diameter_px:g}-px pupil twice over")
    # Every refusal of the calibration happens here, before anything is written (about a second).
    calibrate_only(rec, n, diameter_tolerance=float(cfg.study.diameter_tolerance))


def fft_lengths(cfg) -> dict:
    """The calibrated model's FFT length (the recording's pupil sampling at ``system.q``)."""
    return {"model": n_fft(cfg, load(cfg))}


def _iterations(cfg) -> list:
    return sorted(set(int(k) for k in cfg.study.record_at) | {int(cfg.study.n_iter)})


# -- layout ----------------------------------------------------------------------------------

def groups(cfg) -> dict:
    """The calibration group, then a group per measurement set (its frames, or amplitudes, are the cases)."""
    rec, s = load(cfg), cfg.study
    p, (rows, cols) = rec.pupil_px, rec.detector_shape
    kind = bench_sensor(rec.sensor)
    n_cal = worker_cached(("bench-grid", rec.digest, float(s.diameter_tolerance)),   # every batch asks
                          lambda: pupil_grid_size(rec, float(s.diameter_tolerance)))
    cal_axis = np.arange(n_cal) - (n_cal - 1) / 2
    detector = {"row": np.arange(rows), "col": np.arange(cols)}
    coords = {**kind.calibration_coords(rec), "axis": np.asarray(["x", "y"]), "y": cal_axis, "x": cal_axis, **detector}
    pixels = {a: {"units": "px", "description": f"calibration grid position ({a}) from its centre"} for a in "xy"}
    out = {CALIBRATION_GROUP: Group(coords=coords, case_dims=(), batch_dim=None, coord_attrs=pixels,
                                    variables=_variables({**stored.CALIBRATION, **kind.calibration_variables()}))}
    its = np.asarray(_iterations(cfg))
    for ms in rec.sets:
        if ms.kind == "zernike":   # a Zernike ramp: one mode at several amplitudes
            out[ms.name] = Group(coords={"amplitude": ms.amplitudes}, case_dims=("amplitude",), batch_dim="amplitude",
                                 variables=_variables({**stored.RAMP_SET, **kind.ramp_set_variables()}))
            continue
        truth = ms.truth is not None
        v = {**stored.phase_set(int(s.n_iter), int(its[-1]), truth), **kind.phase_set_variables(truth)}
        for sv in s.get("solvers") or ():
            v.update(stored.solver_set(sv, int(s.n_iter), truth))
        if ms.focal_frames is not None:
            v.update(stored.focal_set(truth))
        out[ms.name] = Group(coords={"frame": np.arange(ms.frames.shape[0]), "iteration": its, "y": pupil_axis(p),
                                     "x": pupil_axis(p), **detector},
                             case_dims=("frame",), batch_dim="frame", variables=_variables(v))
    return out


def _variables(declared: dict) -> dict:
    """The store's variables of a bench sensor kind's declarations (:func:`pipeline.bench.sensors.base.variable`)."""
    return {name: Variable(**d) for name, d in declared.items()}


def setup(cfg, cache):
    _, arrays = calibration(cfg, cache)
    rp = replay(cfg, cache)
    m = cache.shared(matrix_spec(cfg), cfg)
    linear = LinearReconstructor.from_matrices(m["reference"], m["interaction_matrix"], m.get("command_matrix"))
    return SimpleNamespace(recording=load(cfg), replay=rp, linear=linear, calibration=arrays,
                           interior=erode(rp.truth_pupil, int(cfg.system.error_erosion_px)).astype(float))


# -- the cases -------------------------------------------------------------------------------

def compute(ctx, cfg, region, seeds) -> dict:
    name = region[GROUP]
    if name == CALIBRATION_GROUP:
        return stored.calibration_values(ctx.calibration, ctx.replay.cal.reference, ctx.replay.basis.n_supported,
                                         bench_sensor(ctx.recording.sensor), ctx.recording)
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


STUDY = Study(name="bench_replay", schema=BenchReplayConfig, coords=None, case_dims=(), batch_dim=None,
              variables=None, setup=setup, compute=compute, summary=summary, figures=figures.make,
              validate=validate, shared=shared, groups=groups, prepare=prepare, validate_keys=_validate_keys,
              fingerprint=fingerprint,
              **study_hooks(fft_lengths),
              paper=PAPER, claims=CLAIMS, report=solvers_table)
