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

Loop frames are noise-free unless ``photons`` is set (Poisson noise per
frame); registration frames and the interaction matrix are noise-free
calibrations either way. Strehl and the stored PSFs come from the focal camera (``camera_sampling``
times Nyquist, ``camera_px`` across) imaging the fine-grid residual; the
residual rms is over the fine pupil, piston removed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from types import SimpleNamespace
from typing import List, Optional

import numpy as np
import yaml
from omegaconf import OmegaConf

from pipeline.atmosphere import remove_piston, von_karman_screen
from pipeline.campaign.study import SharedArrays, Study, Variable
from pipeline.config import StudyConfig
from pipeline.control.loop import CommandProjector, GSController, LinearController, run_loop
from pipeline.control.registration import (PARAMETERS, geometry_vector, measure_registration, position_errors,
                                           zonal_matrix_chunk)
from pipeline.figures import closed_loop as figures
from pipeline.noise import NoisySensor
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.focal_camera import psf_camera
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.report import claims as C
from pipeline.system import (MATRIX_CHUNKS, build_system, camera_amplitude, combine_matrix_chunks, plain_config,
                             pupil_axis, validate_system)
from studies.common import FFT_HOOKS

CONTROLLERS = ("linear", "gs", "gs_warm", "fgs")
WARM_STARTS = ("predicted", "detector")


@dataclass
class DMConfig:
    """The true DM, and where it lands relative to its nominal grid (what registration must find)."""

    actuators_across: int = 32        # the grid (BMC Kilo: 32 x 32)
    pupil_actuators: float = 24.0     # nominal actuators across the pupil: pitch = D / pupil_actuators
    coupling: float = 0.15            # influence at the neighbouring actuator
    gain: float = 1.0                 # phase at an actuator per unit command (rad / rad)
    scale: float = 1.015              # true pitch / nominal pitch
    shift: List[float] = field(default_factory=lambda: [0.3, -0.2])   # true grid offset (x, y), pitches
    rotation: float = 0.5             # true grid rotation, degrees
    margin: float = 0.5               # controlled: registered centres within the pupil radius + margin pitches


@dataclass
class RegistrationConfig:
    """Registration frames, and an error added to the registered DM on purpose."""

    amplitude: float = 0.5            # push-pull command, rad
    iterations: int = 25              # GS iterations per registration frame
    erosion_px: int = 3               # the fit ignores this many edge pixels of the reconstructions
    error_shift: List[float] = field(default_factory=lambda: [0.0, 0.0])   # pitches
    error_rotation: float = 0.0       # degrees
    error_scale: float = 1.0          # registered pitch multiplied by this


@dataclass
class ClosedLoopConfig(StudyConfig):
    name: str = "closed_loop"
    d_over_r0: float = 32.0
    n_screens: int = 2
    n_steps: int = 50
    report_step: int = 12             # the paper's 12 steps
    gain: float = 0.5
    controllers: List[str] = field(default_factory=lambda: ["linear", "gs", "gs_warm"])
    gs_iterations: int = 25
    gs_warm_schedule: List[int] = field(default_factory=lambda: [25, 10])
    warm_start: str = "predicted"     # predicted | detector
    fgs_iterations: int = 25
    target_rms: float = 0.5           # rad: GS iterations spent to reach this residual are summarised
    push_pull: float = 0.05           # actuator push-pull of the linear interaction matrix, rad
    linear_im_on: str = "simulator"   # simulator (as on a bench) | model (registered DM, reconstruction model)
    camera_sampling: float = 2.3      # focal camera, times Nyquist (SEAL: 2.3)
    camera_px: int = 128
    photons: Optional[float] = None   # photons per loop frame (Poisson); None: noise-free, as the paper's high SNR
    dm: DMConfig = field(default_factory=DMConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    batch_size: int = 1


def validate(cfg) -> None:
    validate_system(cfg.system)
    s, d, r = cfg.study, cfg.study.dm, cfg.study.registration
    checks = [
        ("d_over_r0", s.d_over_r0 > 0, "must be > 0"),
        ("n_screens", s.n_screens >= 1, "must be >= 1"),
        ("n_steps", s.n_steps >= 1, "must be >= 1"),
        ("report_step", 1 <= s.report_step <= s.n_steps, "must be in [1, n_steps]"),
        ("gain", 0 < s.gain < 2, "must be in (0, 2)"),
        ("controllers", len(s.controllers) > 0 and set(s.controllers) <= set(CONTROLLERS)
         and len(set(s.controllers)) == len(s.controllers), f"needs distinct values from {CONTROLLERS}"),
        ("gs_iterations", s.gs_iterations >= 1, "must be >= 1"),
        ("gs_warm_schedule", len(s.gs_warm_schedule) > 0 and min(s.gs_warm_schedule) >= 1,
         "needs iteration counts >= 1"),
        ("warm_start", s.warm_start in WARM_STARTS, f"must be one of {WARM_STARTS}"),
        ("fgs_iterations", s.fgs_iterations >= 1, "must be >= 1"),
        ("target_rms", s.target_rms > 0, "must be > 0"),
        ("push_pull", s.push_pull > 0, "must be > 0"),
        ("linear_im_on", s.linear_im_on in ("simulator", "model"), "must be 'simulator' or 'model'"),
        ("camera_sampling", s.camera_sampling > 0, "must be > 0"),
        ("camera_px", s.camera_px >= 8, "must be >= 8"),
        ("photons", s.photons is None or s.photons > 0, "must be > 0 (or null: noise-free)"),
        ("dm.actuators_across", d.actuators_across >= 2, "must be >= 2"),
        ("dm.pupil_actuators", 1 <= d.pupil_actuators <= d.actuators_across, "must be in [1, actuators_across]"),
        ("dm.coupling", 0 < d.coupling < 1, "must be in (0, 1)"),
        ("dm.gain", d.gain > 0, "must be > 0"),
        ("dm.scale", d.scale > 0, "must be > 0"),
        ("dm.shift", len(d.shift) == 2, "needs (x, y)"),
        ("dm.margin", d.margin >= -0.5, "must be >= -0.5"),
        ("registration.amplitude", r.amplitude > 0, "must be > 0"),
        ("registration.iterations", r.iterations >= 1, "must be >= 1"),
        ("registration.erosion_px", r.erosion_px >= 0, "must be >= 0"),
        ("registration.error_shift", len(r.error_shift) == 2, "needs (x, y)"),
        ("registration.error_scale", r.error_scale > 0, "must be > 0"),
    ]
    for key, ok, why in checks:
        if not ok:
            node = cfg.study
            for part in key.split("."):
                node = node[part]
            raise ValueError(f"study.{key}: {why}, got {node!r}")
    if cfg.system.pupil_px / d.pupil_actuators < 2:
        raise ValueError(f"study.dm.pupil_actuators: {d.pupil_actuators} actuators across a "
                         f"{cfg.system.pupil_px}-px pupil leave < 2 px per actuator")


# -- the DM and its registration ------------------------------------------------------------

def _nominal(cfg) -> DMGeometry:
    d = cfg.study.dm
    return DMGeometry(n_across=int(d.actuators_across), pitch=1 / float(d.pupil_actuators),
                      coupling=float(d.coupling))


def true_geometry(cfg) -> DMGeometry:
    """Where the DM really is: the nominal grid scaled, shifted (in pitches) and rotated."""
    d = cfg.study.dm
    return _nominal(cfg).misregistered(scale=float(d.scale), shift_pitches=tuple(d.shift), rotation=float(d.rotation),
                                       gain=float(d.gain))


def _registration_payload(cfg) -> dict:
    keys = ("pupil_px", "q", "oversample", "obstruction", "dtype", "fft_size", "unwrap")
    s = cfg.study
    return {"kind": "dm-registration", **{k: cfg.system[k] for k in keys}, "mask": plain_config(cfg.system.mask),
            "dm": OmegaConf.to_container(s.dm),
            "amplitude": s.registration.amplitude, "iterations": s.registration.iterations,
            "erosion_px": s.registration.erosion_px}


def _registration_chunk(cfg, i, cache=None):
    """Measure the four registration frames on the simulator, reconstruct them, register the DM."""
    sys, r = build_system(cfg.system, with_linear=False), cfg.study.registration
    return measure_registration(sys.simulator, sys.gs, sys.pupil, sys.unwrap, true_geometry(cfg), _nominal(cfg),
                                float(r.amplitude), int(r.iterations), int(r.erosion_px))


def _with_injected_error(v: np.ndarray, cfg) -> DMGeometry:
    r = cfg.study.registration
    g = DMGeometry(n_across=int(cfg.study.dm.actuators_across), pitch=float(v[0]), shift=(float(v[1]), float(v[2])),
                   rotation=float(v[3]), coupling=float(v[4]), gain=float(v[5]))
    return g.rescaled(float(r.error_scale), shift_pitches=tuple(r.error_shift), rotation=float(r.error_rotation))


def registration(cfg, cache) -> tuple[DMGeometry, dict]:
    """The registered DM the loops use (with any injected error), and the registration's arrays."""
    a = cache.shared(_registration_spec(cfg), cfg)
    return _with_injected_error(a["registered"], cfg), a


def controlled(cfg, registered: DMGeometry) -> np.ndarray:
    """The actuators the loops drive: registered centres inside the pupil (plus the margin)."""
    return actuators_in_pupil(registered, float(cfg.study.dm.margin))


# -- the linear controller's interaction matrix ---------------------------------------------

def _im_payload(cfg) -> dict:
    s = cfg.study
    return {**_registration_payload(cfg), "kind": "zonal-interaction-matrix",
            "registration": OmegaConf.to_container(s.registration), "push_pull": s.push_pull, "on": s.linear_im_on}


def _im_sensor(cfg, sys, registered, act):
    """(sensor, actuator maps on its grid): the simulator and the true DM, or the model and the registered DM."""
    if cfg.study.linear_im_on == "model":
        return sys.model, DeformableMirror(registered, sys.model.n_pupil, act)
    return sys.simulator, DeformableMirror(true_geometry(cfg), sys.simulator.n_pupil, act, dtype=np.float32)


def _im_chunk(cfg, i, cache, n_chunks):
    sys = build_system(cfg.system, with_linear=False)
    registered, _ = registration(cfg, cache)
    sensor, dm = _im_sensor(cfg, sys, registered, controlled(cfg, registered))
    return zonal_matrix_chunk(sensor, dm, i, n_chunks, float(cfg.study.push_pull))


def _uses_linear(cfg) -> bool:
    return "linear" in cfg.study.controllers


def _registration_spec(cfg) -> SharedArrays:
    return SharedArrays.whole("dm-registration", _registration_payload(cfg), _registration_chunk)


def _im_spec(cfg) -> SharedArrays:
    return SharedArrays(name="interaction-matrix", payload=_im_payload(cfg), n_chunks=MATRIX_CHUNKS,
                        chunk=partial(_im_chunk, n_chunks=MATRIX_CHUNKS), combine=combine_matrix_chunks)


def shared(cfg) -> list:
    """The registration, then (it reads the registration) the linear controller's zonal matrix."""
    return [_registration_spec(cfg)] + ([_im_spec(cfg)] if _uses_linear(cfg) else [])


# -- the dataset ------------------------------------------------------------------------------

def _camera_axis(cfg) -> np.ndarray:
    n = int(cfg.study.camera_px)
    return (np.arange(n) - n // 2) / (2 * float(cfg.study.camera_sampling))


def coords(cfg) -> dict:
    p = int(cfg.system.pupil_px)
    return {"screen": np.arange(int(cfg.study.n_screens)), "controller": np.asarray(list(cfg.study.controllers)),
            "step": np.arange(int(cfg.study.n_steps) + 1), "fy": _camera_axis(cfg), "fx": _camera_axis(cfg),
            "dm_param": np.asarray(PARAMETERS), "y": pupil_axis(p), "x": pupil_axis(p)}


def variables(cfg) -> dict:
    V = Variable
    return {
        "residual_rms": V(("screen", "controller", "step"), units="rad",
                          description="rms residual phase over the pupil, piston removed, after each step (0: none)"),
        "strehl": V(("screen", "controller", "step"), units="1",
                    description="focal-camera peak over the unaberrated peak"),
        "gs_iterations": V(("controller", "step"), dtype=np.int32, units="1",
                           description="GS iterations spent on each step's reconstruction"),
        "step_seconds": V(("screen", "controller"), units="s",
                          description="mean wall time of a step: measure, reconstruct, project, update "
                                      "(a timing: the one variable a rerun does not reproduce)",
                          reproducible=False),
        "fitting_rms": V(("screen",), units="rad",
                         description="residual of the true DM's least-squares fit of the screen (fitting limit)"),
        "psf": V(("controller", "step", "fy", "fx"), units="1",
                 description="focal-camera image of screen 0's residual, in units of the unaberrated peak"),
        "psf_best_flat": V(("fy", "fx"), units="1", description="focal-camera image of a flat wavefront"),
        "dm_true": V(("dm_param",), dtype=np.float64, units="pupil diameters, degrees, 1",
                     description="the true DM geometry"),
        "dm_registered": V(("dm_param",), dtype=np.float64, units="pupil diameters, degrees, 1",
                           description="the registered DM the loops use (with any injected error)"),
        "registration_offset_error": V((), dtype=np.float64, units="pitch",
                                       description="registered - true position of the central actuator"),
        "registration_max_position_error": V((), dtype=np.float64, units="pitch",
                                             description="largest position error over the controlled actuators"),
        "registration_residual": V((), dtype=np.float64, units="1",
                                   description="rms residual of the registration fit / rms of the maps"),
        "n_controlled": V((), dtype=np.int32, units="1", description="actuators the loops drive"),
        "influence_measured": V(("y", "x"), units="rad", description="central actuator, GS push-pull, per command"),
        "waffle_measured": V(("y", "x"), units="rad", description="waffle, GS push-pull, per command"),
        "influence_registered": V(("y", "x"), units="rad", description="registered central influence"),
    }


# -- the loops --------------------------------------------------------------------------------

def setup(cfg, cache):
    sys = build_system(cfg.system, with_linear=False)
    registered, arrays = registration(cfg, cache)
    act = controlled(cfg, registered)
    dm_reg = DeformableMirror(registered, sys.model.n_pupil, act)
    ctx = SimpleNamespace(sys=sys, registered=registered, arrays=arrays, act=act, dm_reg=dm_reg,
                          dm_true=DeformableMirror(true_geometry(cfg), sys.simulator.n_pupil, act, dtype=np.float32),
                          projector=CommandProjector(dm_reg, sys.pupil), linear=None, true_projector=None)
    if _uses_linear(cfg):
        m = cache.shared(_im_spec(cfg), cfg)
        ctx.linear = LinearReconstructor.from_matrices(m["reference"], m["interaction_matrix"], m.get("command_matrix"))
    fine = sys.simulator.pupil
    ctx.flat_psf = psf_camera(fine, np.zeros(fine.shape), float(cfg.study.camera_sampling), int(cfg.study.camera_px))
    ctx.peak = float(ctx.flat_psf.max())
    if "fgs" in cfg.study.controllers:
        ctx.focal_support = camera_amplitude(sys, np.zeros(fine.shape), float(cfg.study.camera_sampling))[1]
    return ctx


def _controller(ctx, cfg, name):
    s, sys = cfg.study, ctx.sys
    if name == "linear":
        return LinearController(ctx.linear)
    if name == "gs":
        return GSController(sys.gs, ctx.projector, sys.unwrap, schedule=(int(s.gs_iterations),))
    if name == "gs_warm":
        return GSController(sys.gs, ctx.projector, sys.unwrap, schedule=tuple(s.gs_warm_schedule),
                            warm=str(s.warm_start))
    return GSController(sys.gs, ctx.projector, sys.unwrap, schedule=(int(s.fgs_iterations),),
                        focal_support=ctx.focal_support, kind="fgs")


def screen(cfg, sys, ss) -> np.ndarray:
    """A static screen on the fine grid from the engine's shared draw ``ss`` (the same for every controller)."""
    return von_karman_screen(sys.simulator.n_pupil, float(cfg.study.d_over_r0), sys.l0_over_d, ss,
                             pupil=sys.simulator.pupil)


def _fitting_rms(ctx, fine: np.ndarray) -> float:
    """Residual of the true DM's best fit of a screen (fit on the model grid, residual on the fine one)."""
    sys = ctx.sys
    if ctx.true_projector is None:   # one pseudo-inverse per worker, not per screen
        ctx.true_projector = CommandProjector(DeformableMirror(ctx.dm_true.geometry, sys.model.n_pupil, ctx.act),
                                              sys.pupil)
    c = ctx.true_projector(sys.fine_to_model(fine))
    return _rms(fine - ctx.dm_true.phase(c), sys.simulator.pupil)


def _rms(phase, pupil) -> float:
    r = remove_piston(phase, pupil)
    return float(np.sqrt(np.sum(r**2 * pupil) / pupil.sum()))


def compute(ctx, cfg, region, seeds) -> dict:
    s, sys = cfg.study, ctx.sys
    j = int(np.arange(int(s.n_screens))[region["screen"]][0])
    c_idx = int(np.arange(len(s.controllers))[region["controller"]][0])
    name = str(s.controllers[c_idx])
    fine = screen(cfg, sys, seeds.shared["screen"].flat[0])
    pupil, sampling, n_cam = sys.simulator.pupil, float(s.camera_sampling), int(s.camera_px)

    def observe(residual):
        psf = psf_camera(pupil, residual, sampling, n_cam) / ctx.peak
        return {"rms": _rms(residual, pupil), "strehl": float(psf.max()), **({"psf": psf} if j == 0 else {})}

    fa = (lambda res: camera_amplitude(sys, res, sampling)[0]) if name == "fgs" else None
    sensor = sys.simulator
    if s.photons is not None:   # noise on the loop's frames; registration and matrix are high-SNR calibrations
        sensor = NoisySensor(sensor, float(s.photons), np.random.default_rng(seeds.flat[0]))
    out = run_loop(fine, ctx.dm_true, sensor, _controller(ctx, cfg, name), int(s.n_steps), float(s.gain),
                   observe, focal_amplitude=fa)
    values = {"residual_rms": out["rms"][None, None], "strehl": out["strehl"][None, None],
              "step_seconds": np.array([[out["seconds"][1:].mean()]])}
    if j == 0:
        values["gs_iterations"] = out["iterations"][None].astype(np.int32)
        values["psf"] = out["psf"][None].astype(np.float32)
    if c_idx == 0:
        values["fitting_rms"] = np.array([_fitting_rms(ctx, fine)])
        if j == 0:
            values.update(_registration_values(ctx, cfg), psf_best_flat=(ctx.flat_psf / ctx.peak).astype(np.float32))
    return values


def _registration_values(ctx, cfg) -> dict:
    true, reg, a = true_geometry(cfg), ctx.registered, ctx.arrays
    central = np.eye(1, reg.n_actuators, reg.central_actuator())[0]
    return {"dm_true": geometry_vector(true), "dm_registered": geometry_vector(reg),
            "registration_offset_error": position_errors(reg, true, [true.central_actuator()])[0],
            "registration_max_position_error": position_errors(reg, true, ctx.act).max(),
            "registration_residual": np.float64(a["residual"]), "n_controlled": np.int32(ctx.act.size),
            "influence_measured": a["influence"] * ctx.sys.pupil, "waffle_measured": a["waffle"] * ctx.sys.pupil,
            "influence_registered": DeformableMirror(reg, ctx.sys.model.n_pupil).phase(central) * ctx.sys.pupil}


# -- summary ----------------------------------------------------------------------------------

def _r(v, nd=4):
    v = float(v)
    return None if not math.isfinite(v) else round(v, nd)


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
    out = {"report_step": report, "last_step": last, "target_rms": target, "controllers": {}}
    for c in ds["controller"].values:
        r, s = rms.sel(controller=c), sr.sel(controller=c)
        its = np.cumsum(ds["gs_iterations"].sel(controller=c).values)
        fit = ds["fitting_rms"].values
        spent = _iterations_to(r.values, target, its)
        spent_fit = _iterations_to(r.values / (FITTING_MARGIN * fit[:, None]), 1.0, its)
        out["controllers"][str(c)] = {
            "residual_rms_0": _r(r.sel(step=0).median()),
            f"residual_rms_{report}": _r(r.sel(step=report).median()),
            f"strehl_{report}": _r(s.sel(step=report).median()),
            "residual_rms_last": _r(r.sel(step=last).median()),
            "strehl_last": _r(s.sel(step=last).median()),
            "gs_iterations_to_target": None if str(c) == "linear" else _r(np.median(spent), 1),
            "gs_iterations_to_fitting_limit": None if str(c) == "linear" else _r(np.median(spent_fit), 1),
            "steps_to_fitting_limit": _r(np.median(_iterations_to(r.values / (FITTING_MARGIN * fit[:, None]), 1.0,
                                                                  np.arange(len(its)))), 1),
            "screens_reaching_target": int(np.isfinite(spent).sum()),
            "gs_iterations_total": int(its[-1]),
            "seconds_per_step": _r(ds["step_seconds"].sel(controller=c).median(), 3),
        }
    if "linear" in ds["controller"].values:
        lin = rms.sel(controller="linear")
        out["linear_diverges"] = bool(float(lin.sel(step=last).median()) > float(lin.sel(step=0).median()))
    out["fitting_rms"] = _r(ds["fitting_rms"].median())
    out["registration"] = {
        "true": {str(p): _r(v, 6) for p, v in zip(ds["dm_param"].values, ds["dm_true"].values)},
        "registered": {str(p): _r(v, 6) for p, v in zip(ds["dm_param"].values, ds["dm_registered"].values)},
        "pitch_error": _r(float(ds["dm_registered"].sel(dm_param="pitch") / ds["dm_true"].sel(dm_param="pitch")) - 1,
                          5),
        "offset_error_pitch": _r(ds["registration_offset_error"], 4),
        "max_position_error_pitch": _r(ds["registration_max_position_error"], 4),
        "fit_residual": _r(ds["registration_residual"], 4),
        "n_controlled": int(ds["n_controlled"]),
    }
    out["definitions"] = {
        "residual_rms_K": "median over screens of the rms residual (rad) after K steps; step 0 is uncorrected",
        "strehl_K": "median over screens of the focal-camera Strehl ratio after K steps",
        "linear_diverges": "median linear residual after the last step > its residual at step 0",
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


#: What the paper reports for this study: the summary's ``paper`` block, and the claims' targets.
PAPER = {"gs": "corrects the D/r0 = 32 screen in 12 steps (25 iterations + unwrap)",
    "linear": "diverges after a few tens of steps"}


# -- the paper's claims, judged on the summary -------------------------------------------------------

def _loop_steps(s):
    n = C.get(s, "controllers", "gs", "steps_to_fitting_limit")
    r12 = C.get(s, "controllers", "gs", "residual_rms_12")
    return (C.REPRODUCED if n <= 12 else C.WITHIN if n <= 18 else C.NOT_REPRODUCED), (
        f"{C.fmt(n)} steps to the DM's fitting limit; {C.fmt(r12)} rad after 12")


def _gs_beats_linear_loop(s):
    g, lin = C.get(s, "controllers", "gs", "residual_rms_12"), C.get(s, "controllers", "linear", "residual_rms_12")
    return (C.REPRODUCED if g <= 0.5 * lin else C.WITHIN if g < lin else C.NOT_REPRODUCED), (
        f"after 12 steps GS {C.fmt(g)} rad, linear {C.fmt(lin)} rad")


def _linear_diverges(s):
    div = C.get(s, "linear_diverges")
    last = C.get(s, "last_step")
    r0, rl = C.get(s, "controllers", "linear", "residual_rms_0"), C.get(s, "controllers", "linear", "residual_rms_last")
    return (C.REPRODUCED if div else C.NOT_REPRODUCED), (
        f"linear residual {C.fmt(r0)} → {C.fmt(rl)} rad in {last} steps")


CLAIMS = (
    C.Claim("closed_loop", "the GS loop corrects the D/r0 = 32 screen in 12 steps", "12 steps",
            "✔ at the DM's fitting limit (1.1×) within 12 steps, ≈ 18", _loop_steps),
    C.Claim("closed_loop", "GS corrects far better than the linear loop after 12 steps", "GS ≪ linear",
            "✔ GS residual ≤ half the linear one, ≈ below it", _gs_beats_linear_loop),
    C.Claim("closed_loop", "the linear (zonal) loop diverges", "diverges",
            "✔ median residual after the last step above the uncorrected one", _linear_diverges),
)


STUDY = Study(name="closed_loop", schema=ClosedLoopConfig, coords=coords, case_dims=("screen", "controller"),
              batch_dim="screen", variables=variables, setup=setup, compute=compute, summary=summary,
              figures=figures.make, validate=validate, shared=shared,
              **FFT_HOOKS,
              draws={"screen": ("screen",)}, paper=PAPER, claims=CLAIMS)
