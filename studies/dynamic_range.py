"""Dynamic-range study (the paper's Fig. linearity_scatter).

von Kármán screens scaled to input rms from 0 to 3 rad, measured by the
high-resolution binned nPWFS simulator (and by the modulated PWFS for its own
reconstructor), reconstructed by ``linear``, ``modulated``, and GS +
unwrapping at 25 and 200 iterations (one GS run records both).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

import numpy as np

from pipeline.atmosphere import pupil_rms
from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.figures import dynamic_range as figures
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.registry import reconstruct
from pipeline.system import validate_system
from pipeline.claims.dynamic_range import CLAIMS, PAPER
from pipeline.summaries.dynamic_range import summary
from studies.common import (FFT_HOOKS, check_positive, interaction_matrices, reconstructors, system_of, uses_modulated,
                            validate_reconstructors)

#: Every reconstructor, in the coordinate's order; a run has those its mask has (``study.reconstructors``).
RECONSTRUCTORS = ("linear", "modulated", "analytic", "gs_unwrap_25", "gs_unwrap_200")


@dataclass
class DynamicRangeConfig(StudyConfig):
    name: str = "dynamic_range"
    rms_max: float = 3.0            # largest input level, rad rms
    rms_step: float = 0.1           # spacing of the input levels from rms_step to rms_max, rad rms
    levels: Optional[List[float]] = None   # explicit input rms levels (rad), instead of rms_step ... rms_max
    n_screens: int = 100            # screens per input level
    d_over_r0: float = 8.0          # the screens' D/r0, r0 at system.wavelength: sets only their shape (rescaled)
    project_screens: bool = True    # project them on the modal basis (the linear reconstructors' space)
    # null: every reconstructor of RECONSTRUCTORS the mask has (pyramid: linear, modulated, gs_unwrap_25/200)
    reconstructors: Optional[List[str]] = None
    batch_size: int = 4


def validate(cfg) -> None:
    validate_system(cfg.system)
    s = cfg.study
    check_positive(s, "d_over_r0")
    check_positive(s, "rms_max", "rms_step")
    if s.get("levels") is not None and (not s.levels or min(s.levels) <= 0
                                         or list(s.levels) != sorted(set(s.levels))):
        raise ValueError("study.levels: needs distinct increasing input rms values > 0")
    if s.n_screens < 1:
        raise ValueError(f"study.n_screens: must be >= 1, got {s.n_screens}")
    validate_reconstructors(cfg, RECONSTRUCTORS, with_budget=True)


def levels(cfg) -> np.ndarray:
    s = cfg.study
    if s.get("levels") is not None:
        return np.round(np.asarray(list(s.levels), dtype=float), 6)
    n = int(round(s.rms_max / s.rms_step))
    return np.round(np.linspace(s.rms_step, n * s.rms_step, n), 6)


def coords(cfg) -> dict:
    return {"input_rms": levels(cfg), "screen": np.arange(int(cfg.study.n_screens)),
            "reconstructor": np.asarray(reconstructors(cfg, RECONSTRUCTORS))}


def variables(cfg) -> dict:
    d = ("input_rms", "screen", "reconstructor")
    return {"error": Variable(d, units="1", description="eps = rms(phi_rec - phi_in)/rms(phi_in), full pupil"),
            "error_interior": Variable(d, units="1", description="eps on the pupil eroded by error_erosion_px"),
            "output_rms": Variable(d, units="rad", description="rms of the reconstructed phase")}


def setup(cfg, cache):
    return system_of(cfg, cache, with_modulated=uses_modulated(cfg, RECONSTRUCTORS))


def compute(sys, cfg, region, seeds) -> dict:
    rms = float(levels(cfg)[region["input_rms"]][0])
    fine, truth = sys.screens(float(cfg.study.d_over_r0), seeds[0], bool(cfg.study.project_screens), rms=rms)
    images = sys.simulator.image(fine)
    names = reconstructors(cfg, RECONSTRUCTORS)
    if "modulated" in names:
        if cfg.study.project_screens:
            c = sys.basis.project(truth)
            mod_phase = sys.modulated_basis.synthesize(c.astype(sys.modulated_basis.modes.dtype))
        else:
            mod_phase = sys.modulated_phase(fine)
        mod_images = sys.modulated.image(mod_phase)
    del fine
    res = reconstruct(sys, names, sys.noiseless(images),
                      modulated_images=mod_images if "modulated" in names else None)
    rec = np.stack([res[r].pupil(sys.basis) for r in names], axis=1)          # (screen, reconstructor, P, P)
    t = truth[:, None]
    return {"error": relative_error(rec, t, sys.pupil)[None],
            "error_interior": relative_error(rec, t, sys.interior)[None],
            "output_rms": pupil_rms(rec, sys.pupil)[None]}


STUDY = Study(name="dynamic_range", schema=DynamicRangeConfig, coords=coords, case_dims=("input_rms", "screen"),
              batch_dim="screen", variables=variables, setup=setup, compute=compute, summary=summary,
              figures=figures.make, validate=validate,
              shared=lambda cfg: interaction_matrices(cfg, modulated=uses_modulated(cfg, RECONSTRUCTORS)),
              **FFT_HOOKS,
              paper=PAPER, claims=CLAIMS)
