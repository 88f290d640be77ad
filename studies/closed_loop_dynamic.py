"""Closed loop on moving turbulence (beyond the paper): frozen flow, loop delay, GS iterations per frame.

The paper closes the loop on a static screen and suggests cutting the GS
iterations "once in the residual phases regime". Here a frozen-flow von
Kármán layer (``telescope.diameter``, ``loop.wind_speed``) moves across the
pupil between frames (``loop.frame_rate``); each frame's correction reaches
the DM ``loop.delay`` frames later. The DM, its registration, the zonal
matrix and the integrator (stroke, leak, anti-windup) are those of
``closed_loop`` (:mod:`pipeline.control.loop_system`; :mod:`studies.loop_calibration`
caches the same keys, so one study's calibration serves the other). Controllers:

- ``linear``: the zonal push-pull matrix's pseudo-inverse (it spends no GS
  iteration: its loop is run once and stored at every ``iterations_per_frame``);
- ``gs``: GS + unwrap, warm-started from the prediction of the previous frame
  (``gs.warm_start``, the ``predicted`` start the static loop showed stable),
  ``gs.bootstrap_iterations`` for the first ``gs.bootstrap_steps`` frames, then
  each of ``gs.iterations_per_frame``;
- ``gs_qn``, ``raar``, ``ml`` (the solvers beyond GS, :mod:`pipeline.reconstruct.solvers`): the same
  schedule and warm start in iteration-equivalents (4 FFTs = one GS iteration): at equal
  ``iterations_per_frame`` a frame costs what GS's does. In no default list.

The long-exposure Strehl is the peak of the focal camera's image averaged
over the frames after ``settle_steps``, over the unaberrated peak. The cost
of a frame's reconstruction is timed on the machine that ran the case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np
import yaml

from pipeline.atmosphere import frozen_flow_reach, frozen_flow_travel
from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.control.loop_system import (ControllerConfig, DMConfig, LoopConfig, RegistrationConfig, TelescopeConfig,
                                          camera_axis, loop_checks, travel)
from pipeline.control.registration import PARAMETERS
from pipeline.control.timing import time_frame
from pipeline.figures import closed_loop_dynamic as figures
from pipeline.system import pupil_axis, validate_system
from pipeline.claims.closed_loop_dynamic import PAPER
from pipeline.figures.closed_loop_dynamic import KEEP_UP, report_table
import studies.loop_calibration as calibration
from studies.common import FFT_HOOKS, SOLVER_RECONSTRUCTORS

CONTROLLERS = ("linear", "gs") + SOLVER_RECONSTRUCTORS
WARM_STARTS = ("predicted", "detector", "none")
#: Repeats of the reconstruction timing (the fastest is kept: the others met a busy core).
TIMING_REPEATS = 5


def _frame_controller() -> ControllerConfig:
    """The loop at the cost of its GS iterations: ``wls_fast`` unwrapping, the linear controller's command matrix
    over the pixels it reads, in float32 (``closed_loop``, on a static screen, keeps the paper's frame)."""
    return ControllerConfig(unwrap="wls_fast", linear_energy=1e-6)


@dataclass
class GSLoopConfig:
    """The gs controller: GS iterations per frame, bootstrap and warm start."""

    # GS iterations per frame after the bootstrap, one loop each
    iterations_per_frame: List[int] = field(default_factory=lambda: [1, 2, 5, 10, 25])
    bootstrap_iterations: int = 25    # per frame while the loop closes on the full turbulence
    bootstrap_steps: int = 10         # frames at bootstrap_iterations (the static loop's ~10 steps to converge)
    warm_start: str = "predicted"     # predicted | detector (gs only) | none


@dataclass
class ClosedLoopDynamicConfig(StudyConfig):
    name: str = "closed_loop_dynamic"
    d_over_r0: List[float] = field(default_factory=lambda: [16.0, 32.0])   # D/r0 of the moving layer
    n_steps: int = 200                # loop steps, frames
    settle_steps: int = 50            # frames left out of the long exposure (bootstrap and settling)
    gain: float = 0.5                 # integrator gain
    # linear | gs | the solvers gs_qn, raar, ml (gs's schedule, in iteration-equivalents per frame)
    controllers: List[str] = field(default_factory=lambda: ["linear", "gs"])
    gs: GSLoopConfig = field(default_factory=GSLoopConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    telescope: TelescopeConfig = field(default_factory=TelescopeConfig)
    push_pull: float = 0.05           # actuator push-pull of the linear interaction matrix, rad
    linear_im_on: str = "simulator"   # simulator (as on a bench) | model (registered DM, reconstruction model)
    im_photons: Optional[float] = None   # photons per interaction-matrix frame; None: a noise-free matrix
    im_frames: int = 1                # frames averaged per push and per pull (and for the reference)
    camera_sampling: float = 2.3      # focal camera, times Nyquist (SEAL: 2.3)
    camera_px: int = 128              # focal camera, pixels across
    photons: Optional[float] = None   # photons per loop frame (Poisson); None: noise-free
    dm: DMConfig = field(default_factory=DMConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    controller: ControllerConfig = field(default_factory=_frame_controller)
    batch_size: int = 5               # iterations_per_frame values per task (one linear loop serves them all)


def validate(cfg) -> None:
    validate_system(cfg.system)
    s = cfg.study
    ipf = list(s.gs.iterations_per_frame)
    calibration.refuse(cfg, [
        ("d_over_r0", len(s.d_over_r0) > 0 and min(s.d_over_r0) > 0 and len(set(s.d_over_r0)) == len(s.d_over_r0),
         "needs distinct values > 0"),
        ("n_steps", s.n_steps >= 1, "must be >= 1"),
        ("settle_steps", 0 <= s.settle_steps < s.n_steps, "must be in [0, n_steps)"),
        ("controllers", len(s.controllers) > 0 and set(s.controllers) <= set(CONTROLLERS)
         and len(set(s.controllers)) == len(s.controllers), f"needs distinct values from {CONTROLLERS}"),
        ("gs.iterations_per_frame", len(ipf) > 0 and min(ipf) >= 1 and len(set(ipf)) == len(ipf),
         "needs distinct iteration counts >= 1"),
        ("gs.bootstrap_iterations", s.gs.bootstrap_iterations >= 1, "must be >= 1"),
        ("gs.bootstrap_steps", 0 <= s.gs.bootstrap_steps <= s.n_steps, "must be in [0, n_steps]"),
        ("gs.warm_start", s.gs.warm_start in WARM_STARTS, f"must be one of {WARM_STARTS}"),
        ("gs.warm_start", s.gs.warm_start != "detector" or not set(s.controllers) & set(SOLVER_RECONSTRUCTORS),
         f"'detector' is GS's alone: the solvers' controllers ({', '.join(SOLVER_RECONSTRUCTORS)}) start from "
         "'predicted' or 'none'"),
        ("loop.frame_rate", s.loop.frame_rate > 0, "must be > 0 (Hz)"),
        ("loop.wind_speed", s.loop.wind_speed >= 0, "must be >= 0 (m/s)"),
        ("loop.delay", s.loop.delay in (1, 2), "must be 1 or 2 (frames)"),
        ("telescope.diameter", s.telescope.diameter > 0, "must be > 0 (m)"),
        ("loop.wind_speed", travel(s, int(s.n_steps)) <= frozen_flow_reach(),
         f"moves the screen {travel(s, int(s.n_steps)):.2f} pupil diameters in n_steps frames, beyond the "
         f"{frozen_flow_reach():g} its layer holds before repeating (lower it, or n_steps, or raise "
         "loop.frame_rate)"),
    ] + loop_checks(s))


# -- the dataset ------------------------------------------------------------------------------


def coords(cfg) -> dict:
    s, p = cfg.study, int(cfg.system.pupil_px)
    return {"controller": np.asarray(list(s.controllers)),
            "iterations_per_frame": np.asarray(list(s.gs.iterations_per_frame), dtype=np.int32),
            "d_over_r0": np.asarray(list(s.d_over_r0), dtype=float), "step": np.arange(int(s.n_steps) + 1),
            "fy": camera_axis(s), "fx": camera_axis(s), "dm_param": np.asarray(PARAMETERS),
            "y": pupil_axis(p), "x": pupil_axis(p)}


_CASE = ("controller", "iterations_per_frame", "d_over_r0")


def variables(cfg) -> dict:
    V = Variable
    lin = " (linear: the same loop at every iterations_per_frame: it spends none)"
    return {
        "residual_rms": V(_CASE + ("step",), units="rad",
                          description="rms residual phase over the pupil, piston removed, at each frame (0: open)"
                          + lin),
        "strehl": V(_CASE + ("step",), units="1", description="short-exposure focal-camera peak over the "
                                                              "unaberrated peak, at each frame" + lin),
        "saturated_actuators": V(_CASE + ("step",), dtype=np.int32, units="1",
                                 description="actuators at the stroke's limit at each frame"),
        "gs_iterations": V(_CASE + ("step",), dtype=np.int32, units="1",
                           description="GS iterations spent on each frame's measurement (a solver: "
                                       "iteration-equivalents, rounded up; 0 before the first)"),
        "long_exposure_strehl": V(_CASE, units="1",
                                  description="peak of the focal-camera image averaged over the frames after "
                                              "settle_steps, over the unaberrated peak"),
        "psf_long": V(_CASE + ("fy", "fx"), units="1",
                      description="the focal-camera image averaged over the frames after settle_steps, in units "
                                  "of the unaberrated peak"),
        "reconstruction_seconds": V(("controller", "iterations_per_frame"), units="s",
                                    description="fastest of several timings of the reconstruction of its "
                                                "loop's last frame (GS + unwrap + projection, or the command "
                                                "matrix) on the machine that ran it: a timing, not reproduced "
                                                "by a rerun",
                                    reproducible=False),
        "gs_seconds": V(("controller", "iterations_per_frame"), units="s",
                        description="of reconstruction_seconds, the GS iterations alone (a solver's: its "
                                    "solve, its unwrapping included; NaN: linear)",
                        reproducible=False),
        "fitting_rms": V(("d_over_r0", "step"), units="rad",
                         description="residual of the true DM's least-squares fit of each frame's screen"),
        "open_loop_rms": V(("d_over_r0", "step"), units="rad",
                           description="rms of each frame's uncorrected screen"),
        **calibration.registration_variables(),
    }


# -- the loops --------------------------------------------------------------------------------

def _schedule(cfg, n: int) -> tuple:
    g = cfg.study.gs
    return (int(g.bootstrap_iterations),) * int(g.bootstrap_steps) + (int(n),)


def _controller(ctx, cfg, name, n):
    warm = cfg.study.gs.warm_start
    return ctx.controller(name, _schedule(cfg, n), warm=False if warm == "none" else str(warm))


def _loop(ctx, cfg, name, n, screen, seeds, floor=None):
    """One loop on ``screen`` (frame index -> phase): (run_loop's output, long-exposure PSF, controller);
    ``floor`` (a list) receives each frame's (DM fitting residual, open-loop rms)."""
    observe, controller = ctx.observer(settle=int(cfg.study.settle_steps)), _controller(ctx, cfg, name, n)
    # the same photon draws for every iterations_per_frame of a controller
    out = ctx.run(screen, controller, observe, seeds.shared["noise"].flat[0], int(cfg.study.loop.delay), floor=floor)
    return out, observe.long_exposure(), controller


def compute(ctx, cfg, region, seeds) -> dict:
    s, sys = cfg.study, ctx.sys
    ci = int(np.arange(len(s.controllers))[region["controller"]][0])
    ki = [int(k) for k in np.arange(len(s.gs.iterations_per_frame))[region["iterations_per_frame"]]]
    di = int(np.arange(len(s.d_over_r0))[region["d_over_r0"]][0])
    name, d_over_r0 = str(s.controllers[ci]), float(s.d_over_r0[di])
    flow = ctx.frozen_flow(d_over_r0, seeds.shared["screen"].flat[0])
    frames = {}   # every loop of the batch sees the same frames: made once

    def screen(k):
        if k not in frames:
            frames[k] = flow(k)
        return frames[k]

    runs, floor = [], ([] if ci == 0 and ki[0] == 0 else None)   # one case per D/r0 records the floor
    for k in ki:
        n = int(s.gs.iterations_per_frame[k])
        if name == "linear" and runs:      # no GS iteration: one loop serves every iterations_per_frame
            runs.append(runs[0])
            continue
        runs.append(_loop(ctx, cfg, name, n, screen, seeds, floor if not runs else None))
    per_step = {"residual_rms": "rms", "strehl": "strehl", "saturated_actuators": "saturated",
                "gs_iterations": "iterations"}
    values = {v: np.stack([r[0][key] for r in runs])[None, :, None] for v, key in per_step.items()}
    values["saturated_actuators"] = values["saturated_actuators"].astype(np.int32)
    values["gs_iterations"] = values["gs_iterations"].astype(np.int32)
    values["psf_long"] = np.stack([r[1] for r in runs])[None, :, None].astype(np.float32)
    values["long_exposure_strehl"] = values["psf_long"].max(axis=(-2, -1))
    if di == 0:   # timed once per (controller, iterations_per_frame), on its loop's last frame
        last, timed = int(s.n_steps), {}
        for k, r in zip(ki, runs):
            if id(r) not in timed:   # the linear loop once
                image = sys.simulator.image(screen(last) + ctx.dm_true.phase(r[0]["commands"][last]))
                t = time_frame(r[2], image, int(s.gs.iterations_per_frame[k]), TIMING_REPEATS)
                timed[id(r)] = (t["total"], t["reconstruction"] if r[2].kind != "linear" else np.nan)
        t = np.array([timed[id(r)] for r in runs])
        values["reconstruction_seconds"], values["gs_seconds"] = t[None, :, 0], t[None, :, 1]
    if floor is not None:
        values["fitting_rms"] = np.array([[f for f, _ in floor]])
        values["open_loop_rms"] = np.array([[o for _, o in floor]])
        if di == 0:
            values.update(ctx.registration_values())
    return values


# -- summary ----------------------------------------------------------------------------------

_r = calibration.rounded


def summary(ds) -> dict:
    study = yaml.safe_load(ds.attrs["config"])["study"]
    settle = int(study["settle_steps"])
    after = ds["step"] > settle
    lp, tel = study["loop"], study["telescope"]
    last = int(ds["step"].values[-1])
    travel = [frozen_flow_travel(lp["wind_speed"], lp["frame_rate"], tel["diameter"], k) for k in (1, last)]
    out = {"frame_rate_hz": lp["frame_rate"], "wind_speed_m_s": lp["wind_speed"], "delay_frames": lp["delay"],
           "diameter_m": tel["diameter"], "settle_steps": settle, "last_step": last,
           "shift_per_frame_m": _r(lp["wind_speed"] / lp["frame_rate"], 6),
           "shift_per_frame_px": _r(travel[0] * ds.sizes["x"], 4), "travel_pupils": _r(travel[1], 4),
           "bootstrap": {"iterations": study["gs"]["bootstrap_iterations"], "steps": study["gs"]["bootstrap_steps"]},
           "calibration": calibration.calibration_summary(study), "rows": [], "fewest_iterations_per_frame": {},
           "reconstruction_seconds": {}, "gs_seconds": {}, "sustainable_frame_rate_hz": {}}
    ipf = [int(v) for v in ds["iterations_per_frame"].values]
    for c in ds["controller"].values:
        for k in (ipf[:1] if str(c) == "linear" else ipf):
            t = float(ds["reconstruction_seconds"].sel(controller=c, iterations_per_frame=k))
            key = "linear" if str(c) == "linear" else f"{c}_{k}"
            out["reconstruction_seconds"][key] = _r(t, 6)
            if key != "linear":
                out["gs_seconds"][key] = _r(ds["gs_seconds"].sel(controller=c, iterations_per_frame=k), 6)
            out["sustainable_frame_rate_hz"][key] = _r(1 / t, 1) if t > 0 else None
    for d in ds["d_over_r0"].values:
        fit = float(ds["fitting_rms"].sel(d_over_r0=d).where(after).mean())
        fit2 = float((ds["fitting_rms"].sel(d_over_r0=d).where(after) ** 2).mean())
        for c in ds["controller"].values:
            for k in (ipf[:1] if str(c) == "linear" else ipf):
                sel = dict(controller=c, iterations_per_frame=k, d_over_r0=d)
                r = ds["residual_rms"].sel(**sel).where(after)
                row = {"controller": str(c), "iterations_per_frame": None if str(c) == "linear" else k,
                       "d_over_r0": float(d), "long_exposure_strehl": _r(ds["long_exposure_strehl"].sel(**sel)),
                       "residual_rms": _r(r.mean()), "residual_rms_max": _r(r.max()),
                       "beyond_fitting_rms": _r(math.sqrt(max(float((r**2).mean()) - fit2, 0.0))),
                       "mean_strehl": _r(ds["strehl"].sel(**sel).where(after).mean()),
                       "saturated_max": int(ds["saturated_actuators"].sel(**sel).max()),
                       "fitting_rms": _r(fit),
                       "reconstruction_seconds": out["reconstruction_seconds"][
                           "linear" if str(c) == "linear" else f"{c}_{k}"]}
                out["rows"].append(row)
        for c in ds["controller"].values:
            fewest = _fewest(out["rows"], str(c), float(d))
            if str(c) == "gs" and fewest is not _NOT_RUN:
                out["fewest_iterations_per_frame"][f"{float(d):g}"] = fewest
            elif str(c) in SOLVER_RECONSTRUCTORS:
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


STUDY = Study(name="closed_loop_dynamic", schema=ClosedLoopDynamicConfig, coords=coords, case_dims=_CASE,
              batch_dim="iterations_per_frame", variables=variables, setup=calibration.loop_system, compute=compute,
              summary=summary,
              figures=figures.make, validate=validate, shared=calibration.shared, **FFT_HOOKS,
              draws={"screen": ("d_over_r0",), "noise": ("controller", "d_over_r0")}, paper=PAPER,
              report=report_table)
