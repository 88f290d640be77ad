"""Closed-loop study: integrator on a static strong screen, GS vs linear (the paper's Fig. SEAL_psfs, simulated).

The DM (Gaussian influence functions, SEAL's BMC: 24 actuators across the
pupil) is misplaced on purpose relative to its nominal grid and registered as
on SEAL, from four frames of the measurement simulator (central actuator and
waffle, pushed and pulled) reconstructed by GS; the loops run on that
registered DM, never on the true one, whose phase alone the simulator sees.
Controllers, integrator gain ``gain``:

- ``linear``: zonal push-pull interaction matrix, pseudo-inverse. By default
  measured as a bench measures it (each actuator pushed and pulled, seen by the
  simulator: no DM model involved); ``linear_im_on=model`` builds it from the
  registered DM through the reconstruction model instead.
- ``gs``: GS (``gs_iterations``, the paper's 25) + unwrap, least-squares
  projection on the registered influence functions.
- ``gs_warm``: the same with the iteration schedule ``gs_warm_schedule`` and a
  warm start (``warm_start``).
- ``fgs``: f-GS with the focal camera's image, ``fgs_iterations``.
- ``gs_qn``, ``raar``, ``ml`` (the solvers beyond GS, :mod:`pipeline.reconstruct.solvers`): the solver
  within ``gs_iterations`` iteration-equivalents per frame (the cost of ``gs``'s frame), projected as ``gs``;
  ``gs_qn_warm``, ``raar_warm``, ``ml_warm``: with ``gs_warm``'s schedule and its ``predicted`` warm start.
  In no default list.

The integrator (``gain``, ``controller.leak``, ``controller.clip_integrator``)
drives a DM whose driver clips commands to ``dm.stroke`` (rad of wavefront,
±; SEAL's BMC: ±14.8 rad at 635 nm, ``scale=paper``); the stored commands
are the clipped ones. Loop frames are noise-free unless ``photons`` is set
(Poisson noise per frame); the registration frames are noise-free; the
zonal matrix is too unless ``im_photons`` is set (each of its frames the mean
of ``im_frames`` noisy frames, as a bench averages them). Strehl and the
stored PSFs come from the focal camera (``camera_sampling`` times Nyquist,
``camera_px`` across) imaging the fine-grid residual; the residual rms is
over the fine pupil, piston removed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from pipeline.atmosphere import von_karman_screen
from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.control.loop_system import (ControllerConfig, DMConfig, RegistrationConfig, camera_axis, loop_checks,
                                          split_controller)
from pipeline.control.registration import PARAMETERS
from pipeline.figures import closed_loop as figures
from pipeline.system import camera_amplitude, pupil_axis, validate_system
from pipeline.claims.closed_loop import CLAIMS, PAPER
from pipeline.summaries.closed_loop import summary
import studies.loop_calibration as calibration
from studies.common import FFT_HOOKS, SOLVER_RECONSTRUCTORS

#: The solvers beyond GS as controllers: each alone (gs's budget per frame) and warm (gs_warm's schedule).
WARM_SOLVER_CONTROLLERS = tuple(f"{name}_warm" for name in SOLVER_RECONSTRUCTORS)
SOLVER_CONTROLLERS = SOLVER_RECONSTRUCTORS + WARM_SOLVER_CONTROLLERS
CONTROLLERS = ("linear", "gs", "gs_warm", "fgs") + SOLVER_CONTROLLERS
WARM_STARTS = ("predicted", "detector")


@dataclass
class ClosedLoopConfig(StudyConfig):
    name: str = "closed_loop"
    d_over_r0: float = 32.0           # D/r0 of the static screen, r0 at system.wavelength
    n_screens: int = 2                # screens, each closed on by every controller
    n_steps: int = 50                 # loop steps, frames
    report_step: int = 12             # the step the summary reports (the paper's 12 steps)
    gain: float = 0.5                 # integrator gain
    # of linear, gs, gs_warm, fgs, and the solvers gs_qn, raar, ml (each also <solver>_warm)
    controllers: List[str] = field(default_factory=lambda: ["linear", "gs", "gs_warm"])
    gs_iterations: int = 25           # GS iterations per frame of the gs controller (a solver's: equivalents)
    gs_warm_schedule: List[int] = field(default_factory=lambda: [25, 10])   # gs_warm: GS iterations at frame k
    #                                                                         (the last entry repeats)
    warm_start: str = "predicted"     # gs_warm's warm start: predicted | detector (<solver>_warm: predicted)
    fgs_iterations: int = 25          # f-GS iterations per frame of the fgs controller
    target_rms: float = 0.5           # rad: GS iterations spent to reach this residual are summarised
    push_pull: float = 0.05           # actuator push-pull of the linear interaction matrix, rad
    linear_im_on: str = "simulator"   # simulator (as on a bench) | model (registered DM, reconstruction model)
    # photons per frame of the interaction matrix (the detector's total); None: noise-free
    im_photons: Optional[float] = None
    im_frames: int = 1                # frames averaged per push and per pull (and for the reference)
    camera_sampling: float = 2.3      # focal camera, times Nyquist (SEAL: 2.3)
    camera_px: int = 128              # focal camera, pixels across
    # photons per frame of the loop (the detector's total; Poisson); None: noise-free, as the paper's high SNR
    photons: Optional[float] = None
    dm: DMConfig = field(default_factory=DMConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    batch_size: int = 1


def validate(cfg) -> None:
    validate_system(cfg.system)
    s = cfg.study
    calibration.refuse(cfg, [
        ("d_over_r0", s.d_over_r0 > 0, "must be > 0"),
        ("n_screens", s.n_screens >= 1, "must be >= 1"),
        ("n_steps", s.n_steps >= 1, "must be >= 1"),
        ("report_step", 1 <= s.report_step <= s.n_steps, "must be in [1, n_steps]"),
        ("controllers", len(s.controllers) > 0 and set(s.controllers) <= set(CONTROLLERS)
         and len(set(s.controllers)) == len(s.controllers), f"needs distinct values from {CONTROLLERS}"),
        ("gs_iterations", s.gs_iterations >= 1, "must be >= 1"),
        ("gs_warm_schedule", len(s.gs_warm_schedule) > 0 and min(s.gs_warm_schedule) >= 1,
         "needs iteration counts >= 1"),
        ("warm_start", s.warm_start in WARM_STARTS, f"must be one of {WARM_STARTS}"),
        ("fgs_iterations", s.fgs_iterations >= 1, "must be >= 1"),
        ("target_rms", s.target_rms > 0, "must be > 0"),
        ("warm_start", s.warm_start == "predicted" or not set(s.controllers) & set(WARM_SOLVER_CONTROLLERS),
         "a solver's warm controller (<solver>_warm) starts only from the predicted residual"),
    ] + loop_checks(s))


# -- the dataset ------------------------------------------------------------------------------


def coords(cfg) -> dict:
    p = int(cfg.system.pupil_px)
    return {"screen": np.arange(int(cfg.study.n_screens)), "controller": np.asarray(list(cfg.study.controllers)),
            "step": np.arange(int(cfg.study.n_steps) + 1), "fy": camera_axis(cfg.study), "fx": camera_axis(cfg.study),
            "actuator": np.arange(int(cfg.study.dm.actuators_across) ** 2),
            "dm_param": np.asarray(PARAMETERS), "y": pupil_axis(p), "x": pupil_axis(p)}


def variables(cfg) -> dict:
    V = Variable
    return {
        "residual_rms": V(("screen", "controller", "step"), units="rad",
                          description="rms residual phase over the pupil, piston removed, after each step (0: none)"),
        "strehl": V(("screen", "controller", "step"), units="1",
                    description="focal-camera peak over the unaberrated peak"),
        "gs_iterations": V(("controller", "step"), dtype=np.int32, units="1",
                           description="GS iterations spent on each step's reconstruction (a solver: "
                                       "iteration-equivalents, rounded up)"),
        "step_seconds": V(("screen", "controller"), units="s",
                          description="mean wall time of a step: measure, reconstruct, project, update "
                                      "(a timing: the one variable a rerun does not reproduce)",
                          reproducible=False),
        "fitting_rms": V(("screen",), units="rad",
                         description="residual of the true DM's least-squares fit of the screen (fitting limit)"),
        "commands": V(("screen", "controller", "step", "actuator"), units="rad",
                      description="commands on the DM at each step, as its driver clipped them to the stroke "
                                  "(phase at the actuator per unit gain); NaN: an actuator the loop does not drive"),
        "saturated_actuators": V(("screen", "controller", "step"), dtype=np.int32, units="1",
                                 description="actuators at the stroke's limit at each step (0: unlimited stroke)"),
        "psf": V(("controller", "step", "fy", "fx"), units="1",
                 description="focal-camera image of screen 0's residual, in units of the unaberrated peak"),
        "psf_best_flat": V(("fy", "fx"), units="1", description="focal-camera image of a flat wavefront"),
        **calibration.registration_variables(),
    }


# -- the loops --------------------------------------------------------------------------------

def setup(cfg, cache):
    ctx = calibration.loop_system(cfg, cache)
    if "fgs" in cfg.study.controllers:
        ctx.focal_support = camera_amplitude(ctx.sys, np.zeros(ctx.sys.simulator.pupil.shape),
                                             float(cfg.study.camera_sampling))[1]
    return ctx


def _controller(ctx, cfg, name):
    s = cfg.study
    base, warm = split_controller(name)
    if warm:
        return ctx.controller(base, s.gs_warm_schedule, warm=str(s.warm_start))
    return ctx.controller(name, (int(s.fgs_iterations if name == "fgs" else s.gs_iterations),))


def screen(cfg, sys, ss) -> np.ndarray:
    """A static screen on the fine grid from the engine's shared draw ``ss`` (the same for every controller)."""
    return von_karman_screen(sys.simulator.n_pupil, float(cfg.study.d_over_r0), sys.l0_over_d, ss,
                             pupil=sys.simulator.pupil)


def compute(ctx, cfg, region, seeds) -> dict:
    s, sys = cfg.study, ctx.sys
    j = int(np.arange(int(s.n_screens))[region["screen"]][0])
    c_idx = int(np.arange(len(s.controllers))[region["controller"]][0])
    name = str(s.controllers[c_idx])
    fine = screen(cfg, sys, seeds.shared["screen"].flat[0])
    fa = (lambda res: camera_amplitude(sys, res, float(s.camera_sampling))[0]) if name == "fgs" else None
    # noise on the loop's frames (study.photons); registration and matrix are high-SNR calibrations
    out = ctx.run(fine, _controller(ctx, cfg, name), ctx.observer(keep_psf=j == 0), seeds.flat[0], focal_amplitude=fa)
    values = {"residual_rms": out["rms"][None, None], "strehl": out["strehl"][None, None],
              "step_seconds": np.array([[out["seconds"][1:].mean()]]),
              "commands": ctx.grid_commands(out["commands"])[None, None],
              "saturated_actuators": out["saturated"][None, None].astype(np.int32)}
    if j == 0:
        values["gs_iterations"] = out["iterations"][None].astype(np.int32)
        values["psf"] = out["psf"][None].astype(np.float32)
    if c_idx == 0:
        values["fitting_rms"] = np.array([ctx.fitting_rms(fine)])
        if j == 0:
            values.update(ctx.registration_values(), psf_best_flat=(ctx.flat_psf / ctx.peak).astype(np.float32))
    return values


STUDY = Study(name="closed_loop", schema=ClosedLoopConfig, coords=coords, case_dims=("screen", "controller"),
              batch_dim="screen", variables=variables, setup=setup, compute=compute, summary=summary,
              figures=figures.make, validate=validate, shared=calibration.shared,
              **FFT_HOOKS,
              draws={"screen": ("screen",)}, paper=PAPER, claims=CLAIMS)
