"""The simulated system a ``system`` config describes: sensors, bases, reconstructors, pupils.

The reconstruction model has ``pupil_px`` pixels across; measurements come
from the same sensor simulated ``oversample`` times finer and binned (never
from the reconstruction model: that would be an inverse crime). The linear
reconstructor's interaction matrix is built on that simulator, as a bench
measures its own (``system.linear_im_on=model`` builds it on the
reconstruction model instead). The sensor is the Fourier-filtering model
with the mask ``system.mask`` names (:data:`pipeline.optics.mask.MASKS`).

Pure: ``system`` is any mapping with attribute access (the ``system``
config); interaction matrices come from the caller (``matrices(kind)``),
which builds them in chunks (:func:`matrix_chunk`, :func:`combine_matrix_chunks`)
and caches them. The one file it reads is a pupil image (``system.pupil.file``).

The pupil (:func:`system_pupil`) is a disk of ``system.obstruction`` unless ``system.pupil`` gives it
structure (segments, gaps, missing segments, vanes, an illumination gradient) or an image; every grid (the
model's, the simulator's, GS's grey edge) samples the same pupil.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from pipeline.atmosphere import pupil_rms, von_karman_screen
from pipeline.basis.zernike import ZernikeBasis
from pipeline.fft import BACKENDS, FFT_SIZE_POLICIES, fft_length, to_host
from pipeline.optics.focal_camera import psf_camera, psf_on_model_grid
from pipeline.optics.mask import build_mask, mask_payload
from pipeline.optics.pupil import (PupilSpec, bin_image, circular_pupil, draw_missing_segments, erode, resample_pupil,
                                   telescope_pupil)
from pipeline.optics.pwfs import BinnedSensor, ModulatedPyramid
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.crb import cramer_rao, fisher_information, image_jacobian
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import IM_METHODS, LinearReconstructor, interaction_chunk, tall_pinv
from pipeline.noise import noisy_draws
from pipeline.reconstruct.measurement import Measurement
from pipeline.reconstruct.metrics import modal_noise
from pipeline.reconstruct.solvers.certificate import model_floor
from pipeline.reconstruct.registry import RECONSTRUCTORS, check_names, parse
from pipeline.reconstruct.solvers import SOLVERS, Solver, build_solver
from pipeline.reconstruct.zernike_analytic import ZernikeAnalytic

UNWRAP_METHODS = ("wls", "wls_fast", "skimage", "none")
#: The phases' rms [rad] at which :attr:`System.floor` calibrates the model's floor, and the screen's seed.
FLOOR_RMS = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0)
FLOOR_SEED = 20_261_224
DTYPES = {"complex64": np.complex64, "complex128": np.complex128}


def validate_system(system) -> None:
    """Refuse an impossible ``system`` config with the key's name."""
    checks = [
        ("pupil_px", system.pupil_px >= 8, "must be >= 8"),
        ("q", system.q >= 2, "must be >= 2 (Nyquist)"),
        ("oversample", system.oversample >= 1, "must be >= 1"),
        ("n_modes", system.n_modes >= 1, "must be >= 1"),
        ("obstruction", 0 <= system.obstruction < 1, "must be in [0, 1)"),
        ("l0_over_d", system.l0_over_d > 0, "must be > 0"),
        ("wavelength", system.wavelength > 0, "must be > 0 (metres)"),
        ("push_pull", system.push_pull > 0, "must be > 0"),
        ("dtype", system.dtype in DTYPES, f"must be one of {sorted(DTYPES)}"),
        ("fft_size", system.fft_size in FFT_SIZE_POLICIES, f"must be one of {FFT_SIZE_POLICIES}"),
        ("fft_backend", system.fft_backend in BACKENDS, f"must be one of {BACKENDS}"),
        ("unwrap", system.unwrap in UNWRAP_METHODS, f"must be one of {UNWRAP_METHODS}"),
        ("im_method", im_method(system) in IM_METHODS, f"must be one of {IM_METHODS}"),
        ("linear_im_on", system.linear_im_on in ("simulator", "model"), "must be 'simulator' or 'model'"),
        ("pupil_edge", system.get("pupil_edge", "binary") in ("binary", "grey"), "must be 'binary' or 'grey'"),
        ("error_erosion_px", system.error_erosion_px >= 0, "must be >= 0"),
        ("modulation_radius", system.modulation_radius > 0, "must be > 0"),
        ("modulated_oversample", system.modulated_oversample >= 1, "must be >= 1"),
    ]
    for key, ok, why in checks:
        if not ok:
            raise ValueError(f"system.{key}: {why}, got {system[key]!r}")
    _validate_pupil(system)
    build_mask(system.mask)   # an unknown kind or impossible parameter, named system.mask.<key>
    if system.mask.kind == "zernike" and not system.mask.dot_diameter < system.pupil_px:
        # The model's focal field is pupil_px lambda/D across (n_fft / q = pupil_px at every fft_size).
        raise ValueError(f"system.mask.dot_diameter: {system.mask.dot_diameter} lambda/D does not fit in the "
                         f"model's focal field ({system.pupil_px} lambda/D across)")


@dataclass
class System:
    """The built system: models, bases, reconstructors, pupils."""

    model: FourierFilterModel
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
    analytic: ZernikeAnalytic | None = None      # the ZWFS's N'Diaye et al. formula (a zernike mask only)
    _solvers: dict = field(default_factory=dict, repr=False)
    _floor: np.ndarray | None = field(default=None, repr=False)
    _fisher: dict = field(default_factory=dict, repr=False)

    @property
    def floor(self) -> np.ndarray:
        """The model's floor against the phase's rms (:func:`~pipeline.reconstruct.solvers.certificate.model_floor`),
        (rms [rad], floor) pairs: the measuring simulator's image of known phases against the model's, as a
        bench calibrates it with its reference frame and known shapes; computed once.

        The phases: flat, and one von Kármán screen (D/r0 = 8 shape, fixed seed, on the modal basis: a phase
        the model holds exactly) scaled to each of :data:`FLOOR_RMS`. The model's image is the one the
        certificate compares with a frame: through GS's pupil amplitude (``system.pupil_edge``). A pyramid's
        floor doubles from flat to 2 rad rms; a Zernike WFS's stays within 30 %.
        """
        if self._floor is None:
            a = to_host(self.gs.pupil_amplitude, self.gs.xp)
            fine, truth = self.screens(8.0, [np.random.SeedSequence(FLOOR_SEED)], True)
            k = 1.0 / float(pupil_rms(truth[0], self.pupil))
            rows = []
            for rms in FLOOR_RMS:
                ref = self.simulator.image(fine[0] * np.float32(rms * k))
                e = self.model.propagate(self.model.pupil_field(truth[0] * (rms * k), amplitude=a))
                rows.append((rms, model_floor(ref, np.abs(e) ** 2)))
            self._floor = np.asarray(rows)
        return self._floor

    def crb(self, photons, phase_fine: np.ndarray | None = None) -> np.ndarray:
        """Each mode's Cramér–Rao bound (n_photons, n_modes) [rad^2] for the simulator's Poisson frames.

        Frames of ``photons`` photo-electrons (no read noise) of the fine-grid
        ``phase_fine`` (None: flat), the bound on the modal coefficients of
        :attr:`basis` (:mod:`pipeline.reconstruct.crb`), from the measuring
        simulator's Fisher information: what made the frames, not the model.
        The unit-flux Fisher matrix is kept per phase (a few: one Jacobian
        costs ``n_modes`` propagations of the simulator).
        """
        key = None if phase_fine is None else hashlib.sha1(np.ascontiguousarray(phase_fine).tobytes()).hexdigest()
        if key not in self._fisher:
            phase = np.zeros((self.simulator.n_pupil,) * 2, np.float32) if phase_fine is None else phase_fine
            jac = image_jacobian(self.simulator, self.basis_fine.modes, phase_fine)
            if len(self._fisher) >= 4:
                self._fisher.pop(next(iter(self._fisher)))
            self._fisher[key] = fisher_information(jac, self.simulator.image(phase), 1.0)[0]
        photons = np.atleast_1d(np.asarray(photons, float))
        return cramer_rao(photons[:, None, None] * self._fisher[key])

    def noiseless(self, images: np.ndarray) -> Measurement:
        """The simulator's noiseless ``images`` (any scale) as a measurement, with the model's floor."""
        return Measurement.noiseless(images, "relative", floor=self.floor)

    def counts(self, frames: np.ndarray, read_noise: float = 0.0) -> Measurement:
        """Noisy frames in photo-electrons (every photon on the model's grid) as a measurement, with the
        model's floor."""
        return Measurement.counts(frames, read_noise=read_noise, floor=self.floor)

    def propagated_noise(self, fine: np.ndarray, truth: np.ndarray, photons, draws: int, rngs, reconstructors: dict
                         ) -> dict:
        """The noise reconstructors propagate from one phase's photon noise, in the modal basis.

        At each flux of ``photons`` (photo-electrons a frame; ``rngs``: a generator each), ``draws`` Poisson
        frames of the simulator's image of ``fine`` (the fine grid's phase, rad) are reconstructed by the linear
        reconstructor and by each of ``reconstructors`` (name -> callable(Measurement) -> phase (draws, P, P)
        [rad]); each one's modal coefficients give (:func:`~pipeline.reconstruct.metrics.modal_noise`) their
        variance over the draws summed over the modes [rad^2] and the rms of their mean's bias against
        ``truth``'s coefficients [rad]. Returns ``variance``, ``bias`` (reconstructor, flux) and
        ``variance_linear``, ``bias_linear`` (flux,).
        """
        c_true, clean = self.basis.project(truth), self.simulator.image(fine)
        var = np.full((len(reconstructors), len(photons)), np.nan)
        bias = np.full_like(var, np.nan)
        var_lin, bias_lin = np.full(len(photons), np.nan), np.full(len(photons), np.nan)
        for f, (flux, rng) in enumerate(zip(photons, rngs)):
            frames = noisy_draws(clean, flux, draws, rng)
            var_lin[f], bias_lin[f] = modal_noise(self.linear.reconstruct(frames), c_true)
            for i, reconstruct in enumerate(reconstructors.values()):
                var[i, f], bias[i, f] = modal_noise(self.basis.project(reconstruct(self.counts(frames))), c_true)
        return {"variance": var, "bias": bias, "variance_linear": var_lin, "bias_linear": bias_lin}

    def solver(self, name: str, options: dict | None = None, unwrap: str | None = None):
        """The solver ``name`` (:data:`pipeline.reconstruct.solvers.SOLVERS`) over this system's GS, unwrapping
        (or ``unwrap``) and modal basis, with ``options`` over its defaults (a turbulence prior's ``l0_over_d``:
        the system's); built once per (name, options, unwrapping)."""
        unwrap = self.unwrap if unwrap is None else unwrap
        if "l0_over_d" in SOLVERS.get(name, Solver).defaults:      # a turbulence prior: the system's outer scale
            options = {"l0_over_d": self.l0_over_d, **(options or {})}
        key = (name, json.dumps(options or {}, sort_keys=True), unwrap)
        if key not in self._solvers:
            self._solvers[key] = build_solver(name, self.gs, unwrap=unwrap, basis=self.basis, options=options)
        return self._solvers[key]

    def _block_mean(self, phase_fine: np.ndarray, factor: int) -> np.ndarray:
        """Pupil-weighted mean of fine-grid phases over ``factor x factor`` blocks (radians)."""
        if factor == 1:
            return phase_fine
        w = self.simulator.pupil
        num, den = bin_image(phase_fine * w, factor), bin_image(w, factor)
        return np.divide(num, den, out=np.zeros_like(num), where=den > 0)

    def modulated_phase(self, phase_fine: np.ndarray) -> np.ndarray:
        """A fine-grid phase on the modulated sensor's grid (same function, resampled by block mean)."""
        return self._block_mean(phase_fine, self.simulator.n_pupil // self.modulated.n_pupil)

    def fine_to_model(self, phase_fine: np.ndarray) -> np.ndarray:
        """Pupil-weighted block mean of fine-grid phases onto the model grid (radians)."""
        return self._block_mean(phase_fine, self.oversample) * (self.pupil > 0)

    def screens(self, d_over_r0: float, seeds, project: bool, rms: float | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """von Kármán screens on the fine grid and their model-grid truth.

        With ``project`` the screens are projected on the modal basis first
        (the convergence study: no aliasing), and both grids are synthesised
        from the same coefficients. With ``rms`` (rad) each pair is rescaled
        so that its truth has rms ``|rms|`` over the model's pupil, its sign
        that of ``rms``; ``d_over_r0`` then sets only the screens' shape.
        """
        n_fine = self.simulator.n_pupil
        fine = np.stack([von_karman_screen(n_fine, d_over_r0, self.l0_over_d, s, pupil=self.simulator.pupil)
                         for s in seeds])
        if project:
            c = self.basis_fine.project(fine)
            fine, truth = self.basis_fine.synthesize(c.astype(self.basis_fine.modes.dtype)), self.basis.synthesize(c)
        else:
            truth = self.fine_to_model(fine)
        if rms is None:
            return fine, truth
        scale = rms / pupil_rms(truth, self.pupil)
        return fine * scale[:, None, None].astype(fine.dtype), truth * scale[:, None, None]


@dataclass
class Sensors:
    """The forward models of a ``system`` config, without matrices."""

    model: FourierFilterModel
    simulator: BinnedSensor
    basis: ZernikeBasis
    basis_fine: ZernikeBasis
    modulated: object = None
    modulated_basis: ZernikeBasis | None = None

    def matrix_sensor(self, kind: str):
        """(sensor, modes on its grid) on which interaction matrix ``kind`` is built."""
        if kind == "modulated-zernike":
            return self.modulated, self.modulated_basis.modes
        return self.simulator, self.basis_fine.modes


def build_sensors(system, with_modulated: bool = False) -> Sensors:
    """The models of ``system``, kept per worker process (they are rebuilt only for a new config).

    With ``with_modulated``, also the modulated PWFS (radius
    ``system.modulation_radius``), simulated ``system.modulated_oversample``
    times finer than the model and binned.
    """
    plain = plain_config(system)
    # Kept apart, so that the studies of one cluster (study=all) share the plain sensors whichever
    # of them also needs the modulated one.
    # One per mask kind: a study of several masks (sensors) keeps each one's (their bases are shared).
    s = _kept(f"sensors/{plain['mask']['kind']}", plain, lambda: _build_sensors(system))
    if not with_modulated:
        return s
    modulated, basis = _kept("modulated-sensor", plain, lambda: _build_modulated(system, s))
    return replace(s, modulated=modulated, modulated_basis=basis)


#: What this process built, one per kind: ``{kind: (key, object)}``.
_BUILT: dict = {}


def _kept(kind: str, config: dict, build: Callable):
    """``build()``, kept in this process while ``config`` stays the same (one object per kind).

    Workers run one campaign at a time: a new config of a kind frees the
    previous one's memory before building.
    """
    key = json.dumps(config, sort_keys=True, default=str)
    if _BUILT.get(kind, (None,))[0] != key:
        _BUILT.pop(kind, None)
        _BUILT[kind] = (key, build())
    return _BUILT[kind][1]


def plain_config(x):
    """A config (an OmegaConf node or any mapping/sequence) as plain dicts and lists."""
    if isinstance(x, Mapping):
        return {k: plain_config(v) for k, v in x.items()}
    if isinstance(x, Sequence) and not isinstance(x, (str, bytes)):
        return [plain_config(v) for v in x]
    return x


def _build_sensors(system):
    validate_system(system)
    dtype = DTYPES[system.dtype]
    mask = build_mask(system.mask)
    p, o = int(system.pupil_px), int(system.oversample)
    pupil = system_pupil(system, p)
    n_fft = fft_length(p, system.q, system.fft_size)
    cpu = cpu_backend(system)
    model = FourierFilterModel(pupil, mask, n_fft=n_fft, dtype=dtype, fft_backend=cpu)
    fine = FourierFilterModel(system_pupil(system, p * o), mask, n_fft=n_fft * o, dtype=dtype, fft_backend=cpu)
    basis, basis_fine = _kept("bases", {"n_modes": int(system.n_modes), "pupil_px": p, "oversample": o,
                                        "obstruction": system.obstruction, **pupil_key(system)},
                              lambda: (ZernikeBasis(int(system.n_modes), p, pupil=pupil),
                                       ZernikeBasis(int(system.n_modes), p * o, pupil=fine.pupil, dtype=np.float32)))
    return Sensors(model=model, simulator=BinnedSensor(fine, o), basis=basis, basis_fine=basis_fine)


def _build_modulated(system, s: Sensors):
    """(modulated sensor, its basis) of ``system``, beside the plain sensors ``s``."""
    p, o, mo = int(system.pupil_px), int(system.oversample), int(system.modulated_oversample)
    check_reconstructors(system.mask.kind, ["modulated"], "system.mask.kind")
    if o % mo:
        raise ValueError(f"system.modulated_oversample: {mo} must divide system.oversample = {o}")
    model = s.model
    inner = model if mo == 1 else FourierFilterModel(
        system_pupil(system, p * mo), model.mask, n_fft=model.n_fft * mo, dtype=model.dtype,
        fft_backend=cpu_backend(system))
    basis = s.basis if mo == 1 else ZernikeBasis(int(system.n_modes), p * mo, pupil=inner.pupil, dtype=np.float32)
    return BinnedSensor(ModulatedPyramid(inner, system.modulation_radius), mo), basis


def cpu_backend(system):
    """The forward models' FFT backend: a name, or auto's plan per length (``system.fft_plan``).

    The forward models run on the CPU; a GPU backend serves the GS loop only.
    """
    if system.fft_backend == "cupy":
        return "auto"
    if system.fft_backend == "auto" and system.get("fft_plan"):
        return {int(n): str(b) for n, b in system.fft_plan.items()}
    return system.fft_backend


def fft_lengths(system) -> dict:
    """``{role: n}``: the FFT lengths of the model, the measurement simulator and the modulated sensor."""
    s = system
    n = fft_length(int(s.pupil_px), s.q, s.fft_size)
    return {"model": n, "simulator": n * int(s.oversample), "modulated": n * int(s.modulated_oversample)}


def build_system(system, matrices: Callable | None = None, with_linear: bool = True,
                 with_modulated: bool = False) -> System:
    """Build :class:`System` from a ``system`` config.

    ``matrices(kind)`` returns interaction matrix ``kind``'s arrays (``reference``,
    ``interaction_matrix``, ``command_matrix``, as :func:`combine_matrix_chunks`
    makes them), needed with ``with_linear``: ``npwfs-zernike`` (on the
    simulator) or ``npwfs-zernike-on-model`` for ``system.linear_im_on``, and
    ``modulated-zernike`` for the modulated PWFS (``with_modulated``), built on
    that same sensor.
    """
    s = build_sensors(system, with_modulated)
    if (with_linear or with_modulated) and matrices is None:
        raise ValueError("matrices: a linear reconstructor needs its interaction matrices")
    linear = _reconstructor(matrices(linear_matrix_kind(system))) if with_linear else None
    extra = {}
    if with_modulated:
        extra = dict(modulated=s.modulated, modulated_basis=s.modulated_basis,
                     modulated_linear=_reconstructor(matrices("modulated-zernike")))
    pupil = s.model.pupil
    sys = System(model=s.model, simulator=s.simulator, basis=s.basis, basis_fine=s.basis_fine, **extra,
                 gs=GerchbergSaxton(s.model, pupil_amplitude=gs_pupil_amplitude(system),
                                    backend=system.fft_backend if system.fft_backend == "cupy" else None),
                 linear=linear, pupil=pupil,
                 interior=_interior(system, pupil),
                 oversample=int(system.oversample), unwrap=system.unwrap, l0_over_d=float(system.l0_over_d))
    if has_reconstructor(system.mask.kind, "analytic"):
        sys.analytic = analytic_reconstructor(sys)
    return sys


def has_reconstructor(kind: str, name: str) -> bool:
    """Whether the ``kind`` mask has the reconstructor ``name`` (:data:`pipeline.reconstruct.registry.RECONSTRUCTORS`,
    plain or with a budget: ``gs_unwrap_25``)."""
    return RECONSTRUCTORS[parse(name)[0]].supports(kind)


def check_reconstructors(kind: str, names, key: str = "study.reconstructors") -> None:
    """Refuse, naming ``key``, a reconstructor the ``kind`` mask has not (``analytic`` with a pyramid, ...)."""
    check_names(names, kind, key, with_budget=None)


def analytic_reconstructor(sys: System) -> ZernikeAnalytic:
    """The ZWFS's analytic reconstructor on ``sys``'s model, with the clear pupil its detector would record.

    The clear pupil is the simulator's pupil binned to the detector (what a
    ZELDA user records with the dot moved out), so the formula's ``P`` weighs
    the edge pixels as the measurement does.
    """
    clear = bin_image(sys.simulator.pupil**2, sys.oversample)
    return ZernikeAnalytic(sys.model, clear_pupil=clear)


def linear_matrix_kind(system) -> str:
    """The interaction matrix of the linear reconstructor: on the simulator, or on the model."""
    return "npwfs-zernike-on-model" if system.linear_im_on == "model" else "npwfs-zernike"


def gs_pupil_amplitude(system) -> np.ndarray | None:
    """GS's pupil amplitude for ``system.pupil_edge`` (None: the model's binary pupil).

    ``grey``: the area fraction of each model pixel inside the disk, integrated
    on the simulator's ``oversample`` x finer grid, i.e. the binned fine
    pupil. It is the pixel average of the pupil field the simulator
    propagates, so the model's edge pixels carry the field the measurement saw.
    """
    if system.get("pupil_edge", "binary") == "binary":
        return None
    p, o = int(system.pupil_px), int(system.oversample)
    if not pupil_key(system):
        return circular_pupil(p, obstruction=system.obstruction, oversample=o)
    return bin_image(system_pupil(system, p * o), o) / o**2


def _validate_pupil(system) -> None:
    """Refuse an impossible ``system.pupil``, naming ``system.pupil.<key>``."""
    pu = system.get("pupil")
    if pu is None:
        return
    checks = [
        ("segments_across", pu.segments_across >= 0, "must be >= 0 (0: monolithic)"),
        ("gap", 0 <= pu.gap < 0.1, "must be in [0, 0.1) (pupil diameters)"),
        ("missing_segments", pu.missing_segments >= 0, "must be >= 0"),
        ("missing_segments", not pu.missing_segments or pu.segments_across >= 2,
         "needs a segmented pupil (system.pupil.segments_across >= 2)"),
        ("missing_seed", pu.missing_seed >= 0, "must be >= 0"),
        ("vanes", pu.vanes >= 0, "must be >= 0"),
        ("vane_width", 0 <= pu.vane_width < 0.2, "must be in [0, 0.2) (pupil diameters)"),
        ("gradient", 0 <= pu.gradient < 1, "must be in [0, 1)"),
        ("file", not pu.get("file") or not (system.obstruction or any(pu.get(k) for k in PUPIL_STRUCTURE[:-1])),
         "an image replaces the other pupil keys: set system.obstruction=0 and no segments, vanes or gradient"),
    ]
    for key, ok, why in checks:
        if not ok:
            raise ValueError(f"system.pupil.{key}: {why}, got {pu[key]!r}")
    if pu.missing_segments:
        try:
            draw_missing_segments(PupilSpec(segments_across=int(pu.segments_across),
                                            missing_segments=int(pu.missing_segments)),
                                  float(system.pupil_px), np.random.default_rng(0))
        except ValueError as exc:
            raise ValueError(f"system.{exc}") from None
    if pu.get("file"):
        _pupil_image(pu.file)


def structured_pupil(system) -> bool:
    """Whether ``system.pupil`` gives the pupil more than ``system.obstruction``'s disk."""
    pu = system.get("pupil")
    return pu is not None and any(pu.get(k) for k in PUPIL_STRUCTURE)


#: The ``system.pupil`` keys that give the disk structure (the rest qualify them).
PUPIL_STRUCTURE = ("segments_across", "vanes", "gradient", "file")


def pupil_key(system) -> dict:
    """What of ``system.pupil`` determines the pupil, for cache keys: ``{}`` for the plain disk (its keys as they
    always were), else the keys (the image's content digest in place of its path)."""
    if not structured_pupil(system):
        return {}
    key = plain_config(system.pupil)
    if key.get("file"):
        key["file"] = hashlib.sha256(_pupil_file_bytes(key["file"])).hexdigest()[:16]
    return {"pupil": key}


def system_pupil(system, n_px: int) -> np.ndarray:
    """The system's pupil ``n_px`` across: the model's ``pupil_px``, the simulator's ``pupil_px x oversample`` or
    a grid between whose size divides the simulator's.

    The disk is sampled at pixel centres on every grid (as it always was). A structured pupil (or an image) is
    drawn :data:`PUPIL_SUPERSAMPLE` times finer than the simulator's grid: the simulator's pixels transmit the
    mean amplitude over their area (a gap a fifth of a pixel wide dims its pixels, it does not blacken a random
    few); a coarser grid's pixel is lit where at least half its area is, with the mean amplitude of its lit part.

    Returns
    -------
    ndarray, shape (n_px, n_px), float64: the amplitude transmission in [0, 1].
    """
    if not structured_pupil(system):
        return circular_pupil(n_px, obstruction=system.obstruction)
    finest = int(system.pupil_px) * int(system.oversample)
    if finest % n_px:
        raise ValueError(f"n_px: {n_px} does not divide the simulator's pupil grid ({finest} px)")
    k = PUPIL_SUPERSAMPLE * finest // n_px
    drawn = _kept("pupil", {"n_px": finest * PUPIL_SUPERSAMPLE, **pupil_key(system), "obstruction":
                            system.obstruction}, lambda: _drawn_pupil(system, finest * PUPIL_SUPERSAMPLE))
    amplitude = bin_image(drawn, k) / k**2
    if n_px == finest:
        return amplitude
    lit = bin_image((drawn > 0).astype(np.float64), k) / k**2
    return np.where(lit >= 0.5, amplitude / np.maximum(lit, 1e-12), 0.0)


#: A structured pupil is drawn this many times finer than the simulator's grid, then area-averaged.
PUPIL_SUPERSAMPLE = 4


def _drawn_pupil(system, n_px: int) -> np.ndarray:
    """A structured pupil (or an image) at pixel centres, ``n_px`` across."""
    pu = system.pupil
    if pu.get("file"):
        return resample_pupil(_pupil_image(pu.file), n_px)
    spec = PupilSpec(segments_across=int(pu.segments_across), gap_px=float(pu.gap) * n_px,
                     missing_segments=int(pu.missing_segments), vanes=int(pu.vanes),
                     vane_width_px=float(pu.vane_width) * n_px, vane_angle_deg=float(pu.vane_angle_deg),
                     obstruction=float(system.obstruction), gradient=float(pu.gradient),
                     gradient_angle_deg=float(pu.gradient_angle_deg), rim=0.0)
    missing = draw_missing_segments(spec, n_px, np.random.default_rng(int(pu.missing_seed)))
    return telescope_pupil(n_px, n_px, (0.0, 0.0), spec, missing)


def _interior(system, pupil: np.ndarray) -> np.ndarray:
    """The lit pupil pixels ``error_erosion_px`` or more inside its outline: the disk's edge and its obstruction
    (a structured pupil's gaps and vanes are not eroded: they would leave no interior on a small grid; an
    image's lit pixels are)."""
    n = int(system.error_erosion_px)
    if not structured_pupil(system) or system.pupil.get("file"):
        return erode(pupil, n).astype(float)
    return (erode(circular_pupil(pupil.shape[0], obstruction=system.obstruction), n) & (pupil > 0)).astype(float)


def _pupil_file_bytes(path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as exc:
        raise ValueError(f"system.pupil.file: {path}: {exc.strerror or exc}") from None


def _pupil_image(path) -> np.ndarray:
    """The first 2-D image of the FITS file ``path`` (refused in one line naming it)."""
    import io

    from astropy.io import fits

    try:
        with fits.open(io.BytesIO(_pupil_file_bytes(path))) as hdus:
            images = [h.data for h in hdus if h.data is not None and np.ndim(h.data) == 2]
    except OSError as exc:
        raise ValueError(f"system.pupil.file: {path}: not a FITS file ({exc})") from None
    if not images:
        raise ValueError(f"system.pupil.file: {path}: holds no 2-D image")
    try:
        resample_pupil(images[0], 8)
    except ValueError as exc:
        raise ValueError(f"system.pupil.file: {path}: {exc}") from None
    return np.asarray(images[0], dtype=np.float64)


def matrix_payload(system, kind: str) -> dict:
    """What determines interaction matrix ``kind`` (its disk-cache key)."""
    keys = ("pupil_px", "q", "oversample", "n_modes", "obstruction", "dtype", "fft_size")
    extra = pupil_key(system)   # {} for the plain disk: its matrices keep the key they always had
    if kind.startswith("modulated"):
        keys += ("modulation_radius", "modulated_oversample")
    # A derivative matrix does not depend on push_pull; a push-pull one keeps the key it always had.
    method = {"im_method": "derivative"} if im_method(system) == "derivative" else {"push_pull": system.push_pull}
    # Only the keys the mask reads: a pyramid's matrices keep their key whatever the Zernike dot's fields say.
    return {"kind": kind, "mask": mask_payload(plain_config(system.mask)), **{k: system[k] for k in keys}, **method,
            **extra}


def im_method(system) -> str:
    """``system.im_method`` (push_pull in a config written before the key existed)."""
    return system.get("im_method", "push_pull")


def matrices(reference, columns) -> dict:
    """An interaction matrix's arrays: the reference image, the matrix (float32) and its pseudo-inverse."""
    d = np.asarray(columns, dtype=np.float64)
    return {"reference": np.asarray(reference), "interaction_matrix": d.astype(np.float32),
            "command_matrix": tall_pinv(d, dtype=np.float32)}


def _reconstructor(arrays: dict) -> LinearReconstructor:
    return LinearReconstructor.from_matrices(arrays["reference"], arrays["interaction_matrix"],
                                             arrays.get("command_matrix"))


#: Interaction matrices are built in this many parallel chunks of modes.
MATRIX_CHUNKS = 8


def matrix_kinds(system, modulated: bool = False) -> list:
    """The interaction matrices built on a simulator (the model's own is cheap) a study needs."""
    kinds = [] if system.linear_im_on == "model" else ["npwfs-zernike"]
    return kinds + (["modulated-zernike"] if modulated else [])


def matrix_chunk(system, kind: str, i: int, n_chunks: int, modulated: bool = False) -> dict:
    """Chunk ``i`` of ``n_chunks`` of interaction matrix ``kind``: columns of a share of the modes by ``system.im_method``.

    Chunk 0 also carries the sensor's reference image (a flat wavefront).
    """
    s = build_sensors(system, modulated or kind.startswith("modulated"))
    sensor, modes = (s.model, s.basis.modes) if kind == "npwfs-zernike-on-model" else s.matrix_sensor(kind)
    return interaction_chunk(sensor, modes, modes.shape[0], i, n_chunks, system.push_pull, method=im_method(system))


def combine_matrix_chunks(parts: list) -> dict:
    """The chunks' columns side by side, as :func:`matrices`; each chunk is dropped from ``parts`` once copied."""
    reference = parts[0]["reference"]
    widths = [p["columns"].shape[1] for p in parts]
    columns = np.empty((parts[0]["columns"].shape[0], sum(widths)))
    start = 0
    for w in widths:
        columns[:, start:start + w] = parts.pop(0)["columns"]
        start += w
    return matrices(reference, columns)


def pupil_axis(n_px: int) -> np.ndarray:
    """Pixel-centre coordinates across the pupil, in pupil diameters."""
    return (np.arange(n_px) - (n_px - 1) / 2) / n_px


def camera_amplitude(sys: System, fine_phase: np.ndarray, sampling: float) -> tuple[np.ndarray, np.ndarray]:
    """f-GS input: sqrt of the PSF camera's image of fine-grid phases on the model's focal grid, and its support.

    The camera (``sampling`` times Nyquist) sees the fine pupil and covers the
    model's whole focal field.
    """
    m = sys.model
    half_fov = m.n_fft / (2 * m.q)                              # lambda/D, the model's focal half-width
    n_cam = int(2 * np.ceil(half_fov * 2 * sampling)) + 1
    psf = psf_camera(sys.simulator.pupil, fine_phase, sampling, n_cam)
    on_grid, support = psf_on_model_grid(psf, sampling, m.n_fft, m.q)
    return np.sqrt(on_grid), support
