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

from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from pipeline.atmosphere import frozen_flow_reach
from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.control.loop_system import (ControllerConfig, DMConfig, LoopConfig, RegistrationConfig, TelescopeConfig,
                                          camera_axis, loop_checks, travel)
from pipeline.control.registration import PARAMETERS
from pipeline.figures import closed_loop_dynamic as figures
from pipeline.system import pupil_axis, validate_system
from pipeline.claims.closed_loop_dynamic import PAPER
from pipeline.figures.closed_loop_dynamic import report_table
from pipeline.summaries.closed_loop_dynamic import summary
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
    # D/r0 of the moving layer, r0 at system.wavelength
    d_over_r0: List[float] = field(default_factory=lambda: [16.0, 32.0])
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
    # photons per frame of the interaction matrix (the detector's total); None: noise-free
    im_photons: Optional[float] = None
    im_frames: int = 1                # frames averaged per push and per pull (and for the reference)
    camera_sampling: float = 2.3      # focal camera, times Nyquist (SEAL: 2.3)
    camera_px: int = 128              # focal camera, pixels across
    photons: Optional[float] = None   # photons per frame of the loop (the detector's total; Poisson); None: noise-free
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

def _controller(ctx, cfg, name, n):
    """``name``'s controller: ``gs.bootstrap_iterations`` a frame for ``gs.bootstrap_steps`` frames, then ``n``."""
    g = cfg.study.gs
    schedule = (int(g.bootstrap_iterations),) * int(g.bootstrap_steps) + (int(n),)
    return ctx.controller(name, schedule, warm=False if g.warm_start == "none" else str(g.warm_start))


def _loop(ctx, cfg, name, n, screen, seeds, floor=None):
    """One loop on ``screen`` (frame index -> phase): (run_loop's output, long-exposure PSF, controller);
    ``floor`` (a list) receives each frame's (DM fitting residual, open-loop rms)."""
    observe, controller = ctx.observer(settle=int(cfg.study.settle_steps)), _controller(ctx, cfg, name, n)
    # the same photon draws for every iterations_per_frame of a controller
    out = ctx.run(screen, controller, observe, seeds.shared["noise"].flat[0], int(cfg.study.loop.delay), floor=floor)
    return out, observe.long_exposure(), controller


def compute(ctx, cfg, region, seeds) -> dict:
    s = cfg.study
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
                timed[id(r)] = ctx.frame_seconds(r[2], screen(last), r[0]["commands"][last],
                                                 int(s.gs.iterations_per_frame[k]), TIMING_REPEATS)
        t = np.array([timed[id(r)] for r in runs])
        values["reconstruction_seconds"], values["gs_seconds"] = t[None, :, 0], t[None, :, 1]
    if floor is not None:
        values["fitting_rms"] = np.array([[f for f, _ in floor]])
        values["open_loop_rms"] = np.array([[o for _, o in floor]])
        if di == 0:
            values.update(ctx.registration_values())
    return values


STUDY = Study(name="closed_loop_dynamic", schema=ClosedLoopDynamicConfig, coords=coords, case_dims=_CASE,
              batch_dim="iterations_per_frame", variables=variables, setup=calibration.loop_system, compute=compute,
              summary=summary,
              figures=figures.make, validate=validate, shared=calibration.shared, **FFT_HOOKS,
              draws={"screen": ("d_over_r0",), "noise": ("controller", "d_over_r0")}, paper=PAPER,
              report=report_table)
