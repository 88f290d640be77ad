"""Linearity study (the paper's Figs. linearityCurves and linearityCurves_iterations).

Single Zernike modes at a range of amplitudes, measured by the high-resolution
binned nPWFS simulator (and by the modulated PWFS for its own reconstructor),
reconstructed four ways: ``linear`` (nPWFS interaction matrix), ``modulated``
(3 lambda/D, its own matrix), ``gs`` (wrapped GS phase projected on the
modes) and ``gs_unwrap`` (unwrapped first). GS runs ``gs_iterations``; the
mode of ``iteration_mode`` (Noll 19) is also recorded at 1, 25 and 200.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.figures import linearity as figures
from pipeline.reconstruct.registry import reconstruct
from pipeline.system import validate_system
from pipeline.claims.linearity import CLAIMS, PAPER
from pipeline.summaries.linearity import summary
from studies.common import (FFT_HOOKS, interaction_matrices, reconstructors, system_of, uses_modulated,
                            validate_reconstructors)

#: Every reconstructor, in the coordinate's order; a run has those its mask has (``study.reconstructors``).
RECONSTRUCTORS = ("linear", "modulated", "analytic", "gs", "gs_unwrap")


@dataclass
class LinearityConfig(StudyConfig):
    name: str = "linearity"
    modes: List[int] = field(default_factory=lambda: [6, 19, 150, 490])   # the modes injected, Noll indices
    amplitude_max: float = 3.0        # largest amplitude, rad rms
    n_amplitudes: int = 41            # amplitudes from -amplitude_max to +amplitude_max
    gs_iterations: int = 25           # GS iterations of the gs and gs_unwrap reconstructions
    iteration_mode: int = 19          # Noll index of the mode also recorded at every n_iter
    # GS iterations at which iteration_mode is recorded (2: "two suffice at small phase")
    n_iter: List[int] = field(default_factory=lambda: [1, 2, 25, 200])
    # null: every reconstructor of RECONSTRUCTORS the mask has (pyramid: linear, modulated, gs, gs_unwrap)
    reconstructors: Optional[List[str]] = None
    batch_size: int = 6


def validate(cfg) -> None:
    validate_system(cfg.system)
    s = cfg.study
    n_modes = int(cfg.system.n_modes)
    if not s.modes or min(s.modes) < 2 or max(s.modes) > n_modes + 1:
        raise ValueError(f"study.modes: Noll indices must lie in [2, {n_modes + 1}] (system.n_modes = {n_modes})")
    if s.iteration_mode not in s.modes:
        raise ValueError(f"study.iteration_mode: {s.iteration_mode} is not in study.modes")
    if not s.amplitude_max > 0 or s.n_amplitudes < 2:
        raise ValueError("study.amplitude_max: must be > 0, with study.n_amplitudes >= 2")
    if s.gs_iterations < 1 or not s.n_iter or min(s.n_iter) < 1:
        raise ValueError("study.gs_iterations: GS iterations must be >= 1 (also study.n_iter)")
    validate_reconstructors(cfg, RECONSTRUCTORS)


def amplitudes(cfg) -> np.ndarray:
    a = float(cfg.study.amplitude_max)
    return np.linspace(-a, a, int(cfg.study.n_amplitudes))


def coords(cfg) -> dict:
    return {"mode": np.asarray(cfg.study.modes, dtype=int), "amplitude": amplitudes(cfg),
            "reconstructor": np.asarray(reconstructors(cfg, RECONSTRUCTORS)),
            "n_iter": np.asarray(sorted(set(int(k) for k in cfg.study.n_iter)))}


def variables(cfg) -> dict:
    return {
        "measured": Variable(("mode", "amplitude", "reconstructor"), units="rad",
                             description="reconstructed coefficient of the injected mode (rad rms)"),
        "crosstalk": Variable(("mode", "amplitude", "reconstructor"), units="rad",
                              description="rms of all other reconstructed coefficients"),
        "measured_iter": Variable(("amplitude", "n_iter"), units="rad",
                                  description="GS + unwrapping coefficient of the iteration mode, per n_iter"),
    }


def setup(cfg, cache):
    return system_of(cfg, cache, with_modulated=uses_modulated(cfg, RECONSTRUCTORS))


def _split(coeffs, k):
    """(injected coefficient, rms of the others) of coefficient vectors (..., K)."""
    others = np.delete(coeffs, k, axis=-1)
    return coeffs[..., k], np.sqrt(np.mean(others**2, axis=-1))


def compute(sys, cfg, region, seeds) -> dict:
    noll = int(np.asarray(cfg.study.modes)[region["mode"]][0])
    k = int(np.nonzero(sys.basis.noll == noll)[0][0])
    amp = amplitudes(cfg)[region["amplitude"]]
    fine = amp[:, None, None] * sys.basis_fine.modes[k][None]
    images = sys.simulator.image(fine)
    del fine
    names = reconstructors(cfg, RECONSTRUCTORS)
    if "modulated" in names:
        mod_images = sys.modulated.image(amp[:, None, None] * sys.modulated_basis.modes[k][None])
    record = [int(cfg.study.gs_iterations)]
    is_iter_mode = noll == int(cfg.study.iteration_mode)
    if is_iter_mode:
        record = sorted(set(record) | set(int(i) for i in cfg.study.n_iter))
    gs_at = int(cfg.study.gs_iterations)
    # GS at every recorded iteration count from one run (the iteration mode's curve, measured_iter, is GS +
    # unwrap's); the other budgeted reconstructors at gs_iterations
    gs_names = [n for n in ("gs", "gs_unwrap") if n in names or (n == "gs_unwrap" and is_iter_mode)]
    res = reconstruct(sys, gs_names, sys.noiseless(images), budgets=record)
    res.update(reconstruct(sys, [n for n in names if n not in gs_names], sys.noiseless(images), budgets=gs_at,
                           modulated_images=mod_images if "modulated" in names else None))
    coeffs = np.stack([res[r].modal(sys.basis, gs_at) for r in names], axis=1)
    measured, crosstalk = _split(coeffs, k)
    out = {"measured": measured[None], "crosstalk": crosstalk[None]}
    if is_iter_mode:
        want = coords(cfg)["n_iter"]
        unwrapped = res["gs_unwrap"].phase
        proj = sys.basis.project(unwrapped[[record.index(int(i)) for i in want]])[..., k]   # (n_iter, amplitude)
        out["measured_iter"] = proj.T
    return out


STUDY = Study(name="linearity", schema=LinearityConfig, coords=coords, case_dims=("mode", "amplitude"),
              batch_dim="amplitude", variables=variables, setup=setup, compute=compute, summary=summary,
              figures=figures.make, validate=validate,
              shared=lambda cfg: interaction_matrices(cfg, modulated=uses_modulated(cfg, RECONSTRUCTORS)),
              **FFT_HOOKS,
              paper=PAPER, claims=CLAIMS)
