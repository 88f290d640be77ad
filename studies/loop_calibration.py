"""What the two closed-loop studies cache and store alike: the DM's registration and the zonal matrix.

``closed_loop`` and ``closed_loop_dynamic`` build their loops from
:class:`pipeline.control.loop_system.LoopSystem`; its two calibrations are
shared arrays with the same cache keys in both, so one study's calibration
serves the other. This module ties them to the configs and the disk cache,
and declares the registration's stored variables (their summary:
:mod:`pipeline.summaries.closed_loop`).
"""

from __future__ import annotations

from functools import partial

import numpy as np
from omegaconf import OmegaConf

from pipeline.campaign.study import SharedArrays, Variable
from pipeline.control.loop_system import LoopSystem, controlled_actuators, interaction_sensor, nominal_geometry
from pipeline.control.loop_system import registered_geometry, true_geometry
from pipeline.control.registration import measure_registration, zonal_matrix_chunk
from pipeline.system import MATRIX_CHUNKS, build_system, combine_matrix_chunks, plain_config, pupil_key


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


# -- the registration and the zonal matrix, cached ------------------------------------------

def _registration_payload(cfg) -> dict:
    keys = ("pupil_px", "q", "oversample", "obstruction", "dtype", "fft_size", "unwrap")
    s = cfg.study
    dm = OmegaConf.to_container(s.dm)
    dm.pop("stroke", None)   # the calibration's small pushes never reach the stroke
    return {"kind": "dm-registration", **{k: cfg.system[k] for k in keys}, "mask": plain_config(cfg.system.mask),
            "dm": dm, "amplitude": s.registration.amplitude, "iterations": s.registration.iterations,
            "erosion_px": s.registration.erosion_px, **pupil_key(cfg.system)}   # {}: the disk's key as it was


def _registration_chunk(cfg, i, cache=None):
    """Measure the four registration frames on the simulator, reconstruct them, register the DM."""
    sys, s = build_system(cfg.system, with_linear=False), cfg.study
    r = s.registration
    return measure_registration(sys.simulator, sys.gs, sys.pupil, sys.unwrap, true_geometry(s.dm),
                                nominal_geometry(s.dm), float(r.amplitude), int(r.iterations), int(r.erosion_px))


def _im_payload(cfg) -> dict:
    s = cfg.study
    out = {**_registration_payload(cfg), "kind": "zonal-interaction-matrix",
           "registration": OmegaConf.to_container(s.registration), "push_pull": s.push_pull, "on": s.linear_im_on}
    if s.im_photons is not None:   # a noise-free matrix keeps the key it always had
        out.update(im_photons=float(s.im_photons), im_frames=int(s.im_frames), seed=int(cfg.seed))
    return out


def _im_chunk(cfg, i, cache, n_chunks):
    sys, s = build_system(cfg.system, with_linear=False), cfg.study
    registered = registered_geometry(cache.shared(_registration_spec(cfg), cfg)["registered"], s.dm, s.registration)
    sensor, dm = interaction_sensor(s, cfg.seed, sys, registered, controlled_actuators(registered, s.dm.margin), i)
    return zonal_matrix_chunk(sensor, dm, i, n_chunks, float(s.push_pull))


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


def loop_system(cfg, cache) -> LoopSystem:
    """A worker's loop system from the cached calibrations."""
    matrices = cache.shared(_im_spec(cfg), cfg) if uses_linear(cfg) else None
    return LoopSystem(build_system(cfg.system, with_linear=False), cfg.study,
                      cache.shared(_registration_spec(cfg), cfg), matrices)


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


