"""Broadband study (the paper's Figs. Z19_broadband and convergence_broadband).

Measurements in polychromatic light (flat spectrum, ``wavelength_min`` to
``wavelength_max``, ``n_wavelengths`` samples; a fixed OPD, so the phase
scales as ``lambda0 / lambda``; the PSF grows with lambda against the pyramid)
from the high-resolution binned simulator, reconstructed with the
monochromatic model at ``lambda0`` = 675 nm. ``band = mono`` is the same at
``lambda0`` alone. Two parts: Z19 linearity and a D/r0 = 4 convergence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

import numpy as np

from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.figures import broadband as figures
from pipeline.optics.polychromatic import PolychromaticSensor, flat_spectrum
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.unwrap import unwrap_phase
from pipeline.system import validate_system
from pipeline.claims.broadband import CLAIMS, PAPER
from pipeline.summaries.broadband import summary
from studies.common import FFT_HOOKS, check_positive, system_of

BANDS = ("mono", "broad")
PARTS = ("z19", "convergence")


@dataclass
class BroadbandConfig(StudyConfig):
    name: str = "broadband"
    wavelength_min: float = 550e-9     # shortest wavelength of the flat spectrum, metres
    wavelength_max: float = 800e-9     # longest wavelength of the flat spectrum, metres
    n_wavelengths: int = 50            # wavelength samples of the spectrum
    wavelength_0: float = 675e-9       # the reconstruction model's wavelength, metres
    noll: int = 19                     # Noll index of the linearity part's mode
    amplitude_max: float = 2.0         # largest linearity amplitude, rad rms at wavelength_0
    n_amplitudes: int = 21             # linearity amplitudes, from -amplitude_max to +amplitude_max
    n_iter: List[int] = field(default_factory=lambda: [1, 25, 200])   # GS iterations of the linearity part
    d_over_r0: float = 4.0             # D/r0 of the convergence part's screens, r0 at wavelength_0
    n_screens: int = 4                 # screens of the convergence part
    # GS iterations at which the convergence part's errors are recorded
    record_at: List[int] = field(default_factory=lambda: [1, 2, 5, 10, 25, 50, 100, 200, 500, 1000])
    chunk: int = 4                      # measurements simulated together (memory)
    batch_size: int = 1


def validate(cfg) -> None:
    validate_system(cfg.system)
    s = cfg.study
    check_positive(s, "d_over_r0", "amplitude_max", "wavelength_0", "wavelength_min", "wavelength_max")
    if not s.wavelength_min <= s.wavelength_0 <= s.wavelength_max:   # the band holds the reference wavelength
        key = "wavelength_min" if s.wavelength_min > s.wavelength_0 else "wavelength_max"
        raise ValueError(f"study.{key}: need wavelength_min <= wavelength_0 <= wavelength_max, got "
                         f"{s.wavelength_min:g} <= {s.wavelength_0:g} <= {s.wavelength_max:g}")
    for key, least in (("n_wavelengths", 1), ("n_amplitudes", 2), ("n_screens", 1), ("chunk", 1)):
        if s[key] < least:
            raise ValueError(f"study.{key}: must be >= {least}, got {s[key]}")
    if not 2 <= s.noll <= int(cfg.system.n_modes) + 1:
        raise ValueError(f"study.noll: must lie in [2, {int(cfg.system.n_modes) + 1}]")
    if min(s.n_iter) < 1 or min(s.record_at) < 1:
        raise ValueError("study.n_iter: iterations must be >= 1 (also study.record_at)")


def coords(cfg) -> dict:
    s = cfg.study
    return {"band": np.asarray(BANDS), "part": np.asarray(PARTS),
            "amplitude": np.linspace(-s.amplitude_max, s.amplitude_max, int(s.n_amplitudes)),
            "n_iter": np.asarray(sorted(set(int(k) for k in s.n_iter))),
            "screen": np.arange(int(s.n_screens)),
            "iteration": np.asarray(sorted(set(int(k) for k in s.record_at))),
            "wavelength": flat_spectrum(s.wavelength_min, s.wavelength_max, int(s.n_wavelengths))}


def variables(cfg) -> dict:
    return {
        "measured": Variable(("band", "n_iter", "amplitude"), units="rad",
                             description="GS + unwrapping coefficient of the injected Zernike mode"),
        "error": Variable(("band", "screen", "iteration"), units="1",
                          description="eps of GS + unwrapping on D/r0 screens, full pupil"),
        "error_interior": Variable(("band", "screen", "iteration"), units="1",
                                   description="eps on the pupil eroded by error_erosion_px"),
    }


def setup(cfg, cache):
    sys = system_of(cfg, cache, with_linear=False)
    s = cfg.study
    broad = PolychromaticSensor(sys.simulator.sensor, coords(cfg)["wavelength"], s.wavelength_0,
                                bin_factor=sys.oversample)
    return sys, {"mono": sys.simulator, "broad": broad}


def _images(sensor, fine, chunk):
    return np.concatenate([sensor.image(fine[i:i + chunk]) for i in range(0, len(fine), chunk)])


def compute(ctx, cfg, region, seeds) -> dict:
    sys, sensors = ctx
    s = cfg.study
    band, part = BANDS[region["band"].start], PARTS[region["part"].start]
    sensor = sensors[band]
    c = coords(cfg)
    if part == "z19":
        k = int(np.nonzero(sys.basis.noll == int(s.noll))[0][0])
        fine = c["amplitude"][:, None, None].astype(np.float32) * sys.basis_fine.modes[k][None]
        wrapped = sys.gs.reconstruct(_images(sensor, fine, int(s.chunk)), record_at=c["n_iter"])
        coef = sys.basis.project(unwrap_phase(wrapped, sys.pupil, sys.unwrap))[..., k]   # (n_iter, amplitude)
        return {"measured": coef[None]}
    ss = seeds.shared["screens"].flat[0].spawn(int(s.n_screens))   # the same screens in every band
    fine, truth = sys.screens(float(s.d_over_r0), ss, True)
    wrapped = sys.gs.reconstruct(_images(sensor, fine, int(s.chunk)), record_at=c["iteration"])
    unwrapped = unwrap_phase(wrapped, sys.pupil, sys.unwrap)
    return {"error": relative_error(unwrapped, truth[None], sys.pupil).T[None],
            "error_interior": relative_error(unwrapped, truth[None], sys.interior).T[None]}


STUDY = Study(name="broadband", schema=BroadbandConfig, coords=coords, case_dims=("band", "part"),
              batch_dim="part", variables=variables, setup=setup, compute=compute, summary=summary,
              figures=figures.make, validate=validate,
              **FFT_HOOKS,
              draws={"screens": ()}, paper=PAPER, claims=CLAIMS)
