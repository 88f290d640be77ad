"""Bench calibration (the paper's section 4.1): the nPWFS model from a recording alone.

From the four tip/tilt pupil frames: each pupil image's outer edge is located
to sub-pixel precision (:mod:`pipeline.bench.pupil_location`: whatever vanes,
an obstruction or missing segments cut it into) and checked against the
manifest's diameter and a square pyramid layout; the diameter is the fitted
circle's, corrected for the inward shift of a pupil image's edge seen through
a single face (measured on the same propagation, see :func:`edge_bias`), so it
is not an integer in general; the images are recentred by spline
interpolation and averaged, and the pupil's structure (segment gaps, vanes,
obstruction, missing segments) is the amplitude whose images through the model
reproduce that mean (:func:`measured_structure`: the blur of each face's light
loss divided out), thresholded at half transmission, inside a disk of the
calibrated diameter with a grey, area-sampled edge. The face tilts are the image positions, each
assigned to the face the recording's ``pupil_quadrants`` names (so either
pyramid orientation gives the right sign). The detector frame is placed on the
model's FFT grid where those positions say it sits, and counts are turned
into the model's intensity units with one gain taken from the ``reference``.

Coordinates: x = columns, y = rows, in detector pixels; the model grid has
one pixel per detector pixel. The common displacement of the four images is
the same thing as a pupil shift (both translate the whole detector image),
so it is absorbed in the tilts, and the model pupil sits at the grid centre.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from pipeline.bench.pupil_location import check_layout, check_triangle_layout, locate_pupil
from pipeline.optics.mask import QUADRANT_SIGNS, QUADRANTS, pyramid_of_tilts
from pipeline.optics.pwfs import PyramidModel

#: The models a replay may keep, by their code in ``model_kept`` (:mod:`pipeline.bench.procedure` chooses).
MODELS = ("nominal", "calibrated", "fitted")


def kept_of(residual: dict) -> str:
    """Of ``{model: reference residual}``, the model a replay keeps: the lowest residual, a tie keeping the more
    measured one (later in :data:`MODELS`)."""
    return min(residual, key=lambda k: (residual[k], -MODELS.index(k)))

#: Default relative tolerance of the located pupil diameter against the manifest's ``pupil.diameter_px``.
DIAMETER_TOLERANCE = 0.10
#: Updates of :func:`measured_structure`.
STRUCTURE_ITERATIONS = 5
#: Deblurred amplitude under which a pupil pixel is opaque in the model.
STRUCTURE_LEVEL = 0.5

@dataclass(frozen=True)
class BenchGeometry:
    """The parameters of the bench model (what calibration measures and the fit refines).

    Attributes
    ----------
    tilts_px : ndarray, shape (4, 2) or (3, 2)
        Per face (:data:`pipeline.optics.mask.QUADRANTS` order for a pyramid, the
        recording's ``pupil_directions`` order for a 3-sided one), the (x, y)
        displacement of its pupil image from the model pupil's centre on the
        grid, pixels.
    apex_offset : (float, float)
        PSF position relative to the apex (x, y), lambda/D of the calibrated
        pupil (a tip/tilt of the incoming wavefront).
    scale : float
        Magnification of the calibrated pupil about its centre.
    gap_depth : float
        How much of the measured darkening inside the pupil (segment gaps,
        spiders) the model keeps: 1 as measured, 0 a clear pupil.
    """

    tilts_px: np.ndarray
    apex_offset: tuple = (0.0, 0.0)
    scale: float = 1.0
    gap_depth: float = 1.0

    def vector(self) -> np.ndarray:
        return np.concatenate([np.ravel(self.tilts_px), self.apex_offset, [np.log(self.scale)]])

    @classmethod
    def from_vector(cls, v, gap_depth: float = 1.0) -> "BenchGeometry":
        """From :meth:`vector`'s 2k + 3 numbers (2k tilts, apex offset, log scale); ``gap_depth`` apart."""
        v = np.asarray(v, float)
        t = v.size - 3
        return cls(tilts_px=v[:t].reshape(t // 2, 2), apex_offset=(float(v[t]), float(v[t + 1])),
                   scale=float(np.exp(v[t + 2])), gap_depth=float(gap_depth))


def face_pushes(recording) -> tuple:
    """The calibration pushes in face order: frames labelled by quadrant (a 4-sided pyramid's) in
    :data:`QUADRANTS` order, frames labelled by direction (degrees: a 3-sided one's) in the recording's."""
    return QUADRANTS if recording.pupil_quadrants else tuple(recording.pupil_directions)


def recording_pushes(recording) -> tuple:
    """The calibration pushes in the recording's frame order (quadrant labels or directions, degrees)."""
    return tuple(recording.pupil_quadrants) or tuple(recording.pupil_directions)


@dataclass
class Calibration:
    """A recording's calibrated nPWFS model.

    Attributes
    ----------
    n_fft : int
        The model's FFT grid (detector pixels).
    structure : ndarray, shape (n_pupil, n_pupil)
        Measured transmission inside the pupil (segment gaps, spiders,
        illumination), amplitude, ~1 in the clear and 1 near the edge, centred
        on ``(n_pupil - 1) / 2``. The model pupil is the fitted circle (a grey
        edge) times this (see :meth:`pupil_amplitude`).
    diameter : float
        Calibrated pupil diameter, pixels (before the fit's ``scale``).
    centres : ndarray, shape (4, 2)
        Measured pupil image centres (x, y) per face, detector pixels.
    levels : ndarray, shape (4,)
        Per-face interior level of the pupil frames, relative to their mean.
    origin : (int, int)
        Model-grid position (x, y) of detector pixel (0, 0).
    detector_shape : (int, int)
    geometry : BenchGeometry
        The model's geometry (calibrated; replaced by the fitted one).
    reference : ndarray
        The dark-subtracted reference frame.
    dark : ndarray or None
    dtype, fft_backend
        Precision and FFT library (a name or a plan per length) of the models it builds.
    pupil_offset : (float, float)
        The pupil's centre (x, y) from its array's centre ``(n_pupil - 1) / 2``, pixels: 0 for a
        pyramid (its pupil images' common displacement is in the tilts), the located sub-pixel
        position for a Zernike WFS's single image.
    """

    n_fft: int
    structure: np.ndarray
    diameter: float
    centres: np.ndarray
    levels: np.ndarray
    origin: tuple
    detector_shape: tuple
    geometry: BenchGeometry
    reference: np.ndarray
    dark: np.ndarray | None = None
    dtype: object = np.complex64
    fft_backend: object = "auto"
    pupil_offset: tuple = (0.0, 0.0)

    @property
    def n_pupil(self) -> int:
        return self.structure.shape[0]

    @property
    def pupil(self) -> np.ndarray:
        """The model's pupil amplitude for the current geometry."""
        return self.pupil_amplitude()

    @property
    def fitted_diameter(self) -> float:
        return self.diameter * self.geometry.scale

    # -- frames <-> model grid ---------------------------------------------------
    def _window(self):
        """(model-grid slices, detector slices) of the part of the frame the grid covers."""
        (ox, oy), (rows, cols), n = self.origin, self.detector_shape, self.n_fft
        gy = slice(max(oy, 0), min(oy + rows, n))
        gx = slice(max(ox, 0), min(ox + cols, n))
        return (gy, gx), (slice(gy.start - oy, gy.stop - oy), slice(gx.start - ox, gx.stop - ox))

    @property
    def support(self) -> np.ndarray:
        """Model-grid pixels the detector measures, shape (n_fft, n_fft)."""
        s = np.zeros((self.n_fft, self.n_fft), bool)
        s[self._window()[0]] = True
        return s

    def subtract_dark(self, frames: np.ndarray) -> np.ndarray:
        return np.asarray(frames, float) - (0 if self.dark is None else self.dark)

    def to_grid(self, frames: np.ndarray, gain: float) -> np.ndarray:
        """Dark-subtracted frames (..., rows, cols) on the model grid (..., n, n), times ``gain``."""
        frames = np.asarray(frames, float)
        out = np.zeros(frames.shape[:-2] + (self.n_fft, self.n_fft))
        g, d = self._window()
        out[(...,) + g] = frames[(...,) + d] * gain
        return out

    def to_detector(self, images: np.ndarray) -> np.ndarray:
        """Model-grid images (..., n, n) cut to the detector (..., rows, cols); zero off the grid."""
        images = np.asarray(images)
        out = np.zeros(images.shape[:-2] + tuple(self.detector_shape), dtype=images.dtype)
        g, d = self._window()
        out[(...,) + d] = images[(...,) + g]
        return out

    # -- the model -----------------------------------------------------------------
    def pupil_amplitude(self, geometry: BenchGeometry | None = None) -> np.ndarray:
        """Pupil amplitude: a disk of the calibrated diameter times ``scale`` (amplitude sqrt(area
        fraction) on its edge pixels) times the measured structure, gaps kept to ``gap_depth``."""
        g = self.geometry if geometry is None else geometry
        s = self.structure
        if g.scale != 1.0:
            c = (self.n_pupil - 1) / 2
            idx = (np.arange(self.n_pupil) - c) / g.scale + c
            yy, xx = np.meshgrid(idx, idx, indexing="ij")
            s = ndimage.map_coordinates(s, [yy, xx], order=1, mode="nearest")
        s = np.clip(1 - g.gap_depth * (1 - s), 0, 1)
        return np.sqrt(grey_disk(self.n_pupil, self.diameter * g.scale)) * s

    def model(self, geometry: BenchGeometry | None = None) -> PyramidModel:
        """The nPWFS model of ``geometry`` (default the calibration's)."""
        g = self.geometry if geometry is None else geometry
        p = self.n_pupil
        # Tilts in the model's units (its own array's diameter); the apex in its lambda/D.
        mask = pyramid_of_tilts(np.asarray(g.tilts_px) / p)
        d = self.diameter * g.scale
        apex = tuple(-np.asarray(g.apex_offset) * p / d)
        return PyramidModel(self.pupil_amplitude(g), mask, n_fft=self.n_fft, dtype=self.dtype,
                            fft_backend=self.fft_backend, apex_offset=apex)

    def pupil_coordinates(self, geometry: BenchGeometry | None = None):
        """(x, y) of the model pupil's pixels from its centre, in calibrated pupil diameters."""
        g = self.geometry if geometry is None else geometry
        c = np.arange(self.n_pupil) - (self.n_pupil - 1) / 2
        x, y = np.meshgrid(c - self.pupil_offset[0], c - self.pupil_offset[1])
        d = self.diameter * g.scale
        return x / d, y / d

    def push_phases(self, offset_lambda_over_d: float, quadrants, geometry=None) -> np.ndarray:
        """Tip/tilt phases (k, P, P) that push the PSF ``offset`` lambda/D towards each quadrant label
        (``"+x+y"``, ...: along the diagonal) or each direction (a number: degrees from +x towards +y).

        The model's focal field spans +-P/2 lambda/D; a push beyond P/5 would put the PSF's halo
        across the edge of that field (and the tilt near the pupil grid's Nyquist limit), so the
        push is capped there (20 lambda/D stays exact for SEAL's 106 px).
        """
        x, y = self.pupil_coordinates(geometry)
        reach = min(offset_lambda_over_d, self.n_pupil / 5)
        a = reach / np.sqrt(2)
        out = []
        for label in quadrants:
            if isinstance(label, str):
                sx, sy = (1 if label[0] == "+" else -1), (1 if label[2] == "+" else -1)
                out.append(2 * np.pi * a * (sx * x + sy * y))
            else:
                t = np.deg2rad(float(label))
                out.append(2 * np.pi * reach * (np.cos(t) * x + np.sin(t) * y))
        return np.array(out)

    def incoherent_grid(self) -> np.ndarray | None:
        """Light the model adds to its coherent image on the grid (n_fft, n_fft), or None (a pyramid's: none)."""
        return None

    def model_image(self, model, phase) -> np.ndarray:
        """The model's image on its grid (..., n_fft, n_fft): ``model.image(phase)`` plus :meth:`incoherent_grid`."""
        image = model.image(phase)
        extra = self.incoherent_grid()
        return image if extra is None else image + extra.astype(image.dtype)

    def gain(self, model: PyramidModel | None = None) -> float:
        """Model intensity units per count: the model's flat image over the detector / the reference's sum."""
        model = self.model() if model is None else model
        flat = self.to_detector(self.model_image(model, np.zeros((self.n_pupil,) * 2)))
        return float(flat.sum() / self.reference.sum())


def recentred_mean(frames, centres, levels, n_pupil: int) -> np.ndarray:
    """Mean of pupil images cut ``n_pupil`` wide around their centres (cubic spline), each / its level."""
    c = np.arange(n_pupil) - (n_pupil - 1) / 2
    stack = []
    for f, (cx, cy), lev in zip(frames, centres, levels):
        yy, xx = np.meshgrid(cy + c, cx + c, indexing="ij")
        stack.append(ndimage.map_coordinates(np.asarray(f, float), [yy, xx], order=3, mode="constant") / lev)
    return np.clip(np.mean(stack, axis=0), 0, None)


@functools.lru_cache(maxsize=16)
def grey_disk(n_px: int, diameter: float, oversample: int = 8, centre: tuple = (0.0, 0.0)) -> np.ndarray:
    """Transmitted area fraction of each pixel of a disk of ``diameter`` pixels (any real), centred ``centre``
    (x, y) pixels off the array's centre.

    Read-only and kept (the fit asks for the same disk at every evaluation that leaves the scale alone).
    """
    c = (np.arange(n_px * oversample) + 0.5) / oversample - n_px / 2
    x, y = np.meshgrid(c - centre[0], c - centre[1])
    t = (np.hypot(x, y) <= diameter / 2).astype(float)
    out = t.reshape(n_px, oversample, n_px, oversample).mean(axis=(1, 3))
    out.flags.writeable = False
    return out


def clear_model(n_fft: int, n_pupil: int, diameter: float, tilts_px) -> PyramidModel:
    """A clear disk of ``diameter`` (amplitude sqrt(area fraction)) through a model with the measured
    tilts: its pushed images are what the calibration frames of a clear pupil would show."""
    # Amplitude sqrt(area fraction): a pixel half covered then holds half the light, as on a detector.
    disk = np.sqrt(grey_disk(n_pupil, diameter))
    return PyramidModel(disk, pyramid_of_tilts(np.asarray(tilts_px) / n_pupil), n_fft=n_fft, dtype=np.complex128)


def edge_bias(clear: list, diameter: float) -> float:
    """How much :func:`locate_pupil` underestimates a pupil's diameter seen through one face.

    The face passes only the focal quadrant around the pushed PSF, so the light of the edge's
    high spatial frequencies goes to the other faces: a coherent edge blur of ~D / (2 push)
    that moves the 50 % contour inward (by 1-2 % of D on these pupils). The bias is measured
    on the same propagation: ``clear`` are the located pushed images of a :func:`clear_model`
    of ``diameter``. Returns located minus true diameter, pixels.
    """
    return float(np.mean([im.diameter for im in clear]) - diameter)


def model_grid_size(located_diameter: float) -> int:
    """Pixels across the model pupil: the located diameter, 5 % for its bias, 2 for the grey edge."""
    return int(np.ceil(located_diameter * 1.05)) + 2


def located_image(recording, frame: np.ndarray, where: str, diameter_tolerance: float = DIAMETER_TOLERANCE):
    """The pupil image of one calibration frame (dark subtracted), its diameter checked against the manifest's
    ``pupil.diameter_px``; ``where`` names the frame in the one-line refusal."""
    dark = 0 if recording.dark is None else recording.dark
    nominal_d = float(recording.diameter_px)
    im = locate_pupil(frame - dark, name=where, diameter_guess=nominal_d)
    if abs(im.diameter / nominal_d - 1) > diameter_tolerance:
        raise ValueError(f"{where}: the located pupil is {im.diameter:.1f} px across, the manifest's "
                         f"pupil.diameter_px is {nominal_d:g} (tolerance {diameter_tolerance:.0%}, "
                         f"study.diameter_tolerance widens it)")
    return im


def pupil_images(recording, diameter_tolerance: float = DIAMETER_TOLERANCE) -> list:
    """The located pupil images of the pushed frames (recording order), checked against the manifest.

    Each image's diameter must be within ``diameter_tolerance`` (relative) of the manifest's
    ``pupil.diameter_px``; the four centres of a pyramid a square layout in ``pupil_quadrants``'
    order (:func:`~pipeline.bench.pupil_location.check_layout`), the three of a 3-sided one a
    triangle with each image towards its push (:func:`~pipeline.bench.pupil_location.check_triangle_layout`).

    Raises
    ------
    ValueError
        One line naming the frame (``calibration.pupil_frames[k]``) or the key, and the numbers.
    """
    out = []
    for k, label in enumerate(recording_pushes(recording)):
        where = f"calibration.pupil_frames[{k}] ({label if isinstance(label, str) else f'{label:g} deg'})"
        out.append(located_image(recording, recording.pupil_frames[k], where, diameter_tolerance))
    if recording.pupil_quadrants:
        check_layout([im.centre for im in out], recording.pupil_quadrants, [im.diameter for im in out])
    else:
        check_triangle_layout([im.centre for im in out], recording.pupil_directions, [im.diameter for im in out])
    return out


def calibrate(recording, n_fft: int, dtype=np.complex64, fft_backend: str = "auto",
              diameter_tolerance: float = DIAMETER_TOLERANCE) -> Calibration:
    """Calibrate the nPWFS model from a :class:`~pipeline.bench.recording.Recording`.

    Parameters
    ----------
    recording : Recording
    n_fft : int
        The model's FFT grid, detector pixels (e.g. ``q * diameter_px``).
    dtype, fft_backend
        Precision and FFT library of the model.
    diameter_tolerance : float
        Relative tolerance of the located diameter against the manifest's (see :func:`pupil_images`).
    """
    dark = recording.dark
    frames = recording.pupil_frames - (0 if dark is None else dark)
    images = pupil_images(recording, diameter_tolerance)
    pushes = face_pushes(recording)
    face = [pushes.index(q) for q in recording_pushes(recording)]
    centres = np.zeros((len(face), 2))
    levels = np.zeros(len(face))
    for k, im in zip(face, images):
        centres[k], levels[k] = im.centre, im.level
    located = float(np.mean([im.diameter for im in images]))
    n_pupil = model_grid_size(located)
    if 2 * n_pupil > n_fft:
        raise ValueError(f"pupil.diameter_px: the calibrated pupil ({located:.1f} px) does not fit an "
                         f"n_fft = {n_fft} grid (needs n_fft >= {2 * n_pupil})")
    # Recentre each image on a common grid and average: the pupil intensity, interior ~1.
    intensity = recentred_mean(frames, [im.centre for im in images], [im.level for im in images], n_pupil)
    grid_centre = (n_fft - n_pupil) // 2 + (n_pupil - 1) / 2
    origin = tuple(int(v) for v in np.round(grid_centre - centres.mean(axis=0)))
    tilts = centres + np.asarray(origin) - grid_centre
    ref = recording.reference - (0 if dark is None else dark)
    check_reference(ref, images)
    cal = Calibration(n_fft=int(n_fft), structure=np.ones((n_pupil, n_pupil)), diameter=located, centres=centres,
                      levels=levels / levels.mean(), origin=origin, detector_shape=tuple(recording.detector_shape),
                      geometry=BenchGeometry(tilts_px=tilts), reference=ref, dark=dark, dtype=dtype,
                      fft_backend=fft_backend)
    pushes = cal.push_phases(recording.offset_lambda_over_d, pushes)
    model = clear_model(n_fft, n_pupil, located, tilts)
    clear = [locate_pupil(im, diameter_guess=located) for im in model.image(pushes)]
    cal.diameter = located - edge_bias(clear, located)
    deblurred = measured_structure(intensity, model, pushes, [im.centre for im in clear],
                                   [im.level for im in clear], cal.diameter)
    # A pupil mask is opaque or clear: a pixel passing under half the light is taken as opaque. Grey
    # transmissions left by the deblurring trap GS on some screens (docs/bench-replay.md); the fit's gap_depth
    # can still make the structure shallower.
    cal.structure = (deblurred >= STRUCTURE_LEVEL).astype(float)
    return cal


def check_reference(ref: np.ndarray, images: list) -> None:
    """Refuse a reference that shows no light where the pupil images are (any exposure is fine).

    The noise is the rms of the dark-subtracted frame's negative pixels: only noise about zero
    goes below it.
    """
    rows, cols = ref.shape
    yy, xx = np.mgrid[:rows, :cols]
    lit = np.zeros(ref.shape, bool)
    for im in images:
        lit |= np.hypot(xx - im.centre[0], yy - im.centre[1]) < 0.4 * im.diameter
    inside = float(np.median(ref[lit]))
    neg = ref[ref < 0]
    noise = float(np.sqrt(np.mean(neg**2))) if neg.size else 0.0
    if not inside > 5 * noise:
        raise ValueError(f"calibration.reference: no light in the pupil images (median {inside:.3g} counts inside "
                         f"them, noise {noise:.3g} counts)")


def measured_structure(intensity, model: PyramidModel, push_phases, centres, levels, diameter: float,
                       n_iter: int = STRUCTURE_ITERATIONS) -> np.ndarray:
    """The pupil's transmission (amplitude) whose pushed images through ``model`` match ``intensity``.

    Each face passes only the focal quadrant around the pushed PSF, so its pupil image is the
    pupil blurred by the light lost to the other faces (over ~D / (2 push)): vanes, an
    obstruction's rim and segment gaps come out shallower and wider than they are. This divides
    that blur out with multiplicative updates ``s <- s sqrt(measured / modelled)`` (the amplitude
    step of Gerchberg-Saxton), ``s`` kept in [0, 1], the disk's grey edge fixed.

    Parameters
    ----------
    intensity : ndarray, shape (n, n)
        The measured pupil images' recentred mean (:func:`recentred_mean`, interior ~1).
    model : PyramidModel
        A model with the calibrated tilts (its ``pupil`` is replaced while iterating).
    push_phases : ndarray, shape (4, n, n)
        The calibration pushes.
    centres, levels
        Where the model's pushed images of a clear disk sit on its grid and their levels
        (the same recentring and normalisation as the measured images').
    diameter : float
        The calibrated diameter, pixels.
    n_iter : int
        Updates (each costs the four pushed images).
    """
    n = intensity.shape[0]
    area = grey_disk(n, diameter)
    inside = area > 0
    s = np.ones((n, n))
    for _ in range(n_iter):
        model.pupil = np.sqrt(area) * s
        m = recentred_mean(model.image(push_phases), centres, levels, n)
        s = np.where(inside, np.clip(s * np.sqrt(intensity / np.maximum(m, 1e-6)), 0.0, 1.0), 1.0)
    return s


def nominal(cal: Calibration, diameter_px: float, directions=None) -> Calibration:
    """What one would model without calibration: a clear disk of the nominal diameter and a
    perfect pyramid of the measured mean separation on the measured centre, apex on axis.

    ``directions`` (degrees): a 3-sided pyramid's faces, whose perfect images sit at the measured
    mean distance from their centre along these directions.
    """
    t = cal.geometry.tilts_px
    mean = t.mean(axis=0)
    if len(t) == 4:
        signs = QUADRANT_SIGNS
        orient = 1.0 if np.sum((t - mean) * signs) >= 0 else -1.0
        half = np.mean(np.abs(t - mean))
        tilts = mean + orient * half * signs
    else:
        a = np.deg2rad(np.asarray(directions, float))
        r = np.mean(np.hypot(*(t - mean).T))
        tilts = mean + r * np.stack([np.cos(a), np.sin(a)], axis=1)
    return replace(cal, structure=np.ones_like(cal.structure), diameter=float(diameter_px),
                   geometry=BenchGeometry(tilts_px=tilts))
