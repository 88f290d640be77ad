"""Focal-plane-assisted GS study (the paper's Figs. GS_psf_convergence and GS_psf_phases).

D/r0 = 32 (and 8) screens projected on the modal basis, measured by the
high-resolution binned nPWFS simulator and by a PSF camera before the apex,
simulated from the same fine pupil and sampled like SEAL's focal camera
(``camera_sampling`` = 2.3 times Nyquist), then resampled onto the model's
focal grid. GS and f-GS are recorded at log-spaced iterations of one run
each, unwrapped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

import numpy as np

from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.figures import fgs as figures
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.unwrap import unwrap_phase
from pipeline.system import camera_amplitude, pupil_axis, validate_system
from pipeline.claims.fgs import CLAIMS, PAPER
from pipeline.summaries.fgs import summary
from studies.common import FFT_HOOKS, system_of, validate_screen_study

METHODS = ("gs", "fgs")


@dataclass
class FgsConfig(StudyConfig):
    name: str = "fgs"
    d_over_r0: List[float] = field(default_factory=lambda: [32.0])   # D/r0 of the screens, r0 at system.wavelength
    n_screens: int = 2                # von Karman screens per D/r0
    # GS and f-GS iterations at which errors are recorded (one run each)
    record_at: List[int] = field(default_factory=lambda: [1, 2, 5, 10, 25, 100, 200, 1000])
    camera_sampling: float = 2.3      # PSF camera sampling, times Nyquist (SEAL: 2.3)
    project_screens: bool = True      # project the screens on the modal basis first (no aliasing)
    batch_size: int = 1


def validate(cfg) -> None:
    validate_system(cfg.system)
    validate_screen_study(cfg.study)
    if not cfg.study.camera_sampling > 0:
        raise ValueError("study.camera_sampling: must be > 0")


def coords(cfg) -> dict:
    p = int(cfg.system.pupil_px)
    return {"D_over_r0": np.asarray(cfg.study.d_over_r0, float), "screen": np.arange(int(cfg.study.n_screens)),
            "method": np.asarray(METHODS), "iteration": np.asarray(sorted(set(int(k) for k in cfg.study.record_at))),
            "y": pupil_axis(p), "x": pupil_axis(p)}


def variables(cfg) -> dict:
    return {
        "error": Variable(("D_over_r0", "screen", "method", "iteration"), units="1",
                          description="eps of GS / f-GS + unwrapping, full pupil"),
        "error_interior": Variable(("D_over_r0", "screen", "method", "iteration"), units="1",
                                   description="eps on the pupil eroded by error_erosion_px"),
        "phase_input": Variable(("D_over_r0", "y", "x"), units="rad", description="input phase of screen 0"),
        "phase": Variable(("D_over_r0", "method", "iteration", "y", "x"), units="rad",
                          description="unwrapped reconstruction of screen 0"),
    }


def setup(cfg, cache):
    return system_of(cfg, cache, with_linear=False)


def compute(sys, cfg, region, seeds) -> dict:
    d = float(np.asarray(cfg.study.d_over_r0)[region["D_over_r0"]][0])
    record = coords(cfg)["iteration"]
    fine, truth = sys.screens(d, seeds[0], bool(cfg.study.project_screens))
    images = sys.simulator.image(fine)
    amp, support = camera_amplitude(sys, fine, float(cfg.study.camera_sampling))
    del fine
    rec = np.stack([unwrap_phase(sys.gs.reconstruct(images, record_at=record), sys.pupil, sys.unwrap),
                    unwrap_phase(sys.gs.reconstruct(images, record_at=record, focal_amplitude=amp,
                                                    focal_support=support), sys.pupil, sys.unwrap)])
    # rec: (method, iteration, screen, P, P) -> errors (screen, method, iteration)
    t = truth[None, None]
    out = {"error": np.moveaxis(relative_error(rec, t, sys.pupil), -1, 0)[None],
           "error_interior": np.moveaxis(relative_error(rec, t, sys.interior), -1, 0)[None]}
    if region["screen"].start == 0:
        out["phase_input"] = truth[:1]
        out["phase"] = rec[:, :, 0][None]
    return out


STUDY = Study(name="fgs", schema=FgsConfig, coords=coords, case_dims=("D_over_r0", "screen"), batch_dim="screen",
              variables=variables, setup=setup, compute=compute, summary=summary, figures=figures.make,
              validate=validate,
              **FFT_HOOKS,
              paper=PAPER, claims=CLAIMS)
