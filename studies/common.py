"""What several studies share: the simulated system built from ``cfg.system``.

The reconstruction model has ``pupil_px`` pixels across; measurements come
from the same sensor simulated ``oversample`` times finer and binned (never
from the reconstruction model: that would be an inverse crime). The linear
reconstructor's interaction matrix is built on that simulator, as a bench
measures its own (``system.linear_im_on=model`` builds it on the
reconstruction model instead).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.atmosphere import von_karman_screen
from pipeline.basis.zernike import ZernikeBasis
from pipeline.fft import BACKENDS, FFT_SIZE_POLICIES, fft_length
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import bin_image, circular_pupil, erode
from pipeline.optics.pwfs import BinnedSensor, ModulatedPyramid, PyramidModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import LinearReconstructor

UNWRAP_METHODS = ("wls", "skimage", "none")
DTYPES = {"complex64": np.complex64, "complex128": np.complex128}


def validate_system(system) -> None:
    """Refuse an impossible ``system`` config with the key's name."""
    checks = [
        ("pupil_px", system.pupil_px >= 8, "must be >= 8"),
        ("q", system.q >= 2, "must be >= 2 (Nyquist)"),
        ("oversample", system.oversample >= 1, "must be >= 1"),
        ("n_modes", system.n_modes >= 1, "must be >= 1"),
        ("separation", system.separation > 0, "must be > 0"),
        ("obstruction", 0 <= system.obstruction < 1, "must be in [0, 1)"),
        ("l0_over_d", system.l0_over_d > 0, "must be > 0"),
        ("push_pull", system.push_pull > 0, "must be > 0"),
        ("dtype", system.dtype in DTYPES, f"must be one of {sorted(DTYPES)}"),
        ("fft_size", system.fft_size in FFT_SIZE_POLICIES, f"must be one of {FFT_SIZE_POLICIES}"),
        ("fft_backend", system.fft_backend in BACKENDS, f"must be one of {BACKENDS}"),
        ("unwrap", system.unwrap in UNWRAP_METHODS, f"must be one of {UNWRAP_METHODS}"),
        ("linear_im_on", system.linear_im_on in ("simulator", "model"), "must be 'simulator' or 'model'"),
        ("error_erosion_px", system.error_erosion_px >= 0, "must be >= 0"),
        ("modulation_radius", system.modulation_radius > 0, "must be > 0"),
        ("modulated_oversample", system.modulated_oversample >= 1, "must be >= 1"),
    ]
    for key, ok, why in checks:
        if not ok:
            raise ValueError(f"system.{key}: {why}, got {system[key]!r}")


@dataclass
class System:
    """The built system: models, bases, reconstructors, pupils."""

    model: PyramidModel
    simulator: BinnedSensor
    basis: ZernikeBasis          # on the model grid
    basis_fine: ZernikeBasis     # on the simulator grid
    gs: GerchbergSaxton
    linear: LinearReconstructor | None
    pupil: np.ndarray
    interior: np.ndarray
    oversample: int
    unwrap: str
    l0_over_d: float
    modulated: object = None                    # sensor with image(phase) on its own grid
    modulated_basis: ZernikeBasis | None = None  # the modes on the modulated sensor's grid
    modulated_linear: LinearReconstructor | None = None

    def modulated_phase(self, phase_fine: np.ndarray) -> np.ndarray:
        """A fine-grid phase on the modulated sensor's grid (same function, resampled by block mean)."""
        f = self.simulator.n_pupil // self.modulated.n_pupil
        if f == 1:
            return phase_fine
        w = self.simulator.pupil
        num, den = bin_image(phase_fine * w, f), bin_image(w, f)
        return np.divide(num, den, out=np.zeros_like(num), where=den > 0)

    def fine_to_model(self, phase_fine: np.ndarray) -> np.ndarray:
        """Pupil-weighted block mean of fine-grid phases onto the model grid (radians)."""
        w = self.simulator.pupil
        num = bin_image(phase_fine * w, self.oversample)
        den = bin_image(w, self.oversample)
        return np.divide(num, den, out=np.zeros_like(num), where=den > 0) * (self.pupil > 0)

    def screens(self, d_over_r0: float, seeds, project: bool) -> tuple[np.ndarray, np.ndarray]:
        """von Kármán screens on the fine grid and their model-grid truth.

        With ``project`` the screens are projected on the modal basis first
        (the convergence study: no aliasing), and both grids are synthesised
        from the same coefficients.
        """
        n_fine = self.simulator.n_pupil
        fine = np.stack([von_karman_screen(n_fine, d_over_r0, self.l0_over_d, s, pupil=self.simulator.pupil)
                         for s in seeds])
        if project:
            c = self.basis_fine.project(fine)
            return self.basis_fine.synthesize(c.astype(self.basis_fine.modes.dtype)), self.basis.synthesize(c)
        return fine, self.fine_to_model(fine)


def build_system(system, cache, with_linear: bool = True, with_modulated: bool = False) -> System:
    """Build :class:`System` from a ``system`` config (interaction matrices through ``cache``).

    With ``with_modulated``, also the modulated PWFS (radius
    ``system.modulation_radius``), simulated ``system.modulated_oversample``
    times finer than the model and binned, with its own push-pull
    interaction matrix built on that same sensor.
    """
    validate_system(system)
    dtype = DTYPES[system.dtype]
    mask = FocalMask.pyramid(system.separation)
    p, o = int(system.pupil_px), int(system.oversample)
    pupil = circular_pupil(p, obstruction=system.obstruction)
    n_fft = fft_length(p, system.q, system.fft_size)
    # The forward models run on the CPU; a GPU backend serves the GS loop only.
    cpu = "auto" if system.fft_backend == "cupy" else system.fft_backend
    model = PyramidModel(pupil, mask, n_fft=n_fft, dtype=dtype, fft_backend=cpu)
    fine = PyramidModel(circular_pupil(p * o, obstruction=system.obstruction), mask, n_fft=n_fft * o,
                        dtype=dtype, fft_backend=cpu)
    simulator = BinnedSensor(fine, o)
    basis = ZernikeBasis(int(system.n_modes), p, pupil=pupil)
    basis_fine = ZernikeBasis(int(system.n_modes), p * o, pupil=fine.pupil, dtype=np.float32)
    linear = None
    if with_linear:
        on_sim = system.linear_im_on == "simulator"
        sensor, modes = (simulator, basis_fine.modes) if on_sim else (model, basis.modes)
        linear = _cached_reconstructor(cache, "npwfs-zernike", system, sensor, modes)
    extra = {}
    if with_modulated:
        mo = int(system.modulated_oversample)
        if o % mo:
            raise ValueError(f"system.modulated_oversample: {mo} must divide system.oversample = {o}")
        inner = model if mo == 1 else PyramidModel(circular_pupil(p * mo, obstruction=system.obstruction), mask,
                                                   n_fft=n_fft * mo, dtype=dtype, fft_backend=cpu)
        mod = BinnedSensor(ModulatedPyramid(inner, system.modulation_radius), mo)
        mod_basis = basis if mo == 1 else ZernikeBasis(int(system.n_modes), p * mo, pupil=inner.pupil,
                                                        dtype=np.float32)
        extra = dict(modulated=mod, modulated_basis=mod_basis,
                     modulated_linear=_cached_reconstructor(cache, "modulated-zernike", system, mod, mod_basis.modes))
    return System(model=model, simulator=simulator, basis=basis, basis_fine=basis_fine, **extra,
                  gs=GerchbergSaxton(model, backend=system.fft_backend if system.fft_backend == "cupy" else None),
                  linear=linear, pupil=pupil,
                  interior=erode(pupil, int(system.error_erosion_px)).astype(float),
                  oversample=o, unwrap=system.unwrap, l0_over_d=float(system.l0_over_d))


def _cached_reconstructor(cache, kind, system, sensor, modes) -> LinearReconstructor:
    """A push-pull reconstructor whose matrices come from ``cache`` when built before."""

    def build():
        r = LinearReconstructor(sensor, modes, amplitude=system.push_pull)
        return {"reference": r.reference, "interaction_matrix": r.interaction_matrix.astype(np.float32)}

    keys = ("pupil_px", "q", "oversample", "n_modes", "separation", "obstruction", "dtype", "push_pull",
            "linear_im_on", "fft_size")
    if kind.startswith("modulated"):
        keys += ("modulation_radius", "modulated_oversample")
    payload = {"kind": kind, **{k: system[k] for k in keys}}
    arrays = cache.get("interaction-matrix", payload, build)
    return LinearReconstructor.from_matrices(arrays["reference"], arrays["interaction_matrix"])


def pupil_axis(n_px: int) -> np.ndarray:
    """Pixel-centre coordinates across the pupil, in pupil diameters."""
    return (np.arange(n_px) - (n_px - 1) / 2) / n_px
