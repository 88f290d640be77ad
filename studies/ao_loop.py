"""What the two closed-loop studies share: the DM and its registration, the zonal matrix, the integrator.

``closed_loop`` (a static screen) and ``closed_loop_dynamic`` (frozen flow)
drive the same misplaced DM, registered as on SEAL, with the same
controllers; their shared arrays (registration, zonal interaction matrix)
have the same cache keys, so one study's calibration serves the other. The
physics is in :mod:`pipeline.control` and :mod:`pipeline.optics.dm`; this
module ties it to the configs and the disk cache.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from types import SimpleNamespace
from typing import List, Optional

import numpy as np
from omegaconf import OmegaConf

from pipeline.campaign.study import SharedArrays, Variable
from pipeline.control.controllers import GSController, LinearController, SolverController
from pipeline.control.loop import Integrator
from pipeline.control.observer import LoopObserver
from pipeline.control.projection import CommandProjector, FittingError
from pipeline.control.registration import (PARAMETERS, geometry_vector, measure_registration, position_errors,
                                           zonal_matrix_chunk)
from pipeline.noise import NoisySensor
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.focal_camera import psf_camera
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.system import MATRIX_CHUNKS, UNWRAP_METHODS, build_system, combine_matrix_chunks, plain_config

#: SEAL's BMC Kilo-DM: about 1.5 um of surface stroke, 3 um of wavefront, i.e. +-1.5 um = +-14.8 rad at 635 nm.
SEAL_STROKE = 2 * math.pi * 1.5e-6 / 635e-9

#: Stream of the noisy zonal matrix's photon noise (with the config's seed and the chunk index).
_IM_NOISE_STREAM = 0x1A3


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
    stroke: Optional[float] = None    # +- rad of wavefront an actuator reaches (driver clips); None: unlimited


@dataclass
class RegistrationConfig:
    """Registration frames, and an error added to the registered DM on purpose."""

    amplitude: float = 0.5            # push-pull command, rad
    iterations: int = 25              # GS iterations per registration frame
    erosion_px: int = 3               # the fit ignores this many edge pixels of the reconstructions
    # offset added to the registered grid (x, y), pitches
    error_shift: List[float] = field(default_factory=lambda: [0.0, 0.0])
    error_rotation: float = 0.0       # rotation added to the registered grid, degrees
    error_scale: float = 1.0          # registered pitch multiplied by this


@dataclass
class ControllerConfig:
    """The integrator's leak and anti-windup (both off: a pure integrator, as the paper's), and the frame's
    reconstruction: the unwrapping of GS's phases and the linear controller's pixels and precision."""

    leak: float = 0.0                 # c_k = (1 - leak) c_(k-1) - gain m_k
    clip_integrator: bool = False     # clamp the integrator's state to the stroke (anti-windup)
    unwrap: Optional[str] = None      # the loop frames' unwrapping: wls | wls_fast | skimage | none (null: system's)
    # the linear controller reads the pixels holding all but this share of its command matrix's squared norm,
    # in float32; null: every pixel, float64
    linear_energy: Optional[float] = None


def loop_checks(s) -> list:
    """(key, ok, why) of the keys both loop studies share."""
    d, r, c = s.dm, s.registration, s.controller
    return [
        ("gain", 0 < s.gain < 2, "must be in (0, 2)"),
        ("push_pull", s.push_pull > 0, "must be > 0"),
        ("linear_im_on", s.linear_im_on in ("simulator", "model"), "must be 'simulator' or 'model'"),
        ("im_photons", s.im_photons is None or s.im_photons > 0, "must be > 0 (or null: a noise-free matrix)"),
        ("im_frames", int(s.im_frames) == s.im_frames and s.im_frames >= 1, "must be an integer >= 1"),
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
        ("dm.stroke", d.stroke is None or d.stroke > 0, "must be > 0 (or null: unlimited)"),
        ("controller.leak", 0 <= c.leak < 1, "must be in [0, 1)"),
        ("controller.clip_integrator", not c.clip_integrator or d.stroke is not None,
         "needs study.dm.stroke (there is nothing to clamp to)"),
        ("controller.unwrap", c.unwrap is None or c.unwrap in UNWRAP_METHODS,
         f"must be one of {UNWRAP_METHODS} (or null: system.unwrap)"),
        ("controller.linear_energy", c.linear_energy is None or 0 < c.linear_energy < 1,
         "must be in (0, 1) (or null: every pixel, float64)"),
        ("registration.amplitude", r.amplitude > 0, "must be > 0"),
        ("registration.iterations", r.iterations >= 1, "must be >= 1"),
        ("registration.erosion_px", r.erosion_px >= 0, "must be >= 0"),
        ("registration.error_shift", len(r.error_shift) == 2, "needs (x, y)"),
        ("registration.error_scale", r.error_scale > 0, "must be > 0"),
    ]


def refuse(cfg, checks) -> None:
    """Raise, naming ``study.<key>`` and its value, at the first failed check."""
    for key, ok, why in checks:
        if not ok:
            node = cfg.study
            for part in key.split("."):
                node = node[part]
            raise ValueError(f"study.{key}: {why}, got {node!r}")
    d = cfg.study.dm
    if cfg.system.pupil_px / d.pupil_actuators < 2:
        raise ValueError(f"study.dm.pupil_actuators: {d.pupil_actuators} actuators across a "
                         f"{cfg.system.pupil_px}-px pupil leave < 2 px per actuator")


# -- the DM and its registration ------------------------------------------------------------

def nominal(cfg) -> DMGeometry:
    d = cfg.study.dm
    return DMGeometry(n_across=int(d.actuators_across), pitch=1 / float(d.pupil_actuators),
                      coupling=float(d.coupling))


def true_geometry(cfg) -> DMGeometry:
    """Where the DM really is: the nominal grid scaled, shifted (in pitches) and rotated."""
    d = cfg.study.dm
    return nominal(cfg).misregistered(scale=float(d.scale), shift_pitches=tuple(d.shift), rotation=float(d.rotation),
                                      gain=float(d.gain))


def _registration_payload(cfg) -> dict:
    keys = ("pupil_px", "q", "oversample", "obstruction", "dtype", "fft_size", "unwrap")
    s = cfg.study
    dm = OmegaConf.to_container(s.dm)
    dm.pop("stroke", None)   # the calibration's small pushes never reach the stroke
    return {"kind": "dm-registration", **{k: cfg.system[k] for k in keys}, "mask": plain_config(cfg.system.mask),
            "dm": dm, "amplitude": s.registration.amplitude, "iterations": s.registration.iterations,
            "erosion_px": s.registration.erosion_px}


def _registration_chunk(cfg, i, cache=None):
    """Measure the four registration frames on the simulator, reconstruct them, register the DM."""
    sys, r = build_system(cfg.system, with_linear=False), cfg.study.registration
    return measure_registration(sys.simulator, sys.gs, sys.pupil, sys.unwrap, true_geometry(cfg), nominal(cfg),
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
    out = {**_registration_payload(cfg), "kind": "zonal-interaction-matrix",
           "registration": OmegaConf.to_container(s.registration), "push_pull": s.push_pull, "on": s.linear_im_on}
    if s.im_photons is not None:   # a noise-free matrix keeps the key it always had
        out.update(im_photons=float(s.im_photons), im_frames=int(s.im_frames), seed=int(cfg.seed))
    return out


def _im_sensor(cfg, sys, registered, act, i):
    """(sensor, actuator maps on its grid): the simulator and the true DM, or the model and the registered DM.

    With ``im_photons``, every frame of chunk ``i`` is the mean of ``im_frames`` noisy frames.
    """
    s = cfg.study
    if s.linear_im_on == "model":
        sensor, dm = sys.model, DeformableMirror(registered, sys.model.n_pupil, act)
    else:
        sensor, dm = sys.simulator, DeformableMirror(true_geometry(cfg), sys.simulator.n_pupil, act,
                                                     dtype=np.float32)
    if s.im_photons is not None:
        rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), _IM_NOISE_STREAM, int(i)]))
        sensor = NoisySensor(sensor, float(s.im_photons), rng, frames=int(s.im_frames))
    return sensor, dm


def _im_chunk(cfg, i, cache, n_chunks):
    sys = build_system(cfg.system, with_linear=False)
    registered, _ = registration(cfg, cache)
    sensor, dm = _im_sensor(cfg, sys, registered, controlled(cfg, registered), i)
    return zonal_matrix_chunk(sensor, dm, i, n_chunks, float(cfg.study.push_pull))


def uses_linear(cfg) -> bool:
    return "linear" in cfg.study.controllers


def _registration_spec(cfg) -> SharedArrays:
    return SharedArrays.whole("dm-registration", _registration_payload(cfg), _registration_chunk)


def _im_spec(cfg) -> SharedArrays:
    return SharedArrays(name="interaction-matrix", payload=_im_payload(cfg), n_chunks=MATRIX_CHUNKS,
                        chunk=partial(_im_chunk, n_chunks=MATRIX_CHUNKS), combine=combine_matrix_chunks)


def shared(cfg) -> list:
    """The registration, then (it reads the registration) the linear controller's zonal matrix."""
    return [_registration_spec(cfg)] + ([_im_spec(cfg)] if uses_linear(cfg) else [])


# -- per worker: the DMs, the controllers, the camera ---------------------------------------

def setup(cfg, cache) -> SimpleNamespace:
    """The system, the registered and true DMs, the linear reconstructor, the focal camera's flat PSF."""
    sys = build_system(cfg.system, with_linear=False)
    registered, arrays = registration(cfg, cache)
    act = controlled(cfg, registered)
    dm_reg = DeformableMirror(registered, sys.model.n_pupil, act)
    ctx = SimpleNamespace(sys=sys, registered=registered, arrays=arrays, act=act, dm_reg=dm_reg,
                          dm_true=DeformableMirror(true_geometry(cfg), sys.simulator.n_pupil, act, dtype=np.float32),
                          projector=CommandProjector(dm_reg, sys.pupil), linear=None, fitting=None,
                          unwrap=cfg.study.controller.unwrap or sys.unwrap)
    if uses_linear(cfg):
        m = cache.shared(_im_spec(cfg), cfg)
        ctx.linear = LinearReconstructor.from_matrices(m["reference"], m["interaction_matrix"], m.get("command_matrix"))
        if cfg.study.controller.linear_energy is not None:
            ctx.linear = ctx.linear.restricted(float(cfg.study.controller.linear_energy))
    fine = sys.simulator.pupil
    ctx.flat_psf = psf_camera(fine, np.zeros(fine.shape), float(cfg.study.camera_sampling), int(cfg.study.camera_px))
    ctx.peak = float(ctx.flat_psf.max())
    return ctx


def integrator(cfg) -> Integrator:
    """The study's integrator; the stroke in rad of wavefront becomes the true DM's command limit."""
    s = cfg.study
    stroke = None if s.dm.stroke is None else float(s.dm.stroke) / float(s.dm.gain)
    return Integrator(float(s.gain), leak=float(s.controller.leak), stroke=stroke,
                      clip_integrator=bool(s.controller.clip_integrator))


def linear_controller(ctx) -> LinearController:
    return LinearController(ctx.linear)


def gs_controller(ctx, schedule, warm=False, **kw) -> GSController:
    return GSController(ctx.sys.gs, ctx.projector, ctx.unwrap, schedule=tuple(schedule), warm=warm, **kw)


def solver_controller(ctx, cfg, name, schedule, warm=False) -> SolverController:
    """The solver ``name`` (``gs_qn``, ``raar``, ``ml``) as a controller, at ``schedule`` iteration-equivalents
    per frame; it assumes the loop frames' flux (``study.photons``, or a noise-free frame's) and unwraps as the
    loop's GS does (``study.controller.unwrap``)."""
    if cfg.study.photons is None:
        unit, photons = "relative", np.inf
    else:
        unit, photons = "photoelectrons", float(cfg.study.photons)
    return SolverController(ctx.sys.solver(name, unwrap=ctx.unwrap), ctx.projector, schedule=tuple(schedule),
                            warm=warm, unit=unit, photons=photons)


def fitting_rms(ctx, fine: np.ndarray) -> float:
    """Residual of the true DM's best fit of a screen (fit on the model grid, residual on the fine one)."""
    if ctx.fitting is None:   # one pseudo-inverse per worker, not per screen
        sys = ctx.sys
        ctx.fitting = FittingError(ctx.dm_true, sys.fine_to_model, sys.pupil, sys.simulator.pupil)
    return ctx.fitting(fine)


def observer(ctx, cfg, settle=None, keep_psf=False) -> LoopObserver:
    """The focal camera's record of a loop's residuals (on the simulator's grid)."""
    s = cfg.study
    return LoopObserver(ctx.sys.simulator.pupil, float(s.camera_sampling), int(s.camera_px), ctx.peak,
                        settle=settle, keep_psf=keep_psf)


# -- the registration, stored ------------------------------------------------------------------

def registration_variables() -> dict:
    V = Variable
    return {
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


def registration_values(ctx, cfg) -> dict:
    true, reg, a = true_geometry(cfg), ctx.registered, ctx.arrays
    central = np.eye(1, reg.n_actuators, reg.central_actuator())[0]
    return {"dm_true": geometry_vector(true), "dm_registered": geometry_vector(reg),
            "registration_offset_error": position_errors(reg, true, [true.central_actuator()])[0],
            "registration_max_position_error": position_errors(reg, true, ctx.act).max(),
            "registration_residual": np.float64(a["residual"]), "n_controlled": np.int32(ctx.act.size),
            "influence_measured": a["influence"] * ctx.sys.pupil, "waffle_measured": a["waffle"] * ctx.sys.pupil,
            "influence_registered": DeformableMirror(reg, ctx.sys.model.n_pupil).phase(central) * ctx.sys.pupil}


def rounded(v, nd=4):
    """``v`` rounded for ``summary.json`` (None where not finite)."""
    v = float(v)
    return None if not math.isfinite(v) else round(v, nd)


def camera_axis(cfg) -> np.ndarray:
    """The focal camera's pixel coordinates, lambda/D."""
    n = int(cfg.study.camera_px)
    return (np.arange(n) - n // 2) / (2 * float(cfg.study.camera_sampling))


def registration_summary(ds) -> dict:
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


__all__ = ["SEAL_STROKE", "DMConfig", "RegistrationConfig", "ControllerConfig", "PARAMETERS"]
