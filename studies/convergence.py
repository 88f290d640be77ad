"""Convergence study (the paper's Figs. convergence, convergence_comparison, convergence_phases).

von Kármán screens at several D/r0, projected on the modal basis (no
aliasing), measured by the high-resolution binned simulator, reconstructed by
the linear reconstructor and by GS, unwrapped, at log-spaced iterations of one
GS run. Errors are the paper's eps on the full pupil and on the interior
(pupil eroded by ``system.error_erosion_px``).
"""

from __future__ import annotations


from dataclasses import dataclass, field
from typing import List

import numpy as np

from pipeline.atmosphere import pupil_rms
from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.figures import convergence as figures
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.unwrap import unwrap_phase
from pipeline.system import pupil_axis, validate_system
from pipeline.claims.convergence import CLAIMS, PAPER
from pipeline.summaries.convergence import summary
from studies.common import FFT_HOOKS, interaction_matrices, system_of, validate_screen_study


@dataclass
class ConvergenceConfig(StudyConfig):
    name: str = "convergence"
    # D/r0 of the screens, r0 at system.wavelength
    d_over_r0: List[float] = field(default_factory=lambda: [1.0, 4.0, 8.0, 32.0])
    n_screens: int = 2                # von Karman screens per D/r0
    # GS iterations at which phases and errors are recorded (one GS run)
    record_at: List[int] = field(default_factory=lambda: [1, 2, 5, 10, 25, 50, 100, 200, 500, 1000])
    project_screens: bool = True      # project the screens on the modal basis first (no aliasing)
    batch_size: int = 2


def validate(cfg) -> None:
    validate_system(cfg.system)
    validate_screen_study(cfg.study)


def coords(cfg) -> dict:
    p = int(cfg.system.pupil_px)
    return {
        "D_over_r0": np.asarray(cfg.study.d_over_r0, dtype=float),
        "screen": np.arange(int(cfg.study.n_screens)),
        "iteration": np.asarray(sorted(set(int(k) for k in cfg.study.record_at))),
        "y": pupil_axis(p),
        "x": pupil_axis(p),
    }


def variables(cfg) -> dict:
    e = "D_over_r0", "screen", "iteration"
    c = "D_over_r0", "screen"
    m = "D_over_r0", "y", "x"
    mi = "D_over_r0", "iteration", "y", "x"
    return {
        "error_gs": Variable(e, units="1", description="eps of GS + unwrapping, full pupil"),
        "error_gs_wrapped": Variable(e, units="1", description="eps of GS without unwrapping, full pupil"),
        "error_gs_interior": Variable(e, units="1", description="eps of GS + unwrapping, eroded pupil"),
        "error_linear": Variable(c, units="1", description="eps of the linear reconstructor, full pupil"),
        "error_linear_interior": Variable(c, units="1", description="eps of the linear reconstructor, eroded pupil"),
        "input_rms": Variable(c, units="rad", description="rms of the input phase over the pupil"),
        "phase_input": Variable(m, units="rad", description="input phase of screen 0"),
        "phase_linear": Variable(m, units="rad", description="linear reconstruction of screen 0"),
        "phase_gs": Variable(mi, units="rad", description="GS + unwrapping of screen 0"),
        "phase_gs_wrapped": Variable(mi, units="rad", description="GS wrapped phase of screen 0"),
    }


def setup(cfg, cache):
    return system_of(cfg, cache)


def compute(sys, cfg, region, seeds) -> dict:
    d_over_r0 = float(np.asarray(cfg.study.d_over_r0)[region["D_over_r0"]][0])
    record = coords(cfg)["iteration"]
    fine, truth = sys.screens(d_over_r0, seeds[0], bool(cfg.study.project_screens))
    images = sys.simulator.image(fine)
    del fine
    phase_lin = sys.basis.synthesize(sys.linear.reconstruct(images))
    wrapped = sys.gs.reconstruct(images, record_at=record)            # (iteration, screen, P, P)
    unwrapped = unwrap_phase(wrapped, sys.pupil, sys.unwrap)
    t = truth[None]
    out = {
        "error_gs": relative_error(unwrapped, t, sys.pupil).T[None],
        "error_gs_wrapped": relative_error(wrapped, t, sys.pupil).T[None],
        "error_gs_interior": relative_error(unwrapped, t, sys.interior).T[None],
        "error_linear": relative_error(phase_lin, truth, sys.pupil)[None],
        "error_linear_interior": relative_error(phase_lin, truth, sys.interior)[None],
        "input_rms": pupil_rms(truth, sys.pupil)[None],
    }
    if region["screen"].start == 0:
        out.update(phase_input=truth[:1], phase_linear=phase_lin[:1],
                   phase_gs=unwrapped[:, 0][None], phase_gs_wrapped=wrapped[:, 0][None])
    return out


STUDY = Study(name="convergence", schema=ConvergenceConfig, coords=coords, case_dims=("D_over_r0", "screen"),
              batch_dim="screen", variables=variables, setup=setup, compute=compute, summary=summary,
              figures=figures.make, validate=validate,
              shared=lambda cfg: interaction_matrices(cfg, modulated=False),
              **FFT_HOOKS,
              paper=PAPER, claims=CLAIMS)
