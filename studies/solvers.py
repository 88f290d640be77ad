"""Solvers study (beyond the paper): phase-retrieval solvers compared at equal cost on the same sensor model.

The paper's conclusion names two drawbacks of its GS: the iterations it needs
and the noise it propagates. This study puts GS beside the solvers of
:mod:`pipeline.reconstruct.solvers` (``gs_qn``, ``raar``, ``ml``) at budgets
counted in iteration-equivalents (4 FFTs of the model = one GS iteration):
von Kármán screens at several rms, measured by each mask's 4x finer binned
simulator, reconstructed at every budget from one run per solver; and the
noise each propagates on a screen at ``noise_rms`` at several fluxes, beside
the linear reconstructor's and the Cramér–Rao bound. A mask may have its own
amplitudes and noise screen (``mask_amplitudes``, ``mask_noise_rms``: the
ZWFS's range is about ten times smaller than a pyramid's). No paper claim is
judged: the summary gives numbers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np
from omegaconf import OmegaConf

from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.figures import solvers as figures
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.solvers import check_budgets, check_options, check_solver
from pipeline.system import validate_system
from pipeline.claims.solvers import PAPER
from pipeline.figures.solvers import report_table
from pipeline.reconstruct.solvers.certificate import CERTIFICATE_DESCRIPTION, STAGNATED_DESCRIPTION
from pipeline.summaries.solvers import summary
from studies.common import (FFT_HOOKS, MaskSystems, amplitudes_of, check_amplitudes, check_positive, mask_matrices,
                            noise_rms_of, per_mask, validate_masks)


@dataclass
class SolversConfig(StudyConfig):
    name: str = "solvers"
    # the masks compared (mask kinds)
    masks: List[str] = field(default_factory=lambda: ["pyramid", "pyramid3", "zernike"])
    # the solvers compared, of pipeline.reconstruct.solvers' SOLVERS
    solvers: List[str] = field(default_factory=lambda: ["gs", "gs_qn", "raar", "ml", "certified"])
    budgets: List[int] = field(default_factory=lambda: [5, 10, 25, 100, 400, 2000])   # costs, iteration-equivalents
    # the solvers run to the largest budget, the reference the others are matched against; the others stop at
    # the budget below it (NaN at the largest: not run); null: every solver to every budget
    reference_solvers: Optional[List[str]] = field(default_factory=lambda: ["gs"])
    # screens per amplitude (the first ones) on which the reference solvers run the largest budget (NaN there on
    # the others, where they stop at the budget below it, as the other solvers); null: every screen
    reference_screens: Optional[int] = None
    amplitudes: List[float] = field(default_factory=lambda: [0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])   # screens, rad rms
    # per mask kind, its own amplitudes (rad rms) in place of study.amplitudes: the ZWFS's range is ~10x smaller
    mask_amplitudes: Dict[str, List[float]] = field(
        default_factory=lambda: {"zernike": [0.05, 0.1, 0.2, 0.3, 0.4, 0.5]})
    n_screens: int = 20             # screens per amplitude
    d_over_r0: float = 8.0          # the screens' D/r0, r0 at system.wavelength: sets only their shape (rescaled)
    project_screens: bool = True    # project them on the modal basis (the linear reconstructor's space)
    # photons per frame (the detector's total), noise part
    photons: List[float] = field(default_factory=lambda: [1.0e4, 1.0e6, 1.0e8])
    noise_draws: int = 20           # photon-noise realisations per flux
    noise_rms: float = 0.75         # rad rms of the noise part's screen (the paper's turbulent case)
    # per mask kind, its own noise_rms, rad rms (the ZWFS's: within its range)
    mask_noise_rms: Dict[str, float] = field(default_factory=lambda: {"zernike": 0.2})
    noise_budget: int = 25          # iteration-equivalents of the noise part (the paper's 25 GS iterations)
    options: Dict[str, Any] = field(default_factory=dict)   # per solver: {gs_qn: {handoff: 20}, raar: {beta: 0.9}}
    batch_size: int = 2


def validate(cfg) -> None:
    validate_system(cfg.system)
    s = cfg.study
    check_positive(s, "d_over_r0")
    validate_masks(cfg)
    if not s.solvers or len(set(s.solvers)) != len(s.solvers):
        raise ValueError("study.solvers: needs distinct solvers")
    for name in s.solvers:
        check_solver(name, "study.solvers")
    ref = s.get("reference_solvers")
    if ref is not None and (not ref or len(set(ref)) != len(ref) or not set(ref) <= set(s.solvers)):
        raise ValueError(f"study.reference_solvers: needs distinct solvers of study.solvers ({list(s.solvers)}), "
                         f"got {list(ref)}")
    for name in s.options:
        check_solver(name, "study.options")
        if not isinstance(s.options[name], (dict,)) and not OmegaConf.is_dict(s.options[name]):
            raise ValueError(f"study.options.{name}: expected a mapping of option: value")
    try:
        budgets = check_budgets(list(s.budgets))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"study.budgets: {str(exc).removeprefix('budget: ')}") from None
    if [int(b) for b in s.budgets] != budgets:
        raise ValueError(f"study.budgets: needs distinct increasing iteration-equivalents, got {list(s.budgets)}")
    check_amplitudes(s.amplitudes, "study.amplitudes")
    for kind, a in per_mask(s, "mask_amplitudes").items():
        check_amplitudes(a, f"study.mask_amplitudes.{kind}")
    if s.n_screens < 1:
        raise ValueError(f"study.n_screens: must be >= 1, got {s.n_screens}")
    r = s.get("reference_screens")
    if r is not None and (int(r) != r or not 1 <= r <= s.n_screens):
        raise ValueError(f"study.reference_screens: must be an integer from 1 to study.n_screens ({s.n_screens}) "
                         f"or null, got {r}")
    if len(s.photons) < 1 or min(s.photons) <= 0 or list(s.photons) != sorted(set(s.photons)):
        raise ValueError("study.photons: needs distinct increasing fluxes > 0 (photons per frame)")
    if s.noise_draws < 2:
        raise ValueError(f"study.noise_draws: must be >= 2 (a variance), got {s.noise_draws}")
    if not s.noise_rms >= 0:
        raise ValueError(f"study.noise_rms: must be >= 0 (rad rms), got {s.noise_rms}")
    for kind, v in per_mask(s, "mask_noise_rms").items():
        if not float(v) >= 0:
            raise ValueError(f"study.mask_noise_rms.{kind}: must be >= 0 (rad rms), got {v}")
    if int(s.noise_budget) != s.noise_budget or s.noise_budget < 1:
        raise ValueError(f"study.noise_budget: must be an integer >= 1, got {s.noise_budget}")
    # Options are checked by building each solver on a tiny model (a wrong name or value, in one line).
    _check_options(cfg)


def _check_options(cfg) -> None:
    for name in cfg.study.solvers:
        try:
            check_options(name, solver_options(cfg, name))
        except ValueError as exc:
            raise ValueError(f"study.options.{str(exc).removeprefix('solver.')}") from None


def solver_options(cfg, name: str) -> dict:
    """``study.options.<name>`` as a plain dict (empty: the solver's defaults)."""
    o = cfg.study.options.get(name) if cfg.study.get("options") else None
    return {} if o is None else dict(OmegaConf.to_container(o) if OmegaConf.is_config(o) else o)


def coords(cfg) -> dict:
    s = cfg.study
    return {"mask": np.asarray(list(s.masks)), "solver": np.asarray(list(s.solvers)),
            "budget": np.asarray(check_budgets(list(s.budgets)), np.int64),
            # every mask's amplitudes; a mask's cases at another's are NaN
            "amplitude": np.asarray(sorted({a for k in s.masks for a in amplitudes_of(cfg, str(k))}), float),
            "screen": np.arange(int(s.n_screens)), "photons": np.asarray(list(s.photons), float)}


def variables(cfg) -> dict:
    d = ("mask", "solver", "budget", "amplitude", "screen")
    return {
        "error": Variable(d, units="1", description="eps = rms(phi_rec - phi_in)/rms(phi_in), full pupil (every "
                          "variable of these dims NaN at a budget the solver does not run: study.reference_solvers)"),
        "error_interior": Variable(d, units="1", description="eps on the pupil eroded by error_erosion_px"),
        "image_residual": Variable(d, units="1", description="||I(phi_rec) - I|| / ||I||, both on the model's "
                                   "intensity scale: the model image of the reconstruction against the measured "
                                   "image (L2; the certificate's residual)"),
        "cost": Variable(d, units="iteration-equivalents", description="cost actually spent (4 FFTs of the "
                         "model's length = 1, the certificate's included); below the budget where a solver "
                         "stopped first"),
        "certificate": Variable(d, units="1", description=CERTIFICATE_DESCRIPTION.format("the solver's phase")),
        "stagnated": Variable(d, dtype="bool", description=STAGNATED_DESCRIPTION),
        "seconds": Variable(("mask", "solver", "amplitude", "screen"), units="s",
                            description="wall time per frame of the one run that gave every budget it ran "
                                        "(not reproducible: the machine's)", reproducible=False),
        "noise_variance": Variable(("mask", "solver", "photons"), units="rad2",
                                   description="variance over photon-noise draws of each modal coefficient of the "
                                   "reconstructed phase (screen of noise_rms or the mask's mask_noise_rms, "
                                   "noise_budget), summed over the modes"),
        "bias": Variable(("mask", "solver", "photons"), units="rad",
                         description="rms over the modes of (mean over draws - true coefficient)"),
        "noise_variance_linear": Variable(("mask", "photons"), units="rad2",
                                          description="noise_variance of the linear reconstructor"),
        "bias_linear": Variable(("mask", "photons"), units="rad", description="bias of the linear reconstructor"),
        "crb": Variable(("mask", "photons"), units="rad2",
                        description="Cramér–Rao bound on noise_variance: the least modal variance, summed over the "
                        "modes, an unbiased estimator reaches from the simulator's Poisson frames of the noise "
                        "part's screen (pipeline.reconstruct.crb)"),
        "noise_over_crb": Variable(("mask", "solver", "photons"), units="1",
                                   description="noise_variance over crb (>= 1 for an unbiased estimator)"),
        "noise_over_crb_linear": Variable(("mask", "photons"), units="1",
                                          description="noise_variance_linear over crb"),
    }


def setup(cfg, cache):
    return MaskSystems(cfg, cache)


def _solve(sys, cfg, name, measurement, budgets):
    return sys.solver(name, solver_options(cfg, name)).solve(measurement, budgets)


def budgets_of(cfg, name: str, screen: int = 0) -> list[int]:
    """The budgets solver ``name`` runs on screen ``screen`` (of each amplitude): all of them for a reference
    solver (``study.reference_solvers``, or every solver where that is null) on the first
    ``study.reference_screens``, all but the largest otherwise."""
    budgets = check_budgets(list(cfg.study.budgets))
    ref, n_ref = cfg.study.get("reference_solvers"), cfg.study.get("reference_screens")
    full = (ref is None or name in ref) and (n_ref is None or screen < n_ref)
    return budgets if full or len(budgets) == 1 else budgets[:-1]


def runs_of(cfg, name: str, screens) -> list[tuple[list[int], np.ndarray]]:
    """Solver ``name``'s runs on a batch's ``screens`` (indices): (budgets, positions in the batch) per run,
    the frames that run the same budgets solved together."""
    per = [tuple(budgets_of(cfg, name, int(k))) for k in screens]
    return [(list(b), np.flatnonzero([p == b for p in per])) for b in dict.fromkeys(per)]


def compute(ctx, cfg, region, seeds) -> dict:
    s = cfg.study
    kind = str(s.masks[region["mask"].start])
    sys = ctx[kind]
    j = region["amplitude"].start
    a = float(coords(cfg)["amplitude"][j])
    budgets = check_budgets(list(s.budgets))
    own = amplitudes_of(cfg, kind)
    if a not in own:                                   # another mask's amplitude: nothing measured
        return {}
    screen_seeds = list(seeds.shared["screen"].reshape(-1))
    fine, truth = sys.screens(float(s.d_over_r0), screen_seeds, bool(s.project_screens), rms=a)
    images = sys.simulator.image(fine).astype(np.float64)
    del fine
    n_s, n_b, n_scr = len(s.solvers), len(budgets), truth.shape[0]
    out = {v: np.full((n_s, n_b, n_scr), np.nan) for v in ("error", "error_interior", "image_residual", "cost",
                                                             "certificate")}
    out["stagnated"] = np.zeros((n_s, n_b, n_scr), bool)
    seconds = np.empty((n_s, n_scr))
    screens = np.arange(region["screen"].start, region["screen"].start + n_scr)
    for i, name in enumerate(s.solvers):
        for run, f in runs_of(cfg, name, screens):      # run: a prefix of budgets; f: its frames in the batch
            t0 = time.perf_counter()
            sol = _solve(sys, cfg, name, sys.noiseless(images[f]), run)
            seconds[i, f] = (time.perf_counter() - t0) / len(f)
            j = slice(0, len(run))
            out["error"][i][j, f] = relative_error(sol.phase, truth[f][None], sys.pupil)
            out["error_interior"][i][j, f] = relative_error(sol.phase, truth[f][None], sys.interior)
            out["image_residual"][i][j, f] = sol.certificate.residual
            out["cost"][i][j, f] = sol.cost
            out["certificate"][i][j, f] = sol.certificate.score
            out["stagnated"][i][j, f] = sol.certificate.stagnated
    res = {k: v[None, :, :, None, :] for k, v in out.items()}
    res["seconds"] = seconds[None, :, None, :]
    if region["screen"].start == 0 and a == own[0]:
        res.update(_noise(sys, cfg, seeds.shared["noise"].flat[0], noise_rms_of(cfg, kind)))
    return res


def _child(seed: np.random.SeedSequence, i: int) -> np.random.SeedSequence:
    """Child ``i`` of ``seed``, whatever was spawned from it before (``spawn`` is stateful)."""
    return np.random.SeedSequence(seed.entropy, spawn_key=tuple(seed.spawn_key) + (i,))


def _noise(sys, cfg, seed, rms: float) -> dict:
    """The noise part of one mask: variance and bias of the modal coefficients over photon-noise draws of a
    screen of ``rms`` rad."""
    s = cfg.study
    n_fine = sys.simulator.n_pupil
    if rms > 0:
        fine, truth = sys.screens(float(s.d_over_r0), [_child(seed, 0)], bool(s.project_screens), rms=rms)
        fine, truth = fine[0], truth[0]
    else:
        fine, truth = np.zeros((n_fine, n_fine), np.float32), np.zeros(sys.pupil.shape)
    rngs = [np.random.default_rng(_child(seed, 1 + f)) for f in range(len(s.photons))]
    solve = {name: (lambda m, name=name: _solve(sys, cfg, name, m, [int(s.noise_budget)]).phase[0])
             for name in s.solvers}
    n = sys.propagated_noise(fine, truth, list(s.photons), int(s.noise_draws), rngs, solve)
    crb = sys.crb(np.asarray(s.photons, float), fine).sum(axis=-1)
    return {"noise_variance": n["variance"][None], "bias": n["bias"][None],
            "noise_variance_linear": n["variance_linear"][None], "bias_linear": n["bias_linear"][None],
            "crb": crb[None], "noise_over_crb": (n["variance"] / crb)[None],
            "noise_over_crb_linear": (n["variance_linear"] / crb)[None]}


STUDY = Study(name="solvers", schema=SolversConfig, coords=coords, case_dims=("mask", "amplitude", "screen"),
              batch_dim="screen", variables=variables, setup=setup, compute=compute, summary=summary,
              figures=figures.make, validate=validate, shared=mask_matrices,
              draws={"screen": ("screen",), "noise": ()}, **FFT_HOOKS, paper=PAPER, claims=(), report=report_table)
