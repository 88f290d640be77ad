"""Pupil geometry: sampled apertures, zero padding and detector binning.

Conventions: a pupil of ``n_px`` pixels across is an ``(n_px, n_px)`` array
whose pixel centres sit at ``x = (i - (n_px - 1) / 2) / n_px`` pupil
diameters (column index = x, row index = y). A pupil sampled ``o`` times
finer has sub-pixels that bin exactly onto these pixels.
"""

from __future__ import annotations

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
