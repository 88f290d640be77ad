"""Photon-noise study (the paper's Figs. noise_propag and noise_propag_modes).

A flat wavefront and one 0.75 rad rms turbulent screen, measured noise-free
by the high-resolution binned nPWFS simulator (and the modulated PWFS), then
given Poisson noise for a total photon count ``photons`` (``n_realizations``
draws each). Each reconstructor's modal coefficients vary over the draws:
their variance per mode is the propagated noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from pipeline.atmosphere import scale_to_rms
from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.figures import photon_noise as figures
from pipeline.noise import noisy_draws
from pipeline.system import validate_system
from pipeline.reconstruct.registry import reconstruct
from pipeline.claims.photon_noise import CLAIMS, PAPER
from pipeline.summaries.photon_noise import summary

CASES = ("flat", "turbulent")
from studies.common import (FFT_HOOKS, check_positive, interaction_matrices, reconstructors, system_of, uses_modulated,
                            validate_reconstructors)

#: Every reconstructor, in the coordinate's order; a run has those its mask has (``study.reconstructors``).
RECONSTRUCTORS = ("linear", "modulated", "analytic", "gs", "gs_unwrap")


@dataclass
class PhotonNoiseConfig(StudyConfig):
    name: str = "photon_noise"
    # photons per frame (the detector's total; Poisson noise), increasing
    photons: List[float] = field(default_factory=lambda: [1e2, 1e3, 8e3, 1e5, 1e6, 1e7, 1e8, 1e9])
    n_realizations: int = 200         # noise draws per photon count (>= 2: a variance)
    turbulent_rms: float = 0.75       # the turbulent case's screen, rad rms
    d_over_r0: float = 8.0            # the screen's D/r0, r0 at system.wavelength: sets only its shape (rescaled)
    gs_iterations: int = 25           # GS iterations of the gs and gs_unwrap reconstructions
    # null: every reconstructor of RECONSTRUCTORS the mask has (pyramid: linear, modulated, gs, gs_unwrap)
    reconstructors: Optional[List[str]] = None
    batch_size: int = 1


def validate(cfg) -> None:
    validate_system(cfg.system)
    s = cfg.study
    check_positive(s, "d_over_r0")
    if not s.photons or min(s.photons) <= 0 or list(s.photons) != sorted(set(s.photons)):
        raise ValueError("study.photons: needs distinct increasing photon counts > 0")
    if s.n_realizations < 2:
        raise ValueError(f"study.n_realizations: needs >= 2 draws for a variance, got {s.n_realizations}")
    if not s.turbulent_rms > 0 or s.gs_iterations < 1:
        raise ValueError("study.turbulent_rms: must be > 0 (and study.gs_iterations >= 1)")
    validate_reconstructors(cfg, RECONSTRUCTORS)


def coords(cfg) -> dict:
    return {"case": np.asarray(CASES), "photons": np.asarray(cfg.study.photons, dtype=float),
            "reconstructor": np.asarray(reconstructors(cfg, RECONSTRUCTORS)),
            "mode": np.arange(2, 2 + int(cfg.system.n_modes))}


def variables(cfg) -> dict:
    return {
        "noise_variance": Variable(("case", "photons", "reconstructor", "mode"), units="rad2",
                                   description="variance of each modal coefficient over noise draws"),
        "noise_error": Variable(("case", "photons", "reconstructor"), units="rad",
                                description="sqrt of the summed modal noise variances (rad rms over the modes)"),
        "crb": Variable(("case", "photons", "mode"), units="rad2",
                        description="Cramér–Rao bound of each modal coefficient: the least variance an unbiased "
                        "estimator reaches from the simulator's Poisson frames at this flux (its Fisher "
                        "information at the true phase; pipeline.reconstruct.crb)"),
        "noise_over_crb": Variable(("case", "photons", "reconstructor"), units="1",
                                   description="noise_variance summed over the modes over crb summed over them "
                                   "(>= 1 for an unbiased estimator; the modulated PWFS's against the nPWFS's "
                                   "bound, the study's mask)"),
        "bias_error": Variable(("case", "reconstructor"), units="rad",
                               description="noise-free modal error rms (the linear nPWFS's non-linearity offset)"),
    }


def setup(cfg, cache):
    return system_of(cfg, cache, with_modulated=uses_modulated(cfg, RECONSTRUCTORS))


def _input(sys, cfg, case: str, ss):
    """Modal coefficients of a case; the screen (the engine's shared draw ``ss``) is the same at every flux."""
    if case == "flat":
        c = np.zeros(len(sys.basis))
    else:
        _, truth = sys.screens(float(cfg.study.d_over_r0), [ss], True)
        c = sys.basis.project(scale_to_rms(truth, sys.pupil, float(cfg.study.turbulent_rms)))[0]
    return c


def _coefficients(sys, cfg, measurement, mod_images):
    """(..., reconstructor, mode): each reconstructor's modal coefficients of a measurement's frames."""
    names = reconstructors(cfg, RECONSTRUCTORS)
    res = reconstruct(sys, names, measurement, budgets=int(cfg.study.gs_iterations), modulated_images=mod_images)
    return np.stack([res[r].modal(sys.basis) for r in names], axis=-2)   # (..., rec, mode)


def compute(sys, cfg, region, seeds) -> dict:
    case = CASES[region["case"].start]
    photons = np.asarray(cfg.study.photons, dtype=float)[region["photons"]][0]
    c = _input(sys, cfg, case, seeds.shared["screen"].flat[0])
    fine = sys.basis_fine.synthesize(c.astype(np.float32))
    clean = sys.simulator.image(fine)
    modulated = uses_modulated(cfg, RECONSTRUCTORS)
    clean_mod = (sys.modulated.image(sys.modulated_basis.synthesize(c.astype(sys.modulated_basis.modes.dtype)))
                 if modulated else None)
    rng = np.random.default_rng(seeds[0, 0])
    n = int(cfg.study.n_realizations)
    noisy = noisy_draws(clean, photons, n, rng)
    noisy_mod = noisy_draws(clean_mod, photons, n, rng) if modulated else None
    coeffs = _coefficients(sys, cfg, sys.counts(noisy), noisy_mod)             # (draw, reconstructor, mode)
    var = coeffs.var(axis=0, ddof=1)
    bias = _coefficients(sys, cfg, sys.noiseless(clean[None]), None if clean_mod is None else clean_mod[None])[0] - c
    crb = sys.crb(photons, fine)[0]
    return {"noise_variance": var[None, None], "noise_error": np.sqrt(var.sum(-1))[None, None],
            "crb": crb[None, None], "noise_over_crb": (var.sum(-1) / crb.sum())[None, None],
            "bias_error": np.sqrt((bias**2).sum(-1))[None]}


STUDY = Study(name="photon_noise", schema=PhotonNoiseConfig, coords=coords, case_dims=("case", "photons"),
              batch_dim="photons", variables=variables, setup=setup, compute=compute, summary=summary,
              figures=figures.make, validate=validate,
              shared=lambda cfg: interaction_matrices(cfg, modulated=uses_modulated(cfg, RECONSTRUCTORS)),
              **FFT_HOOKS,
              draws={"screen": ()}, paper=PAPER, claims=CLAIMS)
