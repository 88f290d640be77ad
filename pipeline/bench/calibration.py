"""Bench calibration (the paper's section 4.1): the nPWFS model from a recording alone.

From the four tip/tilt pupil frames: each pupil image is located to sub-pixel
precision (a circle fitted to the 50 % crossings of its edge along 360 rays,
gaps rejected as outliers); the diameter is that circle's, corrected for the
inward shift of a pupil image's edge seen through a single face (measured on
the same propagation, see :func:`edge_bias`), so it is not an integer in
general; the images are recentred by spline interpolation and averaged into
the pupil's measured structure (segment gaps, spiders, illumination), which
the model pupil keeps inside a disk of the calibrated diameter with a grey,
area-sampled edge (near the edge each face's light loss blurs the images, so
the circle stands in for them there). The face tilts are the image positions,
each assigned to the face the recording's ``pupil_quadrants`` names (so either
pyramid orientation gives the right sign). The detector frame is placed on the
model's FFT grid where those positions say it sits, and counts are turned
into the model's intensity units with one gain taken from the ``reference``.

Coordinates: x = columns, y = rows, in detector pixels; the model grid has
one pixel per detector pixel. The common displacement of the four images is
the same thing as a pupil shift (both translate the whole detector image),
so it is absorbed in the tilts, and the model pupil sits at the grid centre.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from pipeline.optics.mask import QUADRANT_SIGNS, QUADRANTS, FocalMask
from pipeline.optics.pwfs import PyramidModel

#: Rays along which the pupil edge is located.
N_RAYS = 360
#: Edge level, in units of the interior intensity (see :func:`locate_pupil`).
EDGE_LEVEL = 0.5


@dataclass(frozen=True)
class PupilImage:
    """One pupil image on the detector.

    Attributes
    ----------
    centre : (float, float)
        Centre (x, y), detector pixels.
    diameter : float
        Fitted edge circle's diameter, pixels.
    level : float
        Median interior intensity (counts), the face's throughput times the source's.
    """

    centre: tuple
    diameter: float
    level: float


def _edge_radii(frame, centre, radius, level, half_width=6.0, threshold=EDGE_LEVEL):
    """Outermost 50 % crossing of ``frame / level`` along rays from ``centre`` (NaN where none)."""
    angles = 2 * np.pi * np.arange(N_RAYS) / N_RAYS
    r = np.arange(max(radius - half_width, 1.0), radius + half_width, 0.05)
    xs = centre[0] + np.cos(angles)[:, None] * r
    ys = centre[1] + np.sin(angles)[:, None] * r
    g = ndimage.map_coordinates(frame, [ys, xs], order=1, mode="constant", cval=0.0) / level
    out = np.full(N_RAYS, np.nan)
    above = g >= threshold
    for k in range(N_RAYS):
        idx = np.nonzero(above[k, :-1] & ~above[k, 1:])[0]
        if idx.size:
            i = idx[-1]
            t = (g[k, i] - threshold) / (g[k, i] - g[k, i + 1])
            out[k] = r[i] + t * (r[i + 1] - r[i])
    return angles, out


def _fit_circle(x, y):
    """Algebraic least-squares circle ``x^2 + y^2 + D x + E y + F = 0`` -> (cx, cy, R)."""
    a = np.column_stack([x, y, np.ones_like(x)])
    (d, e, f), *_ = np.linalg.lstsq(a, -(x**2 + y**2), rcond=None)
    cx, cy = -d / 2, -e / 2
    return cx, cy, float(np.sqrt(cx**2 + cy**2 - f))


def _bright_region(f: np.ndarray, name: str = "frame"):
    """(the largest region above half the top intensity, holes filled; its median interior level)."""
    top = np.percentile(f, 99.5)
    labels, n = ndimage.label(f > 0.5 * top) if top > 0 else (None, 0)
    if n == 0:
        raise ValueError(f"{name}: no illuminated pupil image found")
    sizes = ndimage.sum_labels(np.ones_like(f), labels, index=np.arange(1, n + 1))
    region = labels == (1 + int(np.argmax(sizes)))
    region = ndimage.binary_fill_holes(ndimage.binary_closing(region, iterations=2))
    interior = ndimage.binary_erosion(region, iterations=3)
    return region, float(np.median(f[interior if interior.any() else region]))


def locate_pupil(frame: np.ndarray, name: str = "frame") -> PupilImage:
    """Locate the brightest pupil image of a frame to sub-pixel precision.

    Parameters
    ----------
    frame : ndarray, shape (rows, cols)
        Dark-subtracted intensity in which one pupil image holds most of the light.
    name : str
        Used in error messages.
    """
    f = np.asarray(frame, dtype=float)
    region, level = _bright_region(f, name)
    cy, cx = ndimage.center_of_mass(region)
    radius = np.sqrt(region.sum() / np.pi)
    if radius < 3:
        raise ValueError(f"{name}: the brightest region is {2 * radius:.1f} px across, not a pupil image")
    for _ in range(3):
        angles, r = _edge_radii(f, (cx, cy), radius, level)
        ok = np.isfinite(r)
        for _ in range(3):   # gaps and spiders give inner crossings: reject them as outliers
            if ok.sum() < 20:
                raise ValueError(f"{name}: pupil edge not found")
            cx_, cy_, rad = _fit_circle(cx + r[ok] * np.cos(angles[ok]), cy + r[ok] * np.sin(angles[ok]))
            dist = np.hypot(cx + r * np.cos(angles) - cx_, cy + r * np.sin(angles) - cy_) - rad
            mad = np.median(np.abs(dist[ok])) + 1e-3
            ok = np.isfinite(r) & (np.abs(dist) < max(4 * mad, 0.3))
        cx, cy, radius = cx_, cy_, rad
    return PupilImage(centre=(float(cx), float(cy)), diameter=float(2 * radius), level=level)


@dataclass(frozen=True)
class BenchGeometry:
    """The parameters of the bench model (what calibration measures and the fit refines).

    Attributes
    ----------
    tilts_px : ndarray, shape (4, 2)
        Per face (:data:`pipeline.optics.mask.QUADRANTS` order), the (x, y)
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
        """From :meth:`vector`'s 11 numbers (8 tilts, apex offset, log scale); ``gap_depth`` apart."""
        v = np.asarray(v, float)
        return cls(tilts_px=v[:8].reshape(4, 2), apex_offset=(float(v[8]), float(v[9])), scale=float(np.exp(v[10])),
                   gap_depth=float(gap_depth))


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
        mask = FocalMask(np.asarray(g.tilts_px) / p)
        d = self.diameter * g.scale
        apex = tuple(-np.asarray(g.apex_offset) * p / d)
        return PyramidModel(self.pupil_amplitude(g), mask, n_fft=self.n_fft, dtype=self.dtype,
                            fft_backend=self.fft_backend, apex_offset=apex)

    def pupil_coordinates(self, geometry: BenchGeometry | None = None):
        """(x, y) of the model pupil's pixels from its centre, in calibrated pupil diameters."""
        g = self.geometry if geometry is None else geometry
        c = np.arange(self.n_pupil) - (self.n_pupil - 1) / 2
        x, y = np.meshgrid(c, c)
        d = self.diameter * g.scale
        return x / d, y / d

    def push_phases(self, offset_lambda_over_d: float, quadrants, geometry=None) -> np.ndarray:
        """Tip/tilt phases (4, P, P) that push the PSF ``offset`` lambda/D towards each quadrant label.

        The model's focal field spans +-P/2 lambda/D; a push beyond P/5 would put the PSF's halo
        across the edge of that field (and the tilt near the pupil grid's Nyquist limit), so the
        push is capped there (20 lambda/D stays exact for SEAL's 106 px).
        """
        x, y = self.pupil_coordinates(geometry)
        a = min(offset_lambda_over_d, self.n_pupil / 5) / np.sqrt(2)
        out = []
        for label in quadrants:
            sx, sy = (1 if label[0] == "+" else -1), (1 if label[2] == "+" else -1)
            out.append(2 * np.pi * a * (sx * x + sy * y))
        return np.array(out)

    def gain(self, model: PyramidModel | None = None) -> float:
        """Model intensity units per count: the model's flat image over the detector / the reference's sum."""
        model = self.model() if model is None else model
        flat = self.to_detector(model.image(np.zeros((self.n_pupil,) * 2)))
        return float(flat.sum() / self.reference.sum())


def relative_residual(model_images: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``||I_m / sum I_m - I / sum I|| / ||I / sum I||`` per frame (relative L2 over the detector)."""
    m = np.asarray(model_images, float)
    f = np.asarray(frames, float)
    m = m / m.sum(axis=(-2, -1), keepdims=True)
    f = f / f.sum(axis=(-2, -1), keepdims=True)
    return np.sqrt(((m - f) ** 2).sum(axis=(-2, -1)) / (f**2).sum(axis=(-2, -1)))


def recentred_mean(frames, centres, levels, n_pupil: int) -> np.ndarray:
    """Mean of pupil images cut ``n_pupil`` wide around their centres (cubic spline), each / its level."""
    c = np.arange(n_pupil) - (n_pupil - 1) / 2
    stack = []
    for f, (cx, cy), lev in zip(frames, centres, levels):
        yy, xx = np.meshgrid(cy + c, cx + c, indexing="ij")
        stack.append(ndimage.map_coordinates(np.asarray(f, float), [yy, xx], order=3, mode="constant") / lev)
    return np.clip(np.mean(stack, axis=0), 0, None)


def grey_disk(n_px: int, diameter: float, oversample: int = 8) -> np.ndarray:
    """Transmitted area fraction of each pixel of a centred disk of ``diameter`` pixels (any real)."""
    c = (np.arange(n_px * oversample) + 0.5) / oversample - n_px / 2
    x, y = np.meshgrid(c, c)
    t = (np.hypot(x, y) <= diameter / 2).astype(float)
    return t.reshape(n_px, oversample, n_px, oversample).mean(axis=(1, 3))


def edge_bias(n_fft: int, n_pupil: int, diameter: float, tilts_px, push_phases) -> float:
    """How much :func:`locate_pupil` underestimates a pupil's diameter seen through one face.

    The face passes only the focal quadrant around the pushed PSF, so the light of the edge's
    high spatial frequencies goes to the other faces: a coherent edge blur of ~D / (2 push)
    that moves the 50 % contour inward (by 1-2 % of D on these pupils). The bias is measured
    on the same propagation: a clear disk of ``diameter`` (amplitude sqrt(area fraction)) through
    a model with the measured tilts, pushed like the frames, located like them. Returns located
    minus true diameter, pixels.
    """
    # Amplitude sqrt(area fraction): a pixel half covered then holds half the light, as on a detector.
    disk = np.sqrt(grey_disk(n_pupil, diameter))
    model = PyramidModel(disk, FocalMask(np.asarray(tilts_px) / n_pupil), n_fft=n_fft, dtype=np.complex128)
    images = model.image(push_phases)
    return float(np.mean([locate_pupil(im).diameter for im in images]) - diameter)


def _grid_size(located_diameter: float) -> int:
    """Pixels across the model pupil: the located diameter, 5 % for its bias, 2 for the grey edge."""
    return int(np.ceil(located_diameter * 1.05)) + 2


def _pupil_images(recording) -> list:
    dark = 0 if recording.dark is None else recording.dark
    return [locate_pupil(recording.pupil_frames[k] - dark, name=f"calibration.pupil_frames[{k}] ({label})")
            for k, label in enumerate(recording.pupil_quadrants)]


def pupil_grid_size(recording) -> int:
    """Pixels across the model pupil :func:`calibrate` will build for ``recording``."""
    return _grid_size(float(np.mean([im.diameter for im in _pupil_images(recording)])))


def calibrate(recording, n_fft: int, dtype=np.complex64, fft_backend: str = "auto") -> Calibration:
    """Calibrate the nPWFS model from a :class:`~pipeline.bench.recording.Recording`.

    Parameters
    ----------
    recording : Recording
    n_fft : int
        The model's FFT grid, detector pixels (e.g. ``q * diameter_px``).
    dtype, fft_backend
        Precision and FFT library of the model.
    """
    dark = recording.dark
    frames = recording.pupil_frames - (0 if dark is None else dark)
    images = _pupil_images(recording)
    face = [QUADRANTS.index(q) for q in recording.pupil_quadrants]
    centres = np.zeros((4, 2))
    levels = np.zeros(4)
    for k, im in zip(face, images):
        centres[k], levels[k] = im.centre, im.level
    located = float(np.mean([im.diameter for im in images]))
    n_pupil = _grid_size(located)
    if 2 * n_pupil > n_fft:
        raise ValueError(f"pupil.diameter_px: the calibrated pupil ({located:.1f} px) does not fit an "
                         f"n_fft = {n_fft} grid (needs n_fft >= {2 * n_pupil})")
    # Recentre each image on a common grid and average: the pupil intensity, interior ~1.
    intensity = recentred_mean(frames, [im.centre for im in images], [im.level for im in images], n_pupil)
    grid_centre = (n_fft - n_pupil) // 2 + (n_pupil - 1) / 2
    origin = tuple(int(v) for v in np.round(grid_centre - centres.mean(axis=0)))
    tilts = centres + np.asarray(origin) - grid_centre
    ref = recording.reference - (0 if dark is None else dark)
    cal = Calibration(n_fft=int(n_fft), structure=np.ones((n_pupil, n_pupil)), diameter=located, centres=centres,
                      levels=levels / levels.mean(), origin=origin, detector_shape=tuple(recording.detector_shape),
                      geometry=BenchGeometry(tilts_px=tilts), reference=ref, dark=dark, dtype=dtype,
                      fft_backend=fft_backend)
    bias = edge_bias(n_fft, n_pupil, located, tilts,
                     cal.push_phases(recording.offset_lambda_over_d, QUADRANTS))
    cal.diameter = located - bias
    # Inside, the measured structure; near the edge, where each face's light loss blurs the image
    # over ~D / (2 push), the fitted circle instead: its edge is sharp (grey only by area).
    push = min(recording.offset_lambda_over_d, n_pupil / 5) / np.sqrt(2)
    blur = max(2.0, cal.diameter / (2 * push))
    c = np.arange(n_pupil) - (n_pupil - 1) / 2
    xx, yy = np.meshgrid(c, c)
    cal.structure = np.where(np.hypot(xx, yy) < cal.diameter / 2 - blur, np.minimum(np.sqrt(intensity), 1.0), 1.0)
    return cal


def nominal(cal: Calibration, diameter_px: float) -> Calibration:
    """What one would model without calibration: a clear disk of the nominal diameter and a
    perfect pyramid of the measured mean separation on the measured centre, apex on axis."""
    signs = QUADRANT_SIGNS
    t = cal.geometry.tilts_px
    mean = t.mean(axis=0)
    orient = 1.0 if np.sum((t - mean) * signs) >= 0 else -1.0
    half = np.mean(np.abs(t - mean))
    return replace(cal, structure=np.ones_like(cal.structure), diameter=float(diameter_px),
                   geometry=BenchGeometry(tilts_px=mean + orient * half * signs))
