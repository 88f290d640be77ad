"""Sensors study (beyond the paper): GS across the Fourier-filtering family.

The paper ends on "the GS algorithm ... can be used for all Fourier-Filtering
WFS". This study measures it for the 4-sided pyramid, the 3-sided pyramid and
the Zernike WFS: von Kármán screens (as ``dynamic_range``) and Z19 (as
``linearity``) at signed amplitudes, measured by each mask's 4x finer binned
simulator and reconstructed by the linear reconstructor, GS (wrapped
and unwrapped) and, for the ZWFS, N'Diaye et al. (2013)'s analytic formula;
plus the noise each propagates on a flat wavefront at two fluxes. There is
no paper claim to judge: the summary gives numbers only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

import numpy as np

from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.figures import sensors as figures
from pipeline.noise import noisy_draws
from pipeline.reconstruct.metrics import modal_noise, relative_error
from pipeline.reconstruct.registry import check_names, reconstruct
from pipeline.system import has_reconstructor, validate_system
from pipeline.claims.sensors import PAPER
from pipeline.figures.sensors import Z19, report_table
from pipeline.summaries.sensors import summary
from studies.common import FFT_HOOKS, SOLVER_RECONSTRUCTORS, MaskSystems, check_positive, mask_matrices, validate_masks

RECONSTRUCTORS = ("linear", "analytic", "gs", "gs_unwrap")


@dataclass
class SensorsConfig(StudyConfig):
    name: str = "sensors"
    # the masks compared (mask kinds)
    masks: List[str] = field(default_factory=lambda: ["pyramid", "pyramid3", "zernike"])
    reconstructors: List[str] = field(default_factory=lambda: list(RECONSTRUCTORS))   # each on the masks that have it
    # Signed amplitudes, rad rms: a screen scaled to rms |a| times sign(a); Z19 with coefficient a.
    amplitudes: List[float] = field(default_factory=lambda: sorted(
        s * a for s in (-1, 1) for a in (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75,
                                         2.0, 2.5, 3.0)))
    n_screens: int = 10             # screens per amplitude
    d_over_r0: float = 8.0          # the screens' D/r0, r0 at system.wavelength: sets only their shape (rescaled)
    project_screens: bool = True    # project them on the modal basis (the linear reconstructor's space)
    gs_iterations: int = 25         # the paper's headline GS (its 3x range is at 25 iterations)
    # photons per frame (the detector's total) of the noise part
    photons: List[float] = field(default_factory=lambda: [1.0e4, 1.0e6])
    noise_draws: int = 20           # photon-noise realisations per flux
    batch_size: int = 4


def validate(cfg) -> None:
    validate_system(cfg.system)
    s = cfg.study
    check_positive(s, "d_over_r0")
    validate_masks(cfg)
    # each on the masks that have it: refused only where none of study.masks has it
    check_names(s.reconstructors, None, "study.reconstructors", allowed=RECONSTRUCTORS + SOLVER_RECONSTRUCTORS)
    for r in s.reconstructors:
        if not any(has_reconstructor(k, r) for k in s.masks):
            check_names([r], s.masks[0], "study.reconstructors")
    a = [float(v) for v in s.amplitudes]
    if not a or 0.0 in a or len(set(a)) != len(a) or a != sorted(a):
        raise ValueError("study.amplitudes: needs distinct increasing non-zero amplitudes (rad rms)")
    if s.n_screens < 1:
        raise ValueError(f"study.n_screens: must be >= 1, got {s.n_screens}")
    if s.gs_iterations < 1:
        raise ValueError(f"study.gs_iterations: must be >= 1, got {s.gs_iterations}")
    if len(s.photons) < 1 or min(s.photons) <= 0:
        raise ValueError("study.photons: needs fluxes > 0 (photons per frame)")
    if s.noise_draws < 2:
        raise ValueError(f"study.noise_draws: must be >= 2 (a variance), got {s.noise_draws}")
    if cfg.system.n_modes < Z19:
        raise ValueError(f"system.n_modes: the sensors study measures Z{Z19}; needs >= {Z19}, "
                         f"got {cfg.system.n_modes}")


def coords(cfg) -> dict:
    s = cfg.study
    return {"mask": np.asarray(list(s.masks)), "amplitude": np.round(np.asarray(list(s.amplitudes), float), 6),
            "screen": np.arange(int(s.n_screens)), "reconstructor": np.asarray(list(s.reconstructors)),
            "photons": np.asarray(list(s.photons), float)}


def variables(cfg) -> dict:
    d = ("mask", "reconstructor", "amplitude", "screen")
    nan_note = "; NaN where the mask has no such reconstructor"
    return {
        "error": Variable(d, units="1", description="eps = rms(phi_rec - phi_in)/rms(phi_in), full pupil, on a "
                          "screen of rms |amplitude| times sign(amplitude)" + nan_note),
        "error_interior": Variable(d, units="1", description="eps on the pupil eroded by error_erosion_px"
                                   + nan_note),
        "measured_z19": Variable(("mask", "reconstructor", "amplitude"), units="rad",
                                 description=f"reconstructed Z{Z19} coefficient for Z{Z19} of coefficient "
                                 "amplitude (rad rms)" + nan_note),
        "noise_variance": Variable(("mask", "reconstructor", "photons"), units="rad2",
                                   description="flat wavefront with photon noise: variance over draws of each "
                                   "modal coefficient of the reconstructed phase, summed over the modes" + nan_note),
        "crb": Variable(("mask", "photons"), units="rad2",
                        description="Cramér–Rao bound on noise_variance at a flat wavefront: the least modal "
                        "variance, summed over the modes, an unbiased estimator reaches from the simulator's Poisson "
                        "frames (pipeline.reconstruct.crb)"),
        "noise_over_crb": Variable(("mask", "reconstructor", "photons"), units="1",
                                   description="noise_variance over crb (>= 1 for an unbiased estimator)" + nan_note),
    }


def setup(cfg, cache):
    return MaskSystems(cfg, cache)


def _reconstruct(sys, kind, names, measurement, n_iter) -> np.ndarray:
    """Phases (..., reconstructor, P, P) of a measurement by each of ``names`` (NaN where ``kind`` has none).

    The solvers beyond GS run ``n_iter`` iteration-equivalents."""
    lead = measurement.lead
    out = np.full(lead + (len(names),) + sys.pupil.shape, np.nan)
    has = [r for r in names if has_reconstructor(kind, r)]
    res = reconstruct(sys, has, measurement, budgets=n_iter)
    for i, r in enumerate(names):
        if r in res:
            out[..., i, :, :] = res[r].pupil(sys.basis)
    return out


def compute(ctx, cfg, region, seeds) -> dict:
    s = cfg.study
    kind = str(s.masks[region["mask"].start])
    sys = ctx[kind]
    names = list(s.reconstructors)
    j = region["amplitude"].start
    a = float(coords(cfg)["amplitude"][j])
    n_iter = int(s.gs_iterations)

    screen_seeds = list(seeds.shared["screen"].reshape(-1))
    fine, truth = sys.screens(float(s.d_over_r0), screen_seeds, bool(s.project_screens), rms=a)   # rms |a|, sign a
    rec = _reconstruct(sys, kind, names, sys.noiseless(sys.simulator.image(fine)), n_iter)  # (screen, rec, P, P)
    del fine
    t = truth[:, None]
    with np.errstate(invalid="ignore"):
        out = {"error": np.moveaxis(relative_error(rec, t, sys.pupil), 0, 1)[None, :, None],
               "error_interior": np.moveaxis(relative_error(rec, t, sys.interior), 0, 1)[None, :, None]}
    if region["screen"].start == 0:
        out["measured_z19"] = _z19(sys, kind, names, a, n_iter)[None, :, None]
        if j == 0:
            noise = _noise(sys, kind, names, s, seeds.case.flat[0])
            crb = sys.crb(np.asarray(s.photons, float)).sum(axis=-1)
            out.update(noise_variance=noise[None], crb=crb[None], noise_over_crb=(noise / crb)[None])
    return out


def _z19(sys, kind, names, a, n_iter) -> np.ndarray:
    """Per reconstructor, the Z19 coefficient reconstructed from Z19 of coefficient ``a`` (rad)."""
    k = int(np.nonzero(sys.basis.noll == Z19)[0][0])
    image = sys.simulator.image(a * sys.basis_fine.modes[k])
    rec = _reconstruct(sys, kind, names, sys.noiseless(image[None]), n_iter)[0]    # (rec, P, P)
    ok = np.all(np.isfinite(rec), axis=(-2, -1))
    out = np.full(len(names), np.nan)
    out[ok] = sys.basis.project(rec[ok])[:, k]
    return out


def _noise(sys, kind, names, s, seed) -> np.ndarray:
    """(reconstructor, photons): the flat wavefront's noise, rad^2: the variance over photon-noise draws of
    each modal coefficient of the reconstructed phase, summed over the modes.

    Every reconstructor is seen through the modal basis (the linear reconstructor's space), as the
    photon_noise study does: a zonal GS phase would otherwise count noise no modal reconstructor can carry.
    """
    clean = sys.simulator.image(np.zeros((sys.simulator.n_pupil,) * 2, np.float32))
    rngs = [np.random.default_rng(q) for q in seed.spawn(len(s.photons))]
    out = np.full((len(names), len(s.photons)), np.nan)
    for f, (photons, rng) in enumerate(zip(s.photons, rngs)):
        frames = noisy_draws(clean, photons, s.noise_draws, rng)
        rec = _reconstruct(sys, kind, names, sys.counts(frames), int(s.gs_iterations))   # (draw, rec, P, P)
        for i in range(len(names)):
            if np.all(np.isfinite(rec[:, i])):
                out[i, f] = modal_noise(sys.basis.project(rec[:, i]))[0]
    return out


STUDY = Study(name="sensors", schema=SensorsConfig, coords=coords, case_dims=("mask", "amplitude", "screen"),
              batch_dim="screen", variables=variables, setup=setup, compute=compute, summary=summary,
              figures=figures.make, validate=validate, shared=mask_matrices, draws={"screen": ("screen",)},
              **FFT_HOOKS, paper=PAPER, claims=(), report=report_table)
