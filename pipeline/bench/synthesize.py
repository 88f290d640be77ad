"""Synthetic bench recordings: a simulated Fourier-filtering WFS testbed with deliberate bench errors.

``python -m pipeline.bench.synthesize OUT [--seed N] [--sensor pyramid|pyramid3|zernike]
[--orientation normal|mirrored] [--simulator ours|hcipy] ...`` writes a valid recording:
``bench-recording/1`` for the 4-sided pyramid (as it always has), ``bench-recording/2`` for
the 3-sided pyramid and the Zernike WFS.

The 3-sided pyramid is the same bench with :class:`~pipeline.optics.mask.FacetedPyramid`'s
three faces (on HCIpy: its pyramid optics with that surface), pushed along 90, 210 and
330 degrees; ``mirrored`` is refused for it (a concave 3-sided pyramid is not modelled).
The Zernike WFS is simulated with the dot sampled finely by matrix Fourier transforms, ours
(:class:`~pipeline.optics.zernike_mft.ZernikeMFT`) or HCIpy's
``ZernikeWavefrontSensorOptics`` (its focal grid widened to hold an off-centre dot), the
dot's diameter and depth off their nominal values by up to ``dot_diameter_error`` and
``dot_phase_error`` (10 %) and its centre up to ``dot_offset`` (0.3 lambda/D) off the PSF;
its recording holds a clear-pupil frame (the dot out of the beam) for the calibration.

The bench is simulated either with this package's high-resolution model (the
pupil ``oversample`` times finer than the detector, propagated by FFT and
binned) or with HCIpy's own pyramid optics (matrix Fourier transforms, apex
between focal pixels, its own field stop and a detector that sees the pupil
rotated by 180 degrees), never with the reconstruction model. The errors a
replay must calibrate or fit away:

* a segmented pupil (hexagonal segments with gaps, like SEAL's IrisAO), with
  a diameter on the detector that differs from the nominal one and a centre
  off the pixel grid; on request (:class:`PupilSpec`) missing segments, spider
  vanes, a central obstruction, an illumination gradient and a bright rim;
* face slopes off by up to ``face_error`` (1.5 %) each, in either pyramid
  orientation (``mirrored``: the face a PSF pushed to ``+x+y`` hits images
  the pupil at ``-x-y``);
* the PSF ``psf_offset`` (~0.1 lambda/D) off the apex (a tip/tilt seen by the
  pyramid path only);
* a detector window smaller than the FFT grid, not centred on the optical axis;
* photon noise, Gaussian read noise and a dark (bias plus fixed pattern),
  recorded in ``dark.fits``.

Every ``phase`` set carries its truth, and the strongest one a PSF-camera
cube for f-GS. The ground truth of the geometry is returned and written to
``synthesis.yaml`` beside the manifest (not part of the format).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict, dataclass, field, fields
from typing import List, Optional

from pathlib import Path

import numpy as np
import yaml

from pipeline.atmosphere import von_karman_screen
from pipeline.basis.zernike import ZernikeBasis
from pipeline.bench.recording import FORMAT, FORMAT_2, write_recording
from pipeline.bench.sensors import BENCH_SENSORS
from pipeline.hcipy_import import hcipy as import_hcipy
from pipeline.noise import photon_noise
from pipeline.optics.focal_camera import psf_camera
from pipeline.optics.mask import pyramid_of_tilts
from pipeline.optics.pupil import PupilSpec, bin_image, draw_missing_segments, telescope_pupil
from pipeline.optics.pwfs import PyramidModel
from pipeline.optics.zernike_mft import ZernikeMFT

#: ``sensor`` of a synthetic bench.
SENSORS = tuple(BENCH_SENSORS)


@dataclass
class BenchSpec:
    """What the synthetic bench is (lengths in detector pixels unless said)."""

    pupil_px: int = 106                  # nominal pupil diameter, the manifest's diameter_px
    detector_px: int = 240               # square detector window
    q: float = 4.0                       # the simulator's focal sampling (FFT grid q * pupil_px)
    oversample: int = 4                  # simulator pixels per detector pixel (per axis)
    separation: float = 1.2              # pupil-image centre distance, pupil diameters
    orientation: str = "normal"          # normal | mirrored
    simulator: str = "ours"              # ours | hcipy
    sensor: str = "pyramid"              # pyramid | pyramid3 | zernike
    dot_diameter: float = 1.06           # zernike: nominal dot diameter, lambda/D (the manifest's)
    dot_phase: float = float(np.pi / 2)  # zernike: nominal phase delay, rad
    dot_diameter_error: float = 0.1      # zernike: true diameter off the nominal by up to this fraction
    dot_phase_error: float = 0.1         # zernike: true delay off the nominal by up to this fraction
    dot_offset: float = 0.3              # zernike: dot centre up to this far off the PSF, lambda/D
    diameter_error: float = -0.004       # true diameter = pupil_px * (1 + diameter_error)
    face_error: float = 0.015            # face slopes off by up to this fraction, each component
    psf_offset: float = 0.1              # lambda/D, PSF off the apex
    pupil: PupilSpec = field(default_factory=PupilSpec)   # segments, vanes, obstruction, ...
    photons: float = 1e9                 # photo-electrons per frame (the detector's total)
    read_noise: float = 2.0              # electrons rms
    bias: float = 100.0                  # dark level, ADU (1 ADU per electron)
    n_modes: int = 500                   # screens are projected on Noll 2 .. n_modes + 1
    z_noll: int = 19
    z_amplitudes: list = field(default_factory=lambda: np.round(np.linspace(-2, 2, 21), 6).tolist())
    d_over_r0: list = field(default_factory=lambda: [4.0, 8.0, 32.0])
    screen_rms: list = field(default_factory=list)   # also sets of D/r0 = 8 screens scaled to these rms, rad
    n_screens: int = 4
    focal_camera_set: float = 32.0       # D/r0 of the set that also has PSF-camera frames (0: none)
    focal_sampling: float = 2.3
    focal_screens: int = 2
    offset_lambda_over_d: float = 0.0    # calibration push, lambda/D (0: min(20, pupil_px / 5))
    wavelength: float = 635e-9

    def check(self):
        self.pupil.check()
        if self.orientation not in ("normal", "mirrored"):
            raise ValueError(f"orientation: must be 'normal' or 'mirrored', got {self.orientation!r}")
        if self.simulator not in ("ours", "hcipy"):
            raise ValueError(f"simulator: must be 'ours' or 'hcipy', got {self.simulator!r}")
        if self.sensor not in BENCH_SENSORS:
            raise ValueError(f"sensor: must be one of {list(BENCH_SENSORS)}, got {self.sensor!r}")
        kind = BENCH_SENSORS[self.sensor]
        kind.check_synthesis(self)
        span = kind.span(self)
        if self.detector_px < span:
            raise ValueError(f"detector_px: {self.detector_px} cannot hold the {self.sensor}'s pupil images "
                             f"({span:.0f} px)")
        if self.detector_px > self.q * self.pupil_px:
            raise ValueError("detector_px: the detector must be smaller than the FFT grid q * pupil_px")
        if not self.z_amplitudes or not np.all(np.isfinite(self.z_amplitudes)):
            raise ValueError(f"z_amplitudes: needs at least one finite amplitude, got {list(self.z_amplitudes)}")
        if not self.d_over_r0 or min(self.d_over_r0) <= 0:
            raise ValueError(f"d_over_r0: needs values > 0, got {list(self.d_over_r0)}")
        if self.screen_rms and min(self.screen_rms) <= 0:
            raise ValueError(f"screen_rms: needs values > 0 rad, got {list(self.screen_rms)}")
        for key in ("n_screens", "pupil_px", "oversample"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key}: must be >= 1, got {getattr(self, key)}")
        if self.focal_screens < 0:
            raise ValueError(f"focal_screens: must be >= 0, got {self.focal_screens}")
        if not self.focal_camera_set >= 0:
            raise ValueError(f"focal_camera_set: must be a D/r0 >= 0 (0: no PSF-camera set), got "
                             f"{self.focal_camera_set}")
        if not self.photons > 0:
            raise ValueError(f"photons: must be > 0, got {self.photons}")
        if self.n_modes > np.pi * self.pupil_px**2 / 8:
            raise ValueError(f"n_modes: {self.n_modes} modes are not sampled by a {self.pupil_px}-px pupil "
                             f"(at most {int(np.pi * self.pupil_px**2 / 8)})")


class _ZernikeBench:
    """A Zernike WFS bench: the pupil imaged once on the detector window ``oversample`` times finer,
    the dot finely sampled by a matrix Fourier transform (ours, :class:`ZernikeMFT`, or HCIpy's
    ``ZernikeWavefrontSensorOptics`` with its focal grid widened to hold the dot off the PSF)."""

    def __init__(self, spec, diameter, centre_det, dot, shape, missing=()):
        o, p = spec.oversample, spec.pupil_px
        rows, cols = shape
        self.o, self.shape = o, (rows * o, cols * o)
        self.p_win = p + 6
        pf = o * self.p_win
        # The pupil box (pf fine px) placed on the fine window at an integer position; the pupil's
        # sub-pixel centre inside it.
        c_fine = (np.asarray(centre_det, float) + 0.5) * o - 0.5
        self.box0 = np.round(c_fine - (pf - 1) / 2).astype(int)
        self.delta_fine = c_fine - self.box0 - (pf - 1) / 2          # (x, y), fine px
        self.pupil_box = telescope_pupil(pf, o * diameter, tuple(self.delta_fine), spec.pupil, missing, o)
        self.pupil = np.zeros(self.shape)
        x0, y0 = self.box0
        self.pupil[y0:y0 + pf, x0:x0 + pf] = self.pupil_box
        theta, d_dot, offset = dot
        if spec.simulator == "ours":
            self.optics = ZernikeMFT(self.shape[0], o * diameter, theta, d_dot, offset, centre=tuple(c_fine))
            self._hcipy = None
        else:
            h = import_hcipy()
            n = self.shape[0]
            # The focal origin is the optical axis wherever the pupil sits on the grid: no shift needed.
            grid = h.make_pupil_grid(n, n / (o * diameter))
            optics = h.ZernikeWavefrontSensorOptics(grid, phase_step=theta, phase_dot_diameter=d_dot, num_pix=128,
                                                    pupil_diameter=1.0, reference_wavelength=1.0)
            extent = d_dot + 2 * np.hypot(*offset) + 0.2
            focal = h.make_uniform_grid([int(np.ceil(128 * extent / d_dot))] * 2, extent)
            optics.phase_dot = h.PhaseApodizer(h.make_circular_aperture(d_dot, center=list(offset))(focal) * theta)
            optics.prop = h.FraunhoferPropagator(grid, focal)
            self.optics, self._hcipy, self._grid = optics, h, grid

    def box_to_window(self, phase_box):
        out = np.zeros(phase_box.shape[:-2] + self.shape)
        x0, y0 = self.box0
        pf = phase_box.shape[-1]
        out[..., y0:y0 + pf, x0:x0 + pf] = phase_box
        return out

    def images(self, phase_box):
        phase = self.box_to_window(np.asarray(phase_box, float))
        flat = phase.reshape((-1,) + self.shape)
        out = []
        for ph in flat:
            e = self.pupil * np.exp(1j * ph)
            if self._hcipy is None:
                im = self.optics.image(e)
            else:
                h = self._hcipy
                wf = h.Wavefront(h.Field(e.ravel(), self._grid), 1.0)
                im = np.abs(np.asarray(self.optics.forward(wf).electric_field)).reshape(self.shape) ** 2
            out.append(bin_image(im, self.o))
        return np.array(out).reshape(phase.shape[:-2] + out[0].shape)

    def clear(self):
        """The pupil imaged with the dot out of the beam (binned)."""
        return bin_image(self.pupil**2, self.o)


class _OurBench:
    """This package's FFT pyramid, ``o`` times finer than the detector, binned."""

    def __init__(self, spec, diameter, delta, tilts_px, missing=()):
        o, p = spec.oversample, spec.pupil_px
        self.o = o
        self.n = int(round(spec.q * p))
        self.p_win = p + 6
        pf, nf = o * self.p_win, o * self.n
        self.pupil = telescope_pupil(pf, o * diameter, (o * delta[0], o * delta[1]), spec.pupil, missing, o)
        self.model = PyramidModel(self.pupil, pyramid_of_tilts(np.asarray(tilts_px) * o / pf), n_fft=nf)
        # The undeviated pupil centre on the binned plane, in detector pixels.
        fine_centre = (nf - pf) // 2 + (pf - 1) / 2 + o * np.asarray(delta)
        self.axis = (fine_centre + 0.5) / o - 0.5

    def images(self, phase_fine):
        return bin_image(self.model.image(phase_fine.astype(np.float32)), self.o).astype(np.float64)


class _HcipyBench:
    """HCIpy's PyramidWavefrontSensorOptics (MFT, its own focal grid and field stop) with our
    face tilts as its pyramid surface, imaged on the detector window ``oversample`` times finer."""

    def __init__(self, spec, diameter, delta, tilts_px, window_axis, shape, missing=()):
        hcipy = import_hcipy()

        o, p = spec.oversample, spec.pupil_px
        self.o = o
        self.p_win = p + 6
        pf = o * self.p_win
        d = diameter
        self.pupil = telescope_pupil(pf, o * d, (o * delta[0], o * delta[1]), spec.pupil, missing, o)
        self.in_grid = hcipy.make_pupil_grid(pf, pf / (o * d))
        ax, ay = window_axis
        rows, cols = shape
        step = 1 / (o * d)
        xs = (np.arange(cols * o) + 0.5) / o - 0.5 - ax     # detector-oriented sub-pixel centres
        ys = (np.arange(rows * o) + 0.5) / o - 0.5 - ay
        # HCIpy coordinates u = -x: increasing u is decreasing detector x (flipped back in images()).
        zero = np.array([-xs[-1] / d, -ys[-1] / d])
        out_grid = hcipy.CartesianGrid(hcipy.RegularCoords([step, step], [cols * o, rows * o], zero))
        self.optics = hcipy.PyramidWavefrontSensorOptics(self.in_grid, out_grid, separation=spec.separation,
                                                         pupil_diameter=1.0, wavelength_0=1.0, q=spec.q)
        # HCIpy's second Fourier transform is a forward one: its output plane shows the pupil
        # at minus the input coordinates. Reading that plane at u = -x gives the pupil upright,
        # and then HCIpy's face q moves the image by our tilt of face q (checked by locating
        # the four pushed pupil images and a notch cut on one side of the pupil).
        t_h = np.asarray(tilts_px) / d
        fg = self.optics.focal_grid
        delta_phase = pyramid_of_tilts(t_h).phase(np.asarray(fg.x), np.asarray(fg.y))
        # SurfaceApodizer phase = 2 pi (n - 1) surface / lambda, n = 1.5, lambda = 1.
        surface = hcipy.Field(delta_phase / (2 * np.pi * 0.5), fg)
        self.optics.pyramid = hcipy.SurfaceApodizer(surface, lambda wl: 1.5)
        self.shape = (rows * o, cols * o)
        self.hcipy = hcipy

    def images(self, phase_fine):
        h = self.hcipy
        out = []
        for ph in np.atleast_3d(phase_fine).reshape((-1,) + phase_fine.shape[-2:]):
            field_in = (self.pupil * np.exp(1j * ph)).ravel()
            wf = h.Wavefront(h.Field(field_in, self.in_grid), 1.0)
            im = np.asarray(self.optics.forward(wf).power).reshape(self.shape)[::-1, ::-1]
            out.append(bin_image(im, self.o))
        return np.array(out).reshape(phase_fine.shape[:-2] + out[0].shape)


def _phases_fine(coeffs, spec, diameter, delta, p_win):
    """Zernike coefficient vectors synthesised on the simulator's fine pupil grid (chunks of modes)."""
    o = spec.oversample
    coeffs = np.atleast_2d(coeffs)
    out = np.zeros((coeffs.shape[0], o * p_win, o * p_win))
    chunk = 50
    for k in range(0, coeffs.shape[1], chunk):
        n = min(chunk, coeffs.shape[1] - k)
        b = ZernikeBasis(n, o * p_win, first_noll=2 + k, diameter_px=o * diameter,
                         center_px=(o * delta[0], o * delta[1]), dtype=np.float32)
        out += b.synthesize(coeffs[:, k:k + n].astype(np.float32))
    return out


class SynthesisMismatch(ValueError):
    """A recording folder that was synthesised with other settings than asked for."""


def synthesized(path, spec: BenchSpec, seed: int = 0) -> Path:
    """The recording ``spec`` and ``seed`` make, at ``path``: synthesised there once, reused after.

    Raises :class:`SynthesisMismatch` when ``path`` holds one made with other
    settings (its ``synthesis.yaml`` says), and ``ValueError`` naming the
    field on an impossible ``spec``, before anything is written.
    """
    path = Path(path)
    want = {"spec": yaml.safe_load(yaml.safe_dump(asdict(spec))), "seed": int(seed)}
    if path.exists():
        try:
            made = yaml.safe_load((path / "synthesis.yaml").read_text())
        except (OSError, yaml.YAMLError):
            made = None
        if not made or made.get("spec") != want["spec"] or made.get("seed") != want["seed"]:
            raise SynthesisMismatch(f"{path} was synthesised with other settings; delete it or use another results_dir")
        return path
    spec.check()
    path.parent.mkdir(parents=True, exist_ok=True)
    synthesize(path, spec, int(seed))
    return path


@dataclass
class SyntheticConfig:
    """The keys of a synthetic recording a study sets (``study.synthetic``; sizes from ``system``): the rest of a
    :class:`BenchSpec` (:func:`spec_from`)."""

    simulator: str = "ours"            # ours | hcipy
    orientation: str = "normal"        # normal | mirrored
    sensor: Optional[str] = None       # pyramid | pyramid3 | zernike; none: system.mask.kind's
    # square detector window, px; none: 240/106 of the pupil (300/106 for pyramid3), at least its pupil images' span
    detector_px: Optional[int] = None
    n_screens: int = 3                 # screens per D/r0 set (the PSF-camera set: focal_screens)
    focal_screens: int = 2             # screens of the set with PSF-camera frames
    # D/r0 of each turbulence set, r0 at system.wavelength
    d_over_r0: List[float] = field(default_factory=lambda: [4.0, 8.0, 32.0])
    screen_rms: List[float] = field(default_factory=list)   # also sets of D/r0 = 8 screens at these rms, rad
    focal_camera_set: float = 32.0     # D/r0 of the set that also has PSF-camera frames (0: none)
    # Z19 coefficients of the linearity set, rad rms
    z_amplitudes: List[float] = field(default_factory=lambda: np.round(np.linspace(-2, 2, 21), 6).tolist())
    pupil: PupilSpec = field(default_factory=PupilSpec)   # segments, missing segments, vanes, obstruction, ...
    photons: float = 1e9               # photo-electrons per frame (the detector's total)


def spec_from(system, synthetic) -> BenchSpec:
    """The :class:`BenchSpec` of a ``system`` config (the pupil's sampling, the mask's separation, dot diameter
    and delay, the modes) and a :class:`SyntheticConfig` (``study.synthetic``), both read by attribute."""
    s, sy = system, synthetic
    sensor = getattr(sy, "sensor", None) or s.mask.kind
    mask = {"separation": float(s.mask.separation), "dot_diameter": float(s.mask.dot_diameter),
            "dot_phase": float(s.mask.theta)}
    pupil = PupilSpec(**{f.name: getattr(sy.pupil, f.name) for f in fields(PupilSpec)})
    spec = BenchSpec(pupil_px=int(s.pupil_px), q=float(s.q), oversample=int(s.oversample), n_modes=int(s.n_modes),
                     wavelength=float(s.wavelength), sensor=sensor, **mask, simulator=sy.simulator,
                     orientation=sy.orientation, detector_px=int(getattr(sy, "detector_px", None) or 0),
                     n_screens=int(sy.n_screens), focal_screens=int(sy.focal_screens),
                     d_over_r0=[float(v) for v in sy.d_over_r0], focal_camera_set=float(sy.focal_camera_set),
                     screen_rms=[float(v) for v in getattr(sy, "screen_rms", None) or []],
                     pupil=pupil, photons=float(sy.photons), z_amplitudes=[float(v) for v in sy.z_amplitudes])
    kind = BENCH_SENSORS.get(sensor)
    if not spec.detector_px and kind is not None:   # an unknown kind: refused by BenchSpec.check
        spec.detector_px = default_detector_px(spec, kind)
    return spec


def default_detector_px(spec: BenchSpec, kind) -> int:
    """The synthesiser's detector window for ``spec``, px: the kind's (``detector_over_pupil`` pupil diameters),
    or the smallest even window holding its pupil images where that is larger (a small pupil: the images' margins
    do not shrink with it)."""
    return max(int(round(spec.pupil_px * kind.detector_over_pupil)), 2 * int(np.ceil(kind.span(spec) / 2)))


def _true_geometry(spec, kind, r_geom, r_pupil) -> tuple:
    """The synthesised bench's errors, drawn in a fixed order: (diameter [px], the pupil centre off the pixel
    grid [px], the faces' tilts [px], the PSF's offset [lambda/D], the window's shift [px], the dot or None, the
    missing segments)."""
    diameter = spec.pupil_px * (1 + spec.diameter_error)
    delta = r_geom.uniform(-0.4, 0.4, 2)
    errors = 1 + r_geom.uniform(-1, 1, (kind.n_faces, 2)) * spec.face_error
    tilts = kind.synthetic_tilts(spec, diameter, errors)
    if spec.orientation == "mirrored":
        tilts = -tilts
    angle = r_geom.uniform(0, 2 * np.pi)
    psf_off = spec.psf_offset * np.array([np.cos(angle), np.sin(angle)])
    shift = r_geom.integers(-2, 3, 2)
    dot = kind.synthetic_dot(spec, r_geom)
    if dot is not None:   # its offset from the PSF is the ZWFS's tip/tilt error (no separate psf_offset)
        psf_off = np.zeros(2)
    missing = draw_missing_segments(spec.pupil, diameter, r_pupil)
    return diameter, delta, tilts, psf_off, shift, dot, missing


def _optics(spec, diameter, delta, tilts, shift, dot, missing) -> tuple:
    """(the bench's optics, the undeviated pupil's centre on the detector, the detector window's origin in the
    simulation or None, the pupil's centre off the pixel grid [detector px])."""
    det, o = spec.detector_px, spec.oversample
    if dot is not None:                                               # a focal dot: one pupil image
        axis = (det - 1) / 2 + shift + delta
        bench = _ZernikeBench(spec, diameter, axis, dot, (det, det), missing)
        return bench, axis, None, bench.delta_fine / o                # the pupil's centre in its box
    if spec.simulator == "ours":
        bench = _OurBench(spec, diameter, delta, tilts, missing)
        origin = np.round(bench.axis - (det - 1) / 2).astype(int) + shift
        return bench, bench.axis - origin, origin, delta
    optical_axis = (det - 1) / 2 - shift
    bench = _HcipyBench(spec, diameter, delta, tilts, optical_axis, (det, det), missing)
    return bench, optical_axis + delta, None, delta


def _manifest(spec, kind, seed: int, offset: float, sets: list, focal: dict) -> dict:
    """The recording's manifest (``recording.yaml``)."""
    manifest = {
        "format": FORMAT if kind.format_version == 1 else FORMAT_2,
        "name": kind.recording_name(spec, seed),
        "wavelength": spec.wavelength,
        "detector": {"shape": [spec.detector_px, spec.detector_px], "dark": "dark.fits"},
        "pupil": {"diameter_px": spec.pupil_px},
        "calibration": kind.calibration_manifest(offset),
        "sets": sets,
    }
    if kind.format_version > 1:
        manifest = {"format": manifest.pop("format"), "sensor": kind.sensor_manifest(spec), **manifest}
    if focal:
        manifest["focal_camera"] = {"sampling": spec.focal_sampling, "frames": focal}
    return manifest


def synthesize(out, spec: BenchSpec | None = None, seed: int = 0) -> dict:
    """Write a synthetic recording to the directory ``out``; returns the bench's ground truth.

    Returns
    -------
    dict
        ``diameter_px`` (true, detector px), ``pupil_centres`` (per face in
        :data:`QUADRANT_LABELS` order, the pupil image centre (x, y) on the
        detector), ``tilts_px`` (per face, the image displacement from the
        undeviated pupil), ``axis`` (the undeviated pupil centre on the
        detector), ``psf_offset`` (lambda/D), and the spec.
    """
    spec = spec or BenchSpec()
    spec.check()
    if Path(out).exists():
        raise FileExistsError(f"{out}: already exists")
    ss = np.random.SeedSequence([int(seed), 0xBE4C])
    r_geom, r_screen, r_noise, r_pupil = (np.random.default_rng(s) for s in ss.spawn(4))
    p, o, det = spec.pupil_px, spec.oversample, spec.detector_px
    kind = BENCH_SENSORS[spec.sensor]
    diameter, delta, tilts, psf_off, shift, dot, missing = _true_geometry(spec, kind, r_geom, r_pupil)
    n_grid = int(round(spec.q * p))
    bench, axis, origin, delta = _optics(spec, diameter, delta, tilts, shift, dot, missing)
    p_win = bench.p_win
    centre = (p_win * o - 1) / 2
    c = np.arange(p_win * o) - centre
    fx, fy = np.meshgrid(c - o * delta[0], c - o * delta[1])        # fine px from the pupil centre
    tip_tilt = 2 * np.pi * (psf_off[0] * fx + psf_off[1] * fy) / (o * diameter)

    def detect(phase_fine):
        im = bench.images(phase_fine + tip_tilt)
        if origin is not None:
            im = im[..., origin[1]:origin[1] + det, origin[0]:origin[0] + det]
        return im

    dark = spec.bias + r_noise.normal(0, 3.0, (det, det))

    def record(images):
        images = np.atleast_3d(images).reshape((-1, det, det))
        frames = photon_noise(np.clip(images, 0, None), spec.photons, r_noise, spec.read_noise)
        return frames + dark

    arrays, sets = {}, []
    offset = spec.offset_lambda_over_d or min(20.0, p / 5)
    if dot is not None:
        arrays["clear_pupil.fits"] = record(bench.clear())[0]
    else:
        # Calibration: the PSF pushed offset lambda/D off the tip, towards each face.
        pushes = kind.calibration_pushes(offset)
        pupil_frames = np.stack([detect(2 * np.pi * (px * fx + py * fy) / (o * diameter)) for px, py in pushes])
        arrays["pupil_calibration.fits"] = record(pupil_frames)
    arrays["reference.fits"] = record(detect(np.zeros_like(fx)))[0]
    arrays["dark.fits"] = dark

    basis = ZernikeBasis(spec.n_modes, p)
    amps = np.asarray(spec.z_amplitudes, float)
    zc = np.zeros((len(amps), spec.n_modes))
    zc[:, spec.z_noll - 2] = amps
    arrays["z19.fits"] = record(detect(_phases_fine(zc, spec, diameter, delta, p_win)))
    sets.append({"name": f"z{spec.z_noll}", "kind": "zernike", "frames": "z19.fits", "noll": spec.z_noll,
                 "amplitudes": amps.tolist()})
    focal = {}
    disk = basis.weights > 0
    for d_r0, rms in [(d, None) for d in spec.d_over_r0] + [(8.0, r) for r in spec.screen_rms]:
        n = spec.focal_screens if (d_r0 == spec.focal_camera_set and rms is None) else spec.n_screens
        coeffs = basis.project(np.stack([von_karman_screen(p, d_r0, seed=int(r_screen.integers(1 << 31)))
                                         for _ in range(n)]))
        if rms is not None:   # each screen scaled to that rms over the pupil (piston is not in the basis)
            coeffs *= rms / np.sqrt((basis.synthesize(coeffs) ** 2)[:, disk].mean(axis=1))[:, None]
        fine = _phases_fine(coeffs, spec, diameter, delta, p_win)
        name = (f"turbulence_dr0_{d_r0:g}" if rms is None else f"turbulence_rms_{rms:g}").replace(".", "p")
        arrays[f"{name}.fits"] = record(detect(fine))
        arrays[f"{name}_truth.fits"] = basis.synthesize(coeffs)
        sets.append({"name": name, "kind": "phase", "frames": f"{name}.fits", "truth": f"{name}_truth.fits"})
        if d_r0 == spec.focal_camera_set and rms is None:
            # The PSF camera sees the beam on the optical axis (the pyramid path alone is tilted).
            half_fov = n_grid / (2 * spec.q)
            n_cam = int(2 * np.ceil(half_fov * 2 * spec.focal_sampling)) + 1
            # psf_camera's lambda/D is that of the whole array: rescale to the pupil's.
            pupil_box = bench.pupil_box if dot is not None else bench.pupil
            psf = psf_camera(pupil_box, fine, spec.focal_sampling * o * diameter / (o * p_win), n_cam)
            arrays[f"{name}_psf.fits"] = photon_noise(psf, spec.photons, r_noise, 1.0) + 10.0
            focal[name] = f"{name}_psf.fits"
    manifest = _manifest(spec, kind, seed, offset, sets, focal)
    truth = {"diameter_px": float(diameter), "axis": [float(v) for v in axis],
             "tilts_px": tilts.tolist(), "pupil_centres": (axis + tilts).tolist(),
             "psf_offset": psf_off.tolist(), "missing_segments": [[int(i), int(j)] for i, j in missing],
             "spec": asdict(spec), "seed": int(seed)}
    if dot is not None:
        truth.update(dot_phase=dot[0], dot_diameter=dot[1], dot_offset=list(dot[2]))
    folder = write_recording(out, manifest, arrays)
    (folder / "synthesis.yaml").write_text(yaml.safe_dump(truth, sort_keys=False))
    return truth


def main(argv=None) -> int:
    """Command line: ``python -m pipeline.bench.synthesize OUT [options]``."""
    ap = argparse.ArgumentParser(prog="python -m pipeline.bench.synthesize", description=__doc__.splitlines()[0])
    ap.add_argument("out", help="recording directory to create (must not exist)")
    ap.add_argument("--seed", type=int, default=0)
    pupil_keys = set(asdict(PupilSpec()))
    flat = {k: v for k, v in asdict(BenchSpec()).items() if k != "pupil"} | asdict(PupilSpec())
    for name, value in flat.items():
        flag = "--" + name.replace("_", "-")
        if name in ("orientation", "simulator", "sensor"):
            choices = {"orientation": ("normal", "mirrored"), "simulator": ("ours", "hcipy"), "sensor": SENSORS}[name]
            ap.add_argument(flag, choices=choices, default=value)
        elif isinstance(value, list):
            ap.add_argument(flag, type=float, nargs="+", default=value)
        else:
            ap.add_argument(flag, type=type(value), default=value)
    args = vars(ap.parse_args(argv))
    out, seed = args.pop("out"), args.pop("seed")
    pupil = PupilSpec(**{k: args.pop(k) for k in pupil_keys})
    try:
        truth = synthesize(out, BenchSpec(pupil=pupil, **args), seed)
    except (ValueError, FileExistsError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    print(f"wrote {out} ({args['sensor']}, true diameter {truth['diameter_px']:.2f} px, PSF offset "
          f"{np.hypot(*truth['psf_offset']):.3f} lambda/D, {args['orientation']}, simulator {args['simulator']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
