"""Pupil geometry: sampled apertures (a disk, or a telescope's: segments, gaps, vanes, an obstruction, an
illumination; or an image resampled), zero padding and detector binning.

Conventions: a pupil of ``n_px`` pixels across is an ``(n_px, n_px)`` array
whose pixel centres sit at ``x = (i - (n_px - 1) / 2) / n_px`` pupil
diameters (column index = x, row index = y). A pupil sampled ``o`` times
finer has sub-pixels that bin exactly onto these pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _check_size(name: str, value, minimum: int = 1) -> int:
    if int(value) != value or value < minimum:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def pupil_coordinates(n_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates of an ``n_px``-across pupil.

    Returns
    -------
    x, y : ndarray, shape (n_px, n_px)
        Coordinates in pupil diameters, centred on the array centre.
    """
    n_px = _check_size("n_px", n_px)
    c = (np.arange(n_px) - (n_px - 1) / 2) / n_px
    return np.meshgrid(c, c)


def circular_pupil(n_px: int, obstruction: float = 0.0, spider_width: float = 0.0,
                   n_spiders: int = 0, oversample: int = 1,
                   mask: np.ndarray | None = None) -> np.ndarray:
    """Transmission of a circular pupil with optional obstruction and spiders.

    Parameters
    ----------
    n_px : int
        Pixels across the pupil diameter.
    obstruction : float
        Central obstruction diameter as a fraction of the pupil diameter.
    spider_width : float
        Width of each spider arm, in pupil diameters.
    n_spiders : int
        Number of spider arms, equally spaced in angle from the +x axis.
    oversample : int
        Sub-pixels per pixel (per axis) used to integrate the aperture; 1 gives
        a binary pupil, larger values a grey-edged one (the fraction of each
        pixel's area that transmits).
    mask : ndarray, optional
        ``(n_px, n_px)`` user transmission multiplied in (e.g. segment gaps).

    Returns
    -------
    ndarray, shape (n_px, n_px), float64, values in [0, 1].
    """
    n_px = _check_size("n_px", n_px)
    oversample = _check_size("oversample", oversample)
    if not 0.0 <= obstruction < 1.0:
        raise ValueError(f"obstruction: must be in [0, 1), got {obstruction}")
    if spider_width < 0:
        raise ValueError(f"spider_width: must be >= 0, got {spider_width}")
    x, y = pupil_coordinates(n_px * oversample)
    r = np.hypot(x, y)
    t = (r <= 0.5) & (r >= obstruction / 2)
    for k in range(int(n_spiders)):
        a = 2 * np.pi * k / n_spiders
        along = x * np.cos(a) + y * np.sin(a)
        across = -x * np.sin(a) + y * np.cos(a)
        t &= ~((np.abs(across) < spider_width / 2) & (along > 0))
    t = bin_image(t.astype(np.float64), oversample) / oversample**2
    if mask is not None:
        mask = np.asarray(mask, dtype=np.float64)
        if mask.shape != t.shape:
            raise ValueError(f"mask: shape {mask.shape} does not match the pupil {t.shape}")
        t = t * mask
    return t


def pad(array: np.ndarray, n: int) -> np.ndarray:
    """Zero-pad the last two axes of ``array`` to ``(n, n)``, centred.

    The offset is ``(n - p) // 2``, the same rule as :func:`crop`, so that a
    pupil padded at two resolutions stays aligned for binning.
    """
    p = array.shape[-1]
    if n < p:
        raise ValueError(f"n: padded size {n} is smaller than the array ({p})")
    o = (n - p) // 2
    out = np.zeros(array.shape[:-2] + (n, n), dtype=array.dtype)
    out[..., o:o + p, o:o + p] = array
    return out


def crop(array: np.ndarray, p: int) -> np.ndarray:
    """Centred ``(p, p)`` crop of the last two axes (the inverse of :func:`pad`)."""
    n = array.shape[-1]
    o = (n - p) // 2
    return array[..., o:o + p, o:o + p]


def bin_image(image: np.ndarray, factor: int) -> np.ndarray:
    """Sum ``factor x factor`` blocks of the last two axes (detector binning).

    Summing (not averaging) conserves the photons of an intensity image.
    """
    factor = _check_size("factor", factor)
    image = np.asarray(image)
    *lead, h, w = image.shape
    if h % factor or w % factor:
        raise ValueError(f"factor: {factor} does not divide the image shape {(h, w)}")
    # Strided sums, rows then columns: 4-5x faster than a reduction over 4-long axes.
    rows = image[..., 0::factor, :].copy()
    for k in range(1, factor):
        rows += image[..., k::factor, :]
    out = rows[..., 0::factor].copy()
    for k in range(1, factor):
        out += rows[..., k::factor]
    return out


def erode(pupil: np.ndarray, n_px: int) -> np.ndarray:
    """Boolean pupil eroded by ``n_px`` pixels (the 'interior' used to report errors)."""
    from scipy.ndimage import binary_erosion

    inside = np.asarray(pupil) > 0
    if n_px <= 0:
        return inside
    return binary_erosion(inside, iterations=int(n_px), border_value=0)


# -- structured pupils: segments, gaps, missing segments, vanes, obstruction, illumination -----------------

@dataclass
class PupilSpec:
    """A telescope's or a bench's pupil structure: lengths in pixels of the grid it is drawn for (a bench's
    detector, a simulated system's model pupil), fractions of the diameter D.

    The default is SEAL's IrisAO-like pupil: hexagonal segments with 0.5-px gaps. The other
    fields grow the pupils of telescopes and testbed masks; they combine freely.
    """

    segments_across: int = 6             # hexagonal segments across the pupil (0: monolithic)
    gap_px: float = 0.5                  # segment gap width
    missing_segments: int = 0            # segments removed (drawn by the seed; never the central one)
    vanes: int = 0                       # spider vanes, evenly spaced, from the centre out (2: one bar)
    vane_width_px: float = 1.5           # width of each spider vane, px
    vane_angle_deg: float = 20.0         # direction of the first vane, from +x towards +y
    obstruction: float = 0.0             # central obstruction's diameter / D
    gradient: float = 0.0                # illumination: intensity 1 -+ gradient from one edge to the other
    gradient_angle_deg: float = 30.0     # direction in which the illumination grows
    rim: float = 0.0                     # bright rim: intensity x (1 + rim) on the outer rim_px
    rim_px: float = 2.0                  # width of the bright rim, px

    def check(self):
        for key in ("segments_across", "missing_segments", "vanes"):
            if getattr(self, key) < 0:
                raise ValueError(f"pupil.{key}: must be >= 0, got {getattr(self, key)}")
        if self.missing_segments and self.segments_across < 2:
            raise ValueError(f"pupil.missing_segments: {self.missing_segments} needs a segmented pupil "
                             f"(segments_across >= 2, got {self.segments_across})")
        if not 0 <= self.obstruction < 0.9:
            raise ValueError(f"pupil.obstruction: must be in [0, 0.9), got {self.obstruction}")
        if not 0 <= self.gradient < 1:
            raise ValueError(f"pupil.gradient: must be in [0, 1), got {self.gradient}")
        for key in ("gap_px", "vane_width_px", "rim_px"):
            if not getattr(self, key) >= 0:   # NaN too
                raise ValueError(f"pupil.{key}: must be >= 0, got {getattr(self, key)}")
        if not self.rim >= -1:
            raise ValueError(f"pupil.rim: must be >= -1, got {self.rim}")


def hex_cells(x, y, pitch):
    """(distance to the nearest segment centre in the hexagonal norm, its lattice indices i, j)
    for hexagonal segments of flat-to-flat ``pitch``, one centred on the origin."""
    # Lattice a1 = (pitch, 0), a2 = (pitch / 2, pitch sqrt3 / 2): the cells are hexagons whose flat
    # sides face the six neighbours, i.e. have normals at 0, 60 and 120 degrees.
    b = 2 * y / (np.sqrt(3) * pitch)
    a = x / pitch - b / 2
    normals = np.deg2rad([0, 60, 120])
    best = np.full(np.shape(x), np.inf)
    best_i, best_j = np.zeros(np.shape(x)), np.zeros(np.shape(x))
    for da in (-1, 0, 1, 2):
        for db in (-1, 0, 1, 2):
            i, j = np.floor(a) + da, np.floor(b) + db
            dx, dy = x - (i + j / 2) * pitch, y - j * np.sqrt(3) / 2 * pitch
            d = np.max([np.abs(dx * np.cos(t) + dy * np.sin(t)) for t in normals], axis=0)
            closer = d < best
            best_i, best_j = np.where(closer, i, best_i), np.where(closer, j, best_j)
            best = np.minimum(best, d)
    return best, best_i, best_j


def draw_missing_segments(pupil: PupilSpec, diameter_px: float, rng: np.random.Generator) -> list:
    """``pupil.missing_segments`` lattice cells (i, j) drawn by ``rng`` among :func:`segment_candidates`; the
    indices do not depend on the sampling (the lattice's pitch is ``diameter_px / segments_across``)."""
    if not pupil.missing_segments:
        return []
    cand = segment_candidates(pupil, diameter_px)
    if pupil.missing_segments > len(cand):
        raise ValueError(f"pupil.missing_segments: at most {len(cand)} for {pupil.segments_across} "
                         f"segments across, got {pupil.missing_segments}")
    return [cand[k] for k in rng.choice(len(cand), pupil.missing_segments, replace=False)]


def segment_candidates(pupil: PupilSpec, diameter_px: float) -> list:
    """Lattice indices (i, j) of the segments a recording may miss: centre inside the disk, not central."""
    pitch = diameter_px / pupil.segments_across
    n = pupil.segments_across + 1
    out = []
    for j in range(-n, n + 1):
        for i in range(-2 * n, 2 * n + 1):
            r = np.hypot((i + j / 2) * pitch, j * np.sqrt(3) / 2 * pitch)
            if 0.9 * pitch < r <= diameter_px / 2 + 1e-9:
                out.append((i, j))
    return out


def telescope_pupil(n_px, diameter_px, center_px, pupil: PupilSpec, missing=(),
                    px_scale: float = 1.0) -> np.ndarray:
    """Pupil amplitude, sampled at pixel centres: a disk of ``diameter_px`` centred ``center_px`` (x, y) off the
    array centre, with ``pupil``'s segments (the lattice cells ``missing`` removed), vanes, obstruction and
    illumination. ``px_scale``: array pixels per pixel of ``pupil``'s lengths (a grid ``o`` times finer: ``o``).

    Returns
    -------
    ndarray, shape (n_px, n_px), float64: the transmission (0 or 1), or its square root where an illumination
    gradient or rim makes the intensity vary.
    """
    c = np.arange(n_px) - (n_px - 1) / 2
    x, y = np.meshgrid(c - center_px[0], c - center_px[1])
    r = np.hypot(x, y)
    t = r <= diameter_px / 2
    if pupil.segments_across > 0:
        pitch = diameter_px / pupil.segments_across
        d, ci, cj = hex_cells(x, y, pitch)
        t &= ~(d > pitch / 2 - px_scale * pupil.gap_px / 2)
        for i, j in missing:
            t &= ~((ci == i) & (cj == j))
    if pupil.obstruction > 0:
        t &= r >= pupil.obstruction * diameter_px / 2
    for k in range(pupil.vanes):
        a = np.deg2rad(pupil.vane_angle_deg) + 2 * np.pi * k / pupil.vanes
        along, across = x * np.cos(a) + y * np.sin(a), -x * np.sin(a) + y * np.cos(a)
        t &= ~((along > 0) & (np.abs(across) < px_scale * pupil.vane_width_px / 2))
    intensity = t.astype(float)
    if pupil.gradient:
        g = np.deg2rad(pupil.gradient_angle_deg)
        intensity *= 1 + pupil.gradient * (x * np.cos(g) + y * np.sin(g)) / (diameter_px / 2)
    if pupil.rim:
        intensity *= np.where(r > diameter_px / 2 - px_scale * pupil.rim_px, 1 + pupil.rim, 1.0)
    return np.sqrt(intensity) if (pupil.gradient or pupil.rim) else intensity


def resample_pupil(image: np.ndarray, n_px: int) -> np.ndarray:
    """A pupil image (a FITS file's, any square size, the pupil filling it) as a transmission ``n_px`` across.

    The image is scaled to its maximum, resampled with anti-aliasing (bilinear, area-weighted when it shrinks)
    and clipped to [0, 1]: the grid's edge pixels get the fraction of light they hold.
    """
    from skimage.transform import resize

    n_px = _check_size("n_px", n_px)
    a = np.asarray(image, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"pupil image: expected a square 2-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)) or a.min() < 0 or a.max() <= 0:
        raise ValueError("pupil image: values must be finite, >= 0 and not all zero")
    out = resize(a / a.max(), (n_px, n_px), order=1, mode="constant", anti_aliasing=a.shape[0] > n_px)
    return np.clip(out, 0.0, 1.0)
